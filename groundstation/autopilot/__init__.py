"""The simulated PX4 autopilot: a MAVLink endpoint that behaves like PX4 SITL, and the board
half of HIL."""
