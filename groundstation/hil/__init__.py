"""The HIL plant: the PC simulates the vehicle for a board running with SYS_HITL=1."""
