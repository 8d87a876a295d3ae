"""``aliv scenario``: the seed's closed-loop simulations, with figures and step metrics."""

from __future__ import annotations

import argparse
from pathlib import Path

from aliv.commands.choices import FEEDBACK_MODES, SENSOR_NOISE, SHAPINGS, TRIM_ERROR_US
from aliv.commands.common import add_airframe_option, airframe_from_args, print_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("scenario")
    parser.add_argument("name", nargs="?", help="scenario name (see --list)")
    parser.add_argument("--list", action="store_true", help="name the scenarios and exit")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    parser.add_argument("--plot", metavar="OUT.png", help="write the responses as a figure")
    parser.add_argument("--gains-from", choices=("seed", "model"), default="seed",
                        help="design the LQR on the seed's (22)-(23) or on our linearisation")
    parser.add_argument("--trim-error-us", type=float, default=TRIM_ERROR_US, metavar="US",
                        help="trim-fault: the servo trim error on s_phi2, us (default "
                             f"{TRIM_ERROR_US:g}; negative drifts left)")
    parser.add_argument("--feedback", choices=tuple(FEEDBACK_MODES),
                        help="what the controller is fed: truth (the plant's states) or "
                             "estimators (the seed's EKF and altitude KF, as on the vehicle); "
                             "default: the scenario's own")
    parser.add_argument("--shaping", choices=SHAPINGS,
                        help="the commands as steps (none) or shaped as PX4's attitude "
                             "controller shapes them (px4: the yaw-rate setpoint MC_YAW_P "
                             "times the error within MC_YAWRATE_MAX 200 deg/s, with its "
                             "feed-forward; tilt within MPC_TILTMAX_AIR); default: the "
                             "scenario's own (px4 for yaw-motors-servos, else none)")
    parser.add_argument("--sensor-noise", choices=SENSOR_NOISE, default="default",
                        help="the simulated sensors' noise: aliv's defaults (MEMS datasheets) "
                             "or what the seed's R implies (0.30 m/s^2, 13 deg, 20 Pa; "
                             "docs/model.md); default: default")
    parser.add_argument("--json", action="store_true", help="print JSON")
    add_airframe_option(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from analysis.control.linear_model import seed_describes
    from analysis.simulation.closed_loop import SimulationConfig
    from analysis.simulation.scenarios import SCENARIOS, run_scenario
    from analysis.simulation.sensor_noise import noise_beside_r, sensors_for

    if args.list:
        for s in SCENARIOS.values():
            print(f"{s.name:20s} {s.figure:7s} {s.description}")
        return 0
    if not args.name:
        raise ValueError("a scenario name is needed (aliv scenario --list names them)")
    if args.name not in SCENARIOS:
        raise ValueError(f"unknown scenario {args.name!r}; one of: {', '.join(SCENARIOS)}")
    plot_path = Path(args.plot) if args.plot else None
    if plot_path is not None and not plot_path.parent.exists():
        raise ValueError(f"--plot: folder {plot_path.parent} does not exist")
    airframe = airframe_from_args(args)
    if args.gains_from == "seed" and not seed_describes(airframe):
        raise ValueError("--gains-from seed: the seed's (22)-(23) describe ALIV3 only; for "
                         "this airframe use --gains-from model")
    if not abs(args.trim_error_us) <= 200.0:
        raise ValueError(f"--trim-error-us: {args.trim_error_us:g} outside -200..200 us")
    config = SimulationConfig(sensors=sensors_for(args.sensor_noise))
    result = run_scenario(args.name, seed=args.seed, airframe=airframe, config=config,
                          gains_from=args.gains_from, trim_error_us=args.trim_error_us,
                          feedback=args.feedback, shaping=args.shaping)
    if plot_path is not None:
        from analysis.simulation.figures import scenario_figure

        fig = scenario_figure(result)  # est-*: the estimates against the truth
        try:
            fig.savefig(plot_path, dpi=110)
        except OSError as exc:
            raise ValueError(f"--plot: cannot write {plot_path} ({exc.strerror})") from None
    data = result.as_dict()
    data["sensor_noise"] = {"name": args.sensor_noise, **noise_beside_r(config.sensors)}
    if args.json:
        print_json(data)
        return 0
    print(f"{data['name']}: {result.scenario.description} ({result.scenario.figure}), "
          f"{data['duration_s']:.0f} s, seed {data['seed']}, fed {data['feedback']}")
    print(f"{'signal':10s} {'step':>7s} {'rise s':>8s} {'settle s':>9s} {'overshoot%':>11s} "
          f"{'ss error':>9s} {'peak |.|':>9s} {'damping':>8s} {'ring Hz':>8s}")
    for name, m in data["signals"].items():
        print(f"{name:10s} " + " ".join(
            f"{_fmt(m[k]):>{w}s}" for k, w in (("step", 7), ("rise_time_s", 8),
                                               ("settling_time_s", 9), ("overshoot_pct", 11),
                                               ("steady_state_error", 9), ("peak_abs", 9),
                                               ("damping_ratio", 8), ("ringing_hz", 8))))
    for key, value in data.items():
        if key not in ("name", "duration_s", "seed", "signals", "feedback", "sensor_noise"):
            print(f"{key}: {_fmt(value) if isinstance(value, float) else value}")
    noise = data["sensor_noise"]
    print(f"sensor noise {noise['name']} (1 sigma, simulated / the seed's R): accelerometer "
          f"{noise['accel_m_s2']['simulated']:.3g} / {noise['accel_m_s2']['seed_r']:.3g} m/s^2, "
          f"magnetometer {noise['mag_angle_deg']['simulated']:.3g} / "
          f"{noise['mag_angle_deg']['seed_r']:.3g} deg, barometer "
          f"{noise['baro_pa']['simulated']:.3g} / {noise['baro_pa']['seed_r']:.3g} Pa")
    if plot_path is not None:
        print(f"figure: {plot_path}")
    return 0


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"
