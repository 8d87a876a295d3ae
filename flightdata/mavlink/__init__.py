"""MAVLink as both sides read it: the dialect, parameter values, PX4's events."""
