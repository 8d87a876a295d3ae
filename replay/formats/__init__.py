"""Log formats into the flight schema: PX4 ULog, MAVLink tlog and MCAP, told apart by their
content."""
