"""The live side of aliv: the MAVLink link, the ground station, recording, the simulated PX4
autopilot, the HIL plant and the ``aliv`` command.

Rooms (docs/architecture.md says what each may import):

* :mod:`groundstation.link`: MAVLink plumbing shared by every live part;
* :mod:`flightdata.decoder` with :mod:`.telemetry`, :mod:`.timesync`, :mod:`.health`:
  MAVLink bytes into the flight schema, per vehicle (the log readers use it too);
* :mod:`groundstation.station`, :mod:`.ground_estimate`, :mod:`.params`: the ground station;
* :mod:`flightdata.recording`: aliv's MCAP format;
* :mod:`groundstation.autopilot`: the simulated PX4 (``aliv sim``) and the board half of HIL;
* :mod:`groundstation.hil`: the HIL plant (``aliv hil``);
* :mod:`aliv`: the ``aliv`` command line.
"""
