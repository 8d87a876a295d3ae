"""Logs in: PX4 ULog, MAVLink tlog and MCAP files as flights in the flight schema.

``open_log(path) -> Flight`` (:mod:`replay.formats.reader`) reads any of them, told apart by their
content; :class:`~flightdata.flight.Flight` holds the schema's topics (:mod:`flightdata.schema`)
and what the log says of the vehicle. :mod:`replay.convert` writes a flight into our MCAP
layout. The rerun of the estimators on a flight is :mod:`replay.rerun`.
"""
