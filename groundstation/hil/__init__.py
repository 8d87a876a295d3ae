"""Hardware-in-the-loop, both halves in one room.

The plant half (``aliv hil``), the simulator PX4 SITL and a HITL board expect: ``plant`` (one
run's vehicle block and what it owes the board), ``lockstep`` (lockstep or real time, as PX4's
source defines it), ``bridge`` (the session: peer, freewheel, lockstep or real time, run after
run). The board half (``aliv sim --hil``): ``board`` (aliv's flight controller fed HIL_SENSOR
and HIL_GPS, answering with HIL_ACTUATOR_CONTROLS), ``source`` (the board as a vehicle source
of the simulated PX4). ``messages``: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION and the actuator
controls, both ways.
"""
