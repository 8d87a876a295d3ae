"""Control: linearisation at hover, LQR design, the control law, the PX4-like flight
controller and its parameters."""
