"""Scripted flight tests of a real vehicle (``aliv flight-test``): arm, take off, fly one of the
seed's manoeuvres through PX4's own interfaces, land, and measure it from the telemetry.

One concern per module: ``manoeuvres`` (what each test flies), ``vehicle`` (what the
vehicle says: its clock, mode, arming, landing, messages), ``commands`` (PX4's commands and
their acknowledgements), ``offboard`` (setpoints), ``figures`` (the step metrics from the
telemetry) and ``runner`` (the sequence, and its ends: completed, refused, failsafe, lost).
"""
