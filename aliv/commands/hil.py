"""``aliv hil CONNECTION``: be the simulator for PX4 SITL, a HITL Pixhawk, or ``aliv sim --hil``."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from typing import TYPE_CHECKING

from aliv.commands.choices import LOCKSTEP
from aliv.commands.common import add_airframe_option, airframe_from_args, print_json

if TYPE_CHECKING:  # the run imports them: the plant and its flight controller are heavy
    from groundstation.hil.bridge import HilBridge, HilConfig
    from groundstation.hil.plant import HilReport


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "hil", description="Simulate the ALIV3 for a flight controller over PX4's simulator "
                    "interface: send HIL_SENSOR, HIL_GPS (and HIL_STATE_QUATERNION when "
                    "asked), take HIL_ACTUATOR_CONTROLS; lockstep with PX4 SITL, real time "
                    "with a HITL board. README: 'Fly it with PX4'.")
    parser.add_argument("connection", help="the board: tcpin:127.0.0.1:4560 (PX4 SITL "
                        "connects here), tcp:HOST:PORT, udpin:HOST:PORT (listen; a bare "
                        "HOST:PORT too, as pymavlink reads it), udpout:HOST:PORT (speak "
                        "first), or a serial device such as /dev/ttyACM0,921600 (a HITL "
                        "Pixhawk)")
    parser.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="end each run after S seconds of simulated time, the vehicle's "
                             "clock (in lockstep it runs at the board's pace, not the wall's; "
                             "default: run until stopped)")
    parser.add_argument("--runs", type=int, metavar="N",
                        help="stop after N runs; a board that restarts starts a new run "
                             "(default: 1 with --duration, else until stopped)")
    parser.add_argument("--lockstep", choices=list(LOCKSTEP),
                        default="auto", help="auto (default): lockstep when the board's "
                        "controls carry PX4 SITL's lockstep flag, real time for a HITL board")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="in lockstep, simulated seconds per wall second at most (default "
                             "1: real time, as Gazebo runs PX4 SITL; inf: as fast as the board "
                             "answers)")
    parser.add_argument("--board-timeout", type=float, default=10.0, metavar="S",
                        help="a run ends when the board is silent this long; the first board "
                             "must answer within it (default 10 s)")
    parser.add_argument("--state-rate", type=float, metavar="HZ",
                        help="send HIL_STATE_QUATERNION (the truth) at HZ (default: at the "
                             "rate the board asks, none if it does not; 0: never)")
    parser.add_argument("--vision", type=float, default=0.0, metavar="HZ",
                        help="also send external vision (ODOMETRY: position, velocity and "
                             "attitude in local NED with a VIO's noise) at HZ, which PX4 "
                             "fuses as EKF2_EV_CTRL says (default 0: none)")
    parser.add_argument("--mag-offset", metavar="X,Y,Z", default="0,0,0",
                        help="add a hard-iron disturbance to the magnetometer, body FRD, gauss "
                             "(a compass beside steel or a power lead, as indoors where a "
                             "vehicle flies on --vision; default 0,0,0)")
    # --out, as aliv monitor and MAVProxy name forwarding; --forward, its first name, stays
    parser.add_argument("--out", "--forward", dest="forward", metavar="CONN",
                        help="forward the board's other traffic to a ground station and back, "
                             "e.g. udpout:127.0.0.1:14550 (a bare HOST:PORT is udpout here, as "
                             "MAVProxy's --out reads it)")
    parser.add_argument("--signing-key", metavar="FILE", help="sign what is sent (passphrase file)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    add_airframe_option(parser)
    parser.set_defaults(run=run)


def config_from_args(args: argparse.Namespace) -> HilConfig:
    from groundstation.hil.bridge import HilConfig
    from groundstation.hil.lockstep import LockstepOption
    from groundstation.hil.plant import PlantConfig
    from groundstation.hil.vision import VisionConfig

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be a positive number of seconds, got "
                         f"{args.duration!r}")
    if args.runs is not None and args.runs < 1:
        raise ValueError(f"--runs must be at least 1, got {args.runs}")
    if not (math.isfinite(args.board_timeout) and args.board_timeout > 0):
        raise ValueError(f"--board-timeout must be a positive number of seconds, got "
                         f"{args.board_timeout!r}")
    if not args.speed > 0:  # nan too
        raise ValueError(f"--speed must be positive (inf: as fast as possible), got "
                         f"{args.speed!r}")
    if args.state_rate is not None and not (math.isfinite(args.state_rate)
                                            and 0 <= args.state_rate <= 1000):
        raise ValueError(f"--state-rate must be 0..1000 Hz, got {args.state_rate!r}")
    if not (math.isfinite(args.vision) and 0 <= args.vision <= 500):
        raise ValueError(f"--vision must be 0..500 Hz, got {args.vision!r}")
    return HilConfig(seed=args.seed, duration_s=args.duration, runs=args.runs,
                     lockstep=LockstepOption(args.lockstep), state_rate_hz=args.state_rate,
                     speed=args.speed, board_timeout_s=args.board_timeout,
                     plant=PlantConfig(vision=VisionConfig(rate_hz=args.vision),
                                       mag_offset_gauss=_mag_offset(args.mag_offset)))


def _mag_offset(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) and abs(v) <= 10.0 for v in values):
        raise ValueError(f"--mag-offset must be three numbers X,Y,Z in gauss (|v| <= 10), "
                         f"got {text!r}")
    return values  # type: ignore[return-value]


def run(args: argparse.Namespace) -> int:
    from groundstation.hil.bridge import HilBridge
    from groundstation.link.protocol import load_signing_key

    config = config_from_args(args)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    log = None if args.quiet else _log
    bridge = HilBridge(args.connection, config, airframe_from_args(args), key,
                       forward=args.forward, log=log)
    previous = signal.signal(signal.SIGTERM, lambda *_: bridge.stop())
    try:
        report = bridge.run()
    except KeyboardInterrupt:
        bridge.stop()
        report = bridge.report
    finally:
        signal.signal(signal.SIGTERM, previous)
    # the runs are over: a Ctrl-C now (one that came as the last run ended by itself) must
    # not cut the summary short
    interrupt = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return _summarise(args, config, bridge, report, log)
    finally:
        signal.signal(signal.SIGINT, interrupt)


def _summarise(args: argparse.Namespace, config: HilConfig, bridge: HilBridge,
               report: HilReport, log) -> int:
    stall = _stall(config, report)
    if args.json:
        print_json({**report.as_dict(), "runs": [r.as_dict() for r in bridge.runs],
                    "completed": stall is None})
    elif log is not None:
        log(f"{report.sim_time_s:.1f} s simulated in {report.steps} steps, "
            f"{'lockstep' if report.lockstep else 'real time'}; max |roll| "
            f"{report.max_abs_roll_deg:.2f} deg, max |pitch| {report.max_abs_pitch_deg:.2f} "
            f"deg, drift {report.position_drift_m:.3f} m "
            f"({report.stopped_because or 'stopped'})")
    if stall is not None:
        _log(stall)  # an error, so printed even with --quiet
        return 1
    return 0


def _stall(config: HilConfig, last: HilReport) -> str | None:
    """Why a run with a ``--duration`` could not finish it, or None. Only the last run
    counts: with ``--runs N`` the ones before may end as the board restarts; a stop asked
    for (Ctrl-C, SIGTERM) is no failure."""
    if config.duration_s is None or last.stopped_because in ("duration", "stopped"):
        return None
    return (f"the run could not finish: {last.stopped_because} at {last.sim_time_s:.2f} s "
            f"of {config.duration_s:g} s simulated ({last.resent_samples} samples resent, "
            f"{last.unanswered_steps} steps without an answer)")


def _log(line: str) -> None:
    sys.stderr.write(f"aliv hil: {line}\n")
    sys.stderr.flush()
