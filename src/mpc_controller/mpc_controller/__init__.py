"""Terrain-aware MPC (casadi) choosing speed and climb along the planner's route, a fixed-height simple controller, and the setpoint safety guard."""
