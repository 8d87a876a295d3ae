"""The flight's data, below both the live side and the log readers.

* :mod:`flightdata.schema`, :mod:`flightdata.flight`, :mod:`flightdata.topics`: the flight schema
  (topics, columns, SI units, the time base) and the ``Flight`` container.
* :mod:`flightdata.mavlink`: the MAVLink dialect (with PX4's extra messages), parameter value
  encoding and PX4's event definitions.
* :mod:`flightdata.decoder`, :mod:`flightdata.telemetry`, :mod:`flightdata.timesync`,
  :mod:`flightdata.health`: MAVLink bytes into flight-schema topics, per vehicle.
* :mod:`flightdata.recording`: aliv's MCAP format, written live and by the converter, read by
  the replay.

``groundstation`` and ``replay`` both import it and never each other: the command line
(:mod:`aliv`) is the one place that wires them together.
"""
