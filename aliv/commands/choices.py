"""The names the parsers offer, copied from the modules that define them.

Those modules import numpy, scipy or numba (a closed loop, an LQR design, the airframe), and
a subcommand's ``--help`` would wait a second for them to print these few words; the
commands' ``run`` functions import them when they run. ``tests/cli/test_cli.py``
(``test_the_parsers_names_are_their_sources``) checks every copy against its source, so a
name added there and not here fails a test rather than being refused on the command line.
"""

from __future__ import annotations

#: ``aliv model lqr --weights``: :data:`analysis.control.lqr.WEIGHT_SETS`, sorted
WEIGHT_SETS = ("design", "simulation")

#: ``aliv scenario --feedback``: :data:`analysis.simulation.closed_loop.FEEDBACK_MODES`
FEEDBACK_MODES = ("truth", "estimators")
#: ``aliv scenario --shaping``: :data:`analysis.simulation.scenario_types.SHAPINGS`
SHAPINGS = ("none", "px4")
#: ``aliv scenario --sensor-noise``: :data:`analysis.simulation.sensor_noise.SENSOR_NOISE`
SENSOR_NOISE = ("default", "seed")
#: ``aliv scenario --trim-error-us``'s default: :data:`analysis.simulation.scenarios.
#: TRIM_ERROR_US`, us
TRIM_ERROR_US = -30.0

#: ``aliv hil --lockstep``: :class:`groundstation.hil.lockstep.LockstepOption`'s values
LOCKSTEP = ("auto", "on", "off")

#: ``aliv sim --estimator truth``: :data:`analysis.control.flight_controller.TRUTH`
TRUTH = "truth"

#: ``aliv monitor --rates``: :data:`groundstation.link.connection.RATE_PROFILES`, sorted
RATE_PROFILES = ("radio", "usb")

#: the configuration file's table of the altitude KF: :data:`replay.config.ALTITUDE`
ALTITUDE_TABLE = "altitude"

#: ``aliv convert --name-outputs``: :data:`analysis.model.airframe.ACTUATOR_NAMES` and
#: :data:`replay.formats.options.NAME_OUTPUTS`
ACTUATOR_NAMES = ("m1", "m2", "m3", "m4", "s_phi2", "s_phi4", "s_theta2", "s_theta4")
NAME_OUTPUTS = ("auto", "always", "never")

#: ``aliv flight-test --scenario``: :data:`groundstation.flight_test.manoeuvres.MANOEUVRES`
MANOEUVRES = ("hover", "att-step-roll", "att-step-pitch", "yaw-90", "yaw-360", "alt-step",
              "x-step")

#: ``aliv export --format``: :data:`replay.export.FORMATS`
EXPORT_FORMATS = ("csv", "parquet")
