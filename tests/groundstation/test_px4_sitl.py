"""The ALIV3 on a real PX4: PX4 SITL (../shared/px4-sitl, v1.14) with the airframe
``aliv model px4-airframe`` generates, flown by ``aliv hil`` and commanded by
``aliv flight-test`` (:mod:`tests.px4_sitl` starts each pair on an instance of its own).

What is checked is the issue's done-when, from aliv's truth (PX4 SITL keeps the
HIL_STATE_QUATERNION aliv sends as its ``*_groundtruth`` topics, which it logs):

- the hover: 60 s at 2.5 m, altitude within 0.3 m, drift under 0.5 m, roll and pitch under
  3 deg, no failsafe, every lockstep step answered; PX4 mixes as
  :mod:`analysis.control.px4_allocation` says it does, with the theta servos yawing;
  ``aliv estimate`` on PX4's ULog within 1 deg of the truth, PX4's EKF2 beside it;
- two hovers with one seed: the same flight (and what in PX4 keeps it from being the same
  bit for bit, measured);
- the roll step settles within 3 s; yaw-90 and yaw-360 complete, their peak yaw rate
  against MC_YAWRATE_MAX (the seed's 200 deg/s);
- the ends that are not a completed flight: a failsafe, a refused arm, PX4 killed in the
  air (a new run on the ground, ``aliv hil`` not restarted), ``aliv hil`` killed under a
  waiting PX4;
- on the ground after a flight: ``aliv logs`` byte for byte over FTP and the log protocol,
  through ``aliv monitor --out`` and after a cut; PX4's events printed and recorded;
- the bench day (docs/bench-workflow.md), whose first flight is the first hover.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from pyulog import ULog

from analysis.control.px4_allocation import allocation_matrix, px4_geometry
from analysis.model.frames import quaternion_to_euler
from analysis.simulation.scenarios import run_scenario
from flightdata.recording.foxglove import LOG_TOPIC
from groundstation.hil.messages import Home
from groundstation.link.protocol import free_udp_port
from groundstation.parameters.files import load_param_file
from tests.helpers import wait_for
from tests.px4_sitl import (
    ALIV,
    START_S,
    AlivHil,
    FlightTestProcess,
    FlightTestRun,
    Monitor,
    Px4,
    aliv,
    flight_test,
    generate_airframe,
    px4_command,
)

pytestmark = [pytest.mark.px4, pytest.mark.realtime]
DEG = math.pi / 180.0
ALTITUDE_M = 2.5
HOME_ALT_M = Home().alt_m  # aliv hil's ground, AMSL


@pytest.fixture(scope="module")
def airframe(tmp_path_factory) -> Path:
    return generate_airframe(tmp_path_factory.mktemp("px4-airframe"))


class Pair:
    """aliv hil and PX4 on one instance, stopped in the right order at the end."""

    def __init__(self, workdir: Path, airframe: Path, instance: int, *hil_args: str) -> None:
        self.hil = AlivHil(instance, *hil_args)
        self.px4 = Px4(workdir, airframe, instance)

    def close(self) -> dict:
        self.px4.stop()
        return self.hil.stop()


def fly(tmp: Path, airframe: Path, instance: int, scenario: str, *extra: str) -> dict:
    """One flight test on a fresh pair: the flight test's result, aliv hil's summary, the
    ULog PX4 wrote."""
    pair = Pair(tmp / f"px4-{instance}", airframe, instance, "--seed", "3")
    try:
        run = flight_test(pair.px4, scenario, *extra)
    finally:
        summary = pair.close()
    assert run.returncode == 0, run.stderr
    return {"run": run.result, "hil": summary, "ulog": pair.px4.ulogs()[-1],
            "stderr": run.stderr}


def truth_in(ulog: Path, window: dict) -> dict[str, np.ndarray]:
    """aliv's truth over the flight test's window (vehicle time, which is aliv's in
    lockstep): PX4's groundtruth topics."""
    topics = {d.name: d.data for d in ULog(str(ulog)).data_list
              if d.name in ("vehicle_local_position_groundtruth",
                            "vehicle_attitude_groundtruth")}
    pos, att = topics["vehicle_local_position_groundtruth"], topics["vehicle_attitude_groundtruth"]
    t0, t1 = window["t_boot_start_s"] * 1e6, window["t_boot_end_s"] * 1e6
    p = (pos["timestamp"] >= t0) & (pos["timestamp"] <= t1)
    a = (att["timestamp"] >= t0) & (att["timestamp"] <= t1)
    q = np.column_stack([att[f"q[{i}]"][a] for i in range(4)])
    euler = quaternion_to_euler(q)
    return {"t": pos["timestamp"][p] * 1e-6, "x": pos["x"][p], "y": pos["y"][p],
            "z": pos["z"][p], "t_att": att["timestamp"][a] * 1e-6,
            "roll": euler[:, 0], "pitch": euler[:, 1], "yaw": euler[:, 2]}


def estimate_in(ulog: Path, window: dict) -> dict[str, np.ndarray]:
    """PX4's own position estimate (``vehicle_local_position``) over the window."""
    pos = next(d.data for d in ULog(str(ulog), ["vehicle_local_position"]).data_list
               if d.multi_id == 0)
    t0, t1 = window["t_boot_start_s"] * 1e6, window["t_boot_end_s"] * 1e6
    p = (pos["timestamp"] >= t0) & (pos["timestamp"] <= t1)
    return {"t": pos["timestamp"][p] * 1e-6, "z": pos["z"][p]}


@pytest.fixture(scope="module")
def bench_day(tmp_path_factory, airframe) -> dict:
    """The bench day as docs/bench-workflow.md tells it, on instance 1: a HIL hover with aliv
    monitor recording beside it; its log downloaded; aliv estimate --estimator ins on it
    (against aliv's truth, which PX4 logs from aliv hil's HIL_STATE_QUATERNION, and PX4's
    EKF2); aliv tune --estimator ins; the tuned EKF2_* file pushed to the PX4; a second hover;
    its log downloaded, aliv estimate again. Its first flight is also the first of
    :func:`hovers`."""
    tmp = tmp_path_factory.mktemp("bench-day")
    # the ground station first, as at the bench; the flight test as soon as PX4 is up, as
    # :func:`fly` starts it (so that both hovers arm at about the same vehicle time)
    monitor = Monitor(tmp / "recordings", "--no-params")
    pair = Pair(tmp / "px4", airframe, 1, "--seed", "3")
    day: dict = {"logs": tmp / "logs", "tuned": tmp / "ekf2-tuned.toml"}
    try:
        day["first"] = flight_test(pair.px4, "hover")
        assert day["first"].returncode == 0, day["first"].stderr
        monitor.wait_for_definitions()  # read over FTP meanwhile
        day["log_1"] = _download_latest(pair.px4, day["logs"])
        day["before"] = _estimate(day["log_1"], "--estimator", "ins")
        tune = aliv("tune", str(day["log_1"]), "--estimator", "ins", "-o", str(day["tuned"]),
                    "--json")
        assert tune.returncode == 0, tune.stderr
        day["tuning"] = json.loads(tune.stdout)
        push = aliv("params", pair.px4.api, "push", str(day["tuned"].with_suffix(".params")),
                    "--json")
        assert push.returncode == 0, push.stdout + push.stderr
        day["second"] = flight_test(pair.px4, "hover")
        assert day["second"].returncode == 0, day["second"].stderr
        day["log_2"] = _download_latest(pair.px4, day["logs"])
        day["after"] = _estimate(day["log_2"], "--estimator", "ins")
        day["px4_ulogs"] = pair.px4.ulogs()
    finally:
        day["monitor"] = monitor.stop()
        day["hil"] = pair.close()
    return day


@pytest.fixture(scope="module")
def hovers(tmp_path_factory, airframe, bench_day) -> list[dict]:
    """The hover flown twice with one seed, each on a PX4 of its own: the bench day's first
    flight (the log PX4 wrote for it, which its download equals byte for byte), and one more
    on instance 2. aliv hil's summary of the bench day covers both of its flights."""
    first = {"run": bench_day["first"].result, "hil": bench_day["hil"],
             "ulog": bench_day["px4_ulogs"][0], "stderr": bench_day["first"].stderr}
    return [first, fly(tmp_path_factory.mktemp("hovers"), airframe, 2, "hover")]


def test_the_generated_airframe_holds_a_60_s_hover_at_2_5_m(hovers):
    flight = hovers[0]
    result, summary = flight["run"], flight["hil"]
    assert result["completed"] and result["stopped_because"] is None
    assert result["duration_s"] == 60.0
    assert not any("failsafe" in m["text"].lower() for m in result["vehicle_messages"])
    assert summary["lockstep"] and summary["unanswered_steps"] == 0
    truth = truth_in(flight["ulog"], result["window"])
    assert truth["t"][-1] - truth["t"][0] > 59.0
    height = -truth["z"]
    assert np.max(np.abs(height - ALTITUDE_M)) < 0.3
    drift = np.hypot(truth["x"] - truth["x"][0], truth["y"] - truth["y"][0])
    assert np.max(drift) < 0.5
    assert np.max(np.abs(truth["roll"])) < 3 * DEG
    assert np.max(np.abs(truth["pitch"])) < 3 * DEG
    # the telemetry says what PX4 estimated (its LOCAL_POSITION_NED), and that estimate is
    # the truth within PX4's own error: its height origin is set on the ground from the
    # barometer, so it can sit ~0.15 m off aliv's ground (CI saw 0.147 m)
    figures = result["figures"]
    estimate = -np.mean(estimate_in(flight["ulog"], result["window"])["z"])
    assert abs(figures["altitude_mean_m"] - estimate) < 0.05
    assert abs(estimate - np.mean(height)) < 0.3
    print(f"hover, truth: height {height.min():.3f}..{height.max():.3f} m, drift "
          f"{drift.max():.3f} m, |roll| {np.degrees(np.abs(truth['roll']).max()):.2f} deg, "
          f"|pitch| {np.degrees(np.abs(truth['pitch']).max()):.2f} deg; telemetry {figures}")


def test_px4_mixes_as_the_allocation_model_says_and_yaws_on_the_theta_servos(hovers):
    """PX4's own log: actuator_motors and actuator_servos against vehicle_torque_setpoint and
    vehicle_thrust_setpoint, fitted; the fit is PX4's mix, which the model predicted."""
    data = {d.name: d.data for d in ULog(str(hovers[0]["ulog"])).data_list
            if d.name in ("vehicle_torque_setpoint", "vehicle_thrust_setpoint",
                          "actuator_motors", "actuator_servos")}
    torque, thrust = data["vehicle_torque_setpoint"], data["vehicle_thrust_setpoint"]
    predicted = allocation_matrix(px4_geometry())
    for topic, count, offset in (("actuator_motors", 4, 0), ("actuator_servos", 4, 4)):
        rows = data[topic]
        t = rows["timestamp"]
        x = np.column_stack([np.interp(t, torque["timestamp"], torque[f"xyz[{i}]"])
                             for i in range(3)]
                            + [np.interp(t, thrust["timestamp"], thrust["xyz[2]"])])
        for k in range(count):
            y = rows[f"control[{k}]"]
            use = np.isfinite(y) & (np.abs(x[:, 3]) > 0.05)  # flying, not disarmed
            if topic == "actuator_motors":
                use &= (y > 0.02) & (y < 0.98)  # unsaturated
            fit, *_ = np.linalg.lstsq(x[use], y[use], rcond=None)
            expected = predicted[offset + k, [0, 1, 2, 5]]
            assert np.allclose(fit, expected, atol=0.03), (topic, k, fit, expected)
    servos = data["actuator_servos"]
    flying = np.abs(np.interp(servos["timestamp"], thrust["timestamp"], thrust["xyz[2]"])) > 0.05
    assert np.nanstd(servos["control[2]"][flying]) > 0  # s_theta2 yaws
    assert np.allclose(servos["control[0]"][flying], 0.0)  # s_phi2: centred


def test_aliv_estimate_on_px4s_ulog_is_within_a_degree_of_the_truth(hovers):
    done = subprocess.run([ALIV, "estimate", str(hovers[0]["ulog"]), "--json"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["reference"] == "truth"
    rmse = report["attitude_rmse_deg"]
    assert rmse["roll"] < 1.0 and rmse["pitch"] < 1.0
    onboard = report["other_references"]["onboard"]["attitude_rmse_deg"]
    assert math.isfinite(onboard["roll"]) and math.isfinite(onboard["pitch"])
    print(f"full EKF against the truth: {rmse}; PX4's EKF2: {onboard}")


def test_two_hovers_with_one_seed_fly_the_same_hover(hovers):
    """Not bit for bit: PX4 SITL's rcS starts its modules in wall time while the lockstep
    clock already runs, and the flight test's commands reach PX4 at wall-clock moments, so
    each run's EKF2 and commands start at other steps (both measured and printed). The
    flights agree to centimetres."""
    first, second = hovers
    for flight in hovers:
        assert flight["run"]["completed"]
    a = truth_in(first["ulog"], first["run"]["window"])
    b = truth_in(second["ulog"], second["run"]["window"])
    t_a, t_b = a["t"] - a["t"][0], b["t"] - b["t"][0]
    gap = {k: np.max(np.abs(np.interp(t_a, t_b, b[k]) - a[k])) for k in ("x", "y", "z")}
    assert max(gap.values()) < 0.1, gap
    starts = [_ekf2_start_s(f["ulog"]) for f in hovers]
    arms = [next(p["t_boot_start_s"] for p in f["run"]["phases"] if p["name"] == "arm")
            for f in hovers]
    print(f"two hovers: largest gap x/y/z "
          f"{gap['x']:.4f}/{gap['y']:.4f}/{gap['z']:.4f} m; EKF2's first output at "
          f"{starts[0]:.3f} and {starts[1]:.3f} s; armed at {arms[0]:.3f} and {arms[1]:.3f} s")


def _ekf2_start_s(ulog: Path) -> float:
    for d in ULog(str(ulog), ["estimator_states"]).data_list:
        return float(d.data["timestamp"][0]) * 1e-6
    return math.nan


def test_the_roll_step_settles_within_3_s(tmp_path, airframe):
    flight = fly(tmp_path, airframe, 3, "att-step-roll")
    roll = flight["run"]["signals"]["roll_deg"]
    assert roll["step"] == 5.0
    assert roll["settling_time_s"] is not None and roll["settling_time_s"] < 3.0
    truth = truth_in(flight["ulog"], flight["run"]["window"])
    settled = truth["t_att"] - truth["t_att"][0] >= 1.0 + roll["settling_time_s"]
    assert np.max(np.abs(np.degrees(truth["roll"][settled]) - 5.0)) < 0.5
    print(f"att-step-roll on PX4: {roll}")


@pytest.mark.parametrize("scenario,instance", [("yaw-90", 4), ("yaw-360", 5)])
def test_the_yaw_manoeuvres_against_the_200_deg_s_of_the_seed(tmp_path, airframe, scenario,
                                                               instance):
    flight = fly(tmp_path, airframe, instance, scenario)
    figures = flight["run"]["figures"]
    limit = figures["yaw_rate_limit_deg_s"]
    assert limit == 200.0  # PX4's MC_YAWRATE_MAX, the seed's flight-test figure
    peak = figures["peak_yaw_rate_deg_s"]
    assert 0.9 * limit < peak < 1.5 * limit  # PX4 asks for the limit; the loop reaches it
    turned = 0.0 if scenario == "yaw-90" else 360.0
    assert abs(figures["yaw_turned_deg"] - turned) < 5.0
    assert figures["servo3_servo4_correlation"] < -0.9  # the theta servos, mirrored
    lqr = run_scenario(scenario).extra["peak_yaw_rate_deg_s"]
    print(f"{scenario}: PX4 peak {peak:.0f} deg/s (MC_YAWRATE_MAX {limit:g}), aliv's LQR "
          f"{lqr:.0f} deg/s")


@dataclass
class Landed:
    """A pair whose PX4 flew once (a hover ended by a failsafe) and waits on the ground, its
    log complete: what the ground-station tests below use."""

    pair: Pair
    failsafe: FlightTestRun
    ulog: Path
    tmp: Path


@pytest.fixture(scope="class")
def landed(tmp_path_factory, airframe):
    """GPS off in the air (PX4's own failure injection): PX4's failsafe lands it."""
    tmp = tmp_path_factory.mktemp("landed")
    pair = Pair(tmp / "px4", airframe, 6)
    try:
        test = FlightTestProcess(pair.px4, "hover")
        test.stderr.wait_for("offboard: holding", 300)
        assert "inject failure" in px4_command(pair.px4, "failure", "gps", "off")
        run = test.finish()
        pair.px4.stdout.wait_for("Disarmed by landing", 300)
        px4_command(pair.px4, "failure", "gps", "ok")
        (ulog,) = pair.px4.ulogs()  # PX4 logs from arming to disarming
        yield Landed(pair, run, ulog, tmp)
    finally:
        pair.close()


class TestOnTheGround:
    """One PX4 after a flight: the failsafe that ended it, its log brought home, PX4's
    events of a refused arm (one PX4 for all: its boot and flight are the costly part)."""

    def test_a_failsafe_ends_the_test_with_one_line(self, landed):
        run = landed.failsafe
        assert run.returncode == 1
        assert run.result["stopped_because"].startswith("failsafe:"), run.result
        assert "telling the vehicle to land" in run.stderr

    def test_logs_list_and_download_the_flight_byte_for_byte(self, landed):
        listed = aliv("logs", landed.pair.px4.api, "list", "--json")
        assert listed.returncode == 0, listed.stderr
        (entry,) = json.loads(listed.stdout)["logs"]
        on_disk = landed.ulog.read_bytes()
        assert entry["size"] == len(on_disk)
        assert entry["ftp_path"] == "/log/" + "/".join(landed.ulog.parts[-2:])
        for protocol, extra in (("ftp", ()), ("log", ("--no-ftp",))):
            folder = landed.tmp / f"download-{protocol}"
            done = aliv("logs", landed.pair.px4.api, "download", "--latest", "-o",
                        str(folder), "--json", *extra)
            assert done.returncode == 0, done.stderr
            (got,) = json.loads(done.stdout)["downloaded"]
            assert got["protocol"] == protocol and got["complete"], got
            assert Path(got["path"]).read_bytes() == on_disk
            print(f"aliv logs download over {protocol}: {got['size']} bytes in "
                  f"{got['seconds']} s ({got['bytes_per_s'] / 1e6:.2f} MB/s)")
        again = aliv("logs", landed.pair.px4.api, "download", "--latest", "-o",
                     str(landed.tmp / "download-ftp"), "--json")
        assert json.loads(again.stdout)["downloaded"][0]["note"] == "already downloaded"

    def test_a_download_through_monitor_out_cut_mid_file_goes_on(self, landed):
        """aliv monitor on PX4's ground link forwards to aliv logs (as to QGroundControl);
        the monitor killed mid-file is the cut; the next run goes on from the part file."""
        port = free_udp_port()
        out = ("--out", f"udpout:127.0.0.1:{port}")
        folder = landed.tmp / "download-through-monitor"
        monitor = Monitor(None, "--no-params", *out)
        try:
            monitor.wait_for_definitions()
            download = subprocess.Popen(
                [ALIV, "logs", f"udpin:127.0.0.1:{port}", "download", "--latest", "-o",
                 str(folder), "--no-ftp", "--json"], stdout=subprocess.PIPE,
                stderr=subprocess.PIPE, text=True)
            wait_for("a part-downloaded log", lambda: any(
                p.stat().st_size > 0 for p in folder.glob("*.part")), START_S, poll_s=0.01)
            monitor.kill()
            cut_out, cut_err = download.communicate(timeout=START_S)
            assert download.returncode == 1, cut_err
            assert "run again to go on" in cut_err
            (part,) = folder.glob("*.part")
            kept = part.stat().st_size
            assert 0 < kept < landed.ulog.stat().st_size
            monitor = Monitor(None, "--no-params", *out)
            monitor.wait_for_definitions()
            done = aliv("logs", f"udpin:127.0.0.1:{port}", "download", "--latest", "-o",
                        str(folder), "--json")
        finally:
            monitor.stop()
        assert done.returncode == 0, done.stderr
        (got,) = json.loads(done.stdout)["downloaded"]
        assert got["resumed_from"] == kept and got["protocol"] == "ftp", got
        assert Path(got["path"]).read_bytes() == landed.ulog.read_bytes()
        assert not list(folder.glob("*.part"))
        print(f"cut after {kept} bytes; the rest over FTP through aliv monitor --out")

    def test_a_refused_arm_is_named_with_px4s_event_text_and_recorded(self, landed):
        """COM_ARMABLE 0: PX4's arming check reports through its events; aliv monitor on the
        ground link prints the event's text, the recording's /log keeps it, and no EVENT
        frame is left undecoded."""
        record = landed.tmp / "recordings"
        monitor = Monitor(record)
        try:
            monitor.wait_for_definitions()
            assert "COM_ARMABLE" in px4_command(landed.pair.px4, "param", "set",
                                                "COM_ARMABLE", "0")
            refused = flight_test(landed.pair.px4, "hover", "--ready-timeout", "5")
            monitor.stderr.wait_for("Vehicle is in safety configuration .arming check.", 60)
        finally:
            summary = monitor.stop()
        assert refused.returncode == 1
        assert refused.result["stopped_because"].startswith("PX4 refused to arm"), \
            refused.result
        assert "telling the vehicle to land" not in refused.stderr  # it never flew
        unknown = summary["link_errors"]["unknown_ids"]
        assert not {"410", "411", "290", "291", "380", "8"} & set(unknown), unknown
        events = summary["px4_events"]
        assert events["definitions"].endswith("of the vehicle"), events
        (mcap,) = [Path(p) for p in summary["recording"] if p.endswith(".mcap")]
        logged = [entry["message"] for entry in _log_entries(mcap)]
        assert "Vehicle is in safety configuration" in logged, logged[-20:]


def _log_entries(recording: Path) -> list[dict]:
    """The recording's Foxglove /log messages."""
    with recording.open("rb") as f:
        return [json.loads(message.data) for _, channel, message in
                make_reader(f).iter_messages(topics=[LOG_TOPIC])]


def test_px4_killed_in_the_air_and_started_again_is_a_new_run_on_the_ground(tmp_path,
                                                                           airframe):
    pair = Pair(tmp_path / "px4", airframe, 7, "--runs", "2")
    try:
        test = FlightTestProcess(pair.px4, "hover")
        test.stderr.wait_for("offboard: holding", 300)
        pair.px4.stop(signal.SIGKILL)
        lost = test.finish()
        assert lost.returncode == 1
        assert "lost the link" in lost.result["stopped_because"] or \
            "clock stopped" in lost.result["stopped_because"]
        pair.hil.stderr.wait_for(r"run 1 ended \(board disconnected\)", 60)
        pair.px4 = Px4(pair.px4.workdir, airframe, 7)  # the same folder, a new PX4 process
        again = flight_test(pair.px4, "att-step-roll")
        assert again.returncode == 0, again.stderr
        assert again.result["phases"][0]["name"] == "ready"  # from the ground, disarmed
    finally:
        pair.px4.stop()
        summary = pair.hil.wait()  # run 2 ends with the PX4 stopped: --runs 2 is done
    runs = summary["runs"]
    assert [r["stopped_because"] for r in runs][:1] == ["board disconnected"]
    assert len(runs) == 2 and runs[1]["armed_s"] > 0 and runs[1]["unanswered_steps"] == 0
    start = next(d.data for d in ULog(str(pair.px4.ulogs()[-1]),
                                      ["vehicle_global_position_groundtruth"]).data_list)
    assert abs(start["alt"][0] - HOME_ALT_M) < 0.05  # run 2 began on the ground


def test_aliv_hil_killed_under_a_waiting_px4_says_to_restart_it(tmp_path, airframe):
    """PX4 SITL connects to its simulator once (SimulatorMavlink::run): a restarted aliv hil
    is never connected to by the PX4 that waits for the old one, so it says so; a new PX4
    then starts on it."""
    first = AlivHil(8)
    px4 = Px4(tmp_path / "px4", airframe, 8)
    second = None
    try:
        px4.wait_ready()
        first.kill()
        second = AlivHil(8, "--board-timeout", "3")
        second.stderr.wait_for("connects to its simulator once", 60)
        px4.stop()
        px4 = Px4(tmp_path / "px4", airframe, 8)
        px4.wait_ready()
        # the generated values as a parameter file: PX4 holds every one of them
        params = tmp_path / "aliv3.params"
        made = subprocess.run([ALIV, "model", "px4-airframe", "--params", str(params),
                               "--sysid", "9"], capture_output=True, text=True, timeout=120)
        assert made.returncode == 0, made.stderr
        diff = subprocess.run([ALIV, "params", px4.api, "diff", str(params), "--json"],
                              capture_output=True, text=True, timeout=120)
        assert diff.returncode == 0, diff.stdout + diff.stderr
        px4.stop()
        second.stderr.wait_for(r"run 1 ended \(board disconnected\)", 60)
    finally:
        px4.stop()
        summary = second.stop() if second is not None else {}
    run = summary["runs"][0]
    assert run["lockstep"] and run["first_controls_after_s"] is not None
    assert run["stopped_because"] == "board disconnected"  # the second PX4, stopped


def _download_latest(px4: Px4, folder: Path) -> Path:
    done = aliv("logs", px4.api, "download", "--latest", "-o", str(folder), "--json")
    assert done.returncode == 0, done.stderr
    (got,) = json.loads(done.stdout)["downloaded"]
    assert got["complete"], got
    return Path(got["path"])


def _estimate(log: Path, *extra: str) -> dict:
    done = aliv("estimate", str(log), "--json", *extra)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_bench_workflow_end_to_end(bench_day):
    """The bench day (:func:`bench_day`): every step ran; the second flight flew the pushed
    values, and its innovations are more consistent. The figures of both flights are
    printed: the INS against the truth and EKF2, its NIS per sensor."""
    day = bench_day
    log_1, log_2 = day["log_1"], day["log_2"]
    assert log_1 != log_2 and len(list(day["logs"].glob("*.ulg"))) == 2
    assert log_1.read_bytes() == day["px4_ulogs"][0].read_bytes()
    before, after = day["before"], day["after"]
    assert before["reference"] == "truth"
    assert before["attitude_rmse_deg"]["roll"] < 1.0
    # the second flight flew the pushed values: PX4 logged them
    pushed = dict(load_param_file(day["tuned"].with_suffix(".params")).values())
    assert pushed and all(name.startswith("EKF2_") for name in pushed), pushed
    logged = ULog(str(log_2), []).initial_parameters
    for name, value in pushed.items():
        assert logged[name] == pytest.approx(value, rel=1e-5), name
    tuning = day["tuning"]
    assert tuning["improved"], tuning["notes"]
    # tuned on the first flight's innovations, the second flight's are more consistent
    # (measured: inside the 95 % bounds 0.14 of the time with PX4's defaults, 0.70 tuned)
    assert after["nis_inside_95"] > before["nis_inside_95"]
    print(f"bench workflow: flight 1 {_figures(day['first'].result, before)}; tuned "
          + ", ".join(f"{k} {v:.4g}" for k, v in pushed.items())
          + f" ({tuning['evaluations']} reruns); flight 2 "
          f"{_figures(day['second'].result, after)}")
    summary = day["monitor"]
    assert summary["recorder_error"] is None and summary["vehicles"]
    # the monitor beside it heard PX4's words of both flights, as events
    assert summary["px4_events"]["definitions"].endswith("of the vehicle")


def _figures(flight: dict, ins: dict) -> str:
    hover = flight["figures"]
    rmse = ins["attitude_rmse_deg"]
    onboard = ins["other_references"]["onboard"]["attitude_rmse_deg"]
    words = [f"altitude {hover['altitude_mean_m']:.2f} m",
             f"INS roll/pitch RMSE {rmse['roll']:.3f}/{rmse['pitch']:.3f} deg against the "
             f"truth (EKF2 {onboard['roll']:.3f}/{onboard['pitch']:.3f})"]
    nis = ", ".join(f"{k} {v['inside_95']:.3f} (mean {v['mean_nis']:.2f}, {v['dof']:g} dof)"
                    for k, v in ins["nis"].items() if v["samples"])
    words.append(f"INS NIS inside 95 % {ins['nis_inside_95']}: {nis}")
    return ", ".join(words)
