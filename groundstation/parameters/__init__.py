"""PX4's parameter protocol, both ends, as MAVSDK pairs a plugin with its server.

* :mod:`~groundstation.parameters.client`: the blocking client of ``aliv params`` (read, set,
  files).
* :mod:`~groundstation.parameters.fetch`: the table of what has been heard and what to ask
  next (the station's background fetch and the client share it).
* :mod:`~groundstation.parameters.files`: parameter files (QGroundControl's ``.params``,
  MAVProxy's and Mission Planner's), read and written.
* :mod:`~groundstation.parameters.server`: the simulated vehicle's end (``aliv sim``).

A value's encoding on the wire (:mod:`flightdata.mavlink.param_values`) is one floor down: the
log readers decode PARAM_VALUE too.
"""
