"""MAVLink plumbing shared by every live part: the dialect, connections, signing, PX4 mode
numbers, HIL messages."""
