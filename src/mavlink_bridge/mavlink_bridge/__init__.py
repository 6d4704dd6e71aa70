"""MAVLink bridge to PX4 / ArduPilot autopilots and a PX4-like MAVLink vehicle simulator."""
