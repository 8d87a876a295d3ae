"""Simulation: the offline closed loop, the seed's scenarios, step metrics and their
figures, the SITL vehicle wiring."""
