"""Simulated multirotors (Table 2 kinematics) in lockstep simulated time, with camera capture events, odometry and TF."""
