"""A vision-aided PX4 flight, made here: PX4 SITL (instance 9) flown by ``aliv hil --vision 30``
with its EKF2 on external vision (position, velocity, heading, and height as its reference;
no GNSS, no magnetometer, as indoors) and the compass disturbed by a hard-iron offset, as
beside steel. ``aliv estimate --estimator ins`` on PX4's ULog fuses the vision observations
PX4 logged it fused and follows PX4; without them (the rerun on the magnetometer) it is tens
of degrees off, and a log without the observations is not scored against PX4's yaw and height.

The log is a fixture of this module (one flight, some seconds on this machine).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from replay.estimate import estimate
from replay.formats.reader import open_log
from tests.px4_sitl import AlivHil, Px4, aliv, flight_test, generate_airframe

pytestmark = [pytest.mark.px4, pytest.mark.realtime]
INSTANCE = 9
#: PX4's EKF2 on vision (EKF2_EV_CTRL 15: horizontal and vertical position, velocity, yaw;
#: EKF2_HGT_REF 3: vision; no GNSS; EKF2_MAG_TYPE 5: no magnetometer)
EV_PARAMS = {"EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0, "EKF2_MAG_TYPE": 5}
MAG_OFFSET = "0.15,0.1,0"  # gauss, body FRD: ~40 deg of heading error at this site's field


@pytest.fixture(scope="module")
def vision_log(tmp_path_factory) -> Path:
    """PX4's ULog of a yaw-90 flight test on vision."""
    folder = tmp_path_factory.mktemp("px4-vision")
    airframe = generate_airframe(folder)
    with airframe.open("a", encoding="utf-8") as script:
        script.write("\n# the vision-aided test's EKF2\n" + "".join(
            f"param set-default {name} {value}\n" for name, value in EV_PARAMS.items()))
    hil = AlivHil(INSTANCE, "--seed", "3", "--vision", "30", "--mag-offset", MAG_OFFSET)
    px4 = Px4(folder / "px4", airframe, INSTANCE)
    try:
        run = flight_test(px4, "yaw-90")
    finally:
        px4.stop()
        summary = hil.stop()
    assert run.returncode == 0, run.stderr
    assert summary["vision_messages"] > 600  # 30 Hz over the flight
    (log,) = px4.ulogs()
    kept = folder / "vision.ulg"
    shutil.copyfile(log, kept)
    return kept


def test_px4_flew_on_the_vision_and_logged_what_it_fused(vision_log):
    flight = open_log(vision_log)
    for name in ("ev_pos", "ev_hgt", "ev_yaw", "ev_vel"):
        aid = flight.topics[f"aid_{name}"]
        assert aid["fused"].mean() > 0.9, name
    result = aliv("estimate", str(vision_log), "--estimator", "ins", "--json")
    assert result.returncode == 0, result.stderr
    sources = json.loads(result.stdout)["reference_sources"]
    assert sources["yaw"] == "ev_yaw" and sources["height"] == "ev_hgt"
    assert sources["fused"]["mag_3d"] == 0.0 and sources["fused"]["gps"] == 0.0


def test_the_ins_rerun_on_px4s_sources_is_within_3_deg_and_half_a_metre_of_px4(vision_log):
    result = aliv("estimate", str(vision_log), "--estimator", "ins", "--json")
    assert result.returncode == 0, result.stderr
    s = json.loads(result.stdout)
    assert {"ev_pos", "ev_hgt", "ev_yaw", "ev_vel"} <= set(s["inputs_used"])
    assert "mag" not in s["inputs_used"] and "gps_height" not in s["inputs_used"]
    assert s["reference_sources"]["comparable"] == {"yaw": True, "height": True}
    onboard = s["other_references"]["onboard"]
    assert onboard["attitude_rmse_deg"]["yaw"] < 3.0
    assert onboard["altitude_rmse_m"] < 0.5
    assert s["attitude_rmse_deg"]["yaw"] < 3.0  # and the truth
    # PX4's own innovations and test ratios beside the rerun's
    yaw = s["onboard_innovations"]["ev_yaw"]
    assert yaw["rerun_group"] == "ev_yaw" and yaw["px4"]["fused_fraction"] > 0.9
    assert yaw["px4"]["gate_sigmas"] == pytest.approx(2.6, abs=0.01)  # EKF2_HDG_GATE
    px4_rms, rerun_rms = yaw["px4"]["innovation_rms"][0], yaw["rerun"]["innovation_rms"][0]
    assert rerun_rms == pytest.approx(px4_rms, rel=0.5)
    assert yaw["rerun"]["over_gate_fraction"] < 0.01


def test_on_the_disturbed_compass_the_rerun_would_be_far_from_px4(vision_log):
    """What the vision is worth here: without PX4's sources (the log's estimator flags gone)
    the INS EKF takes its heading from the magnetometer, which the hard iron turns."""
    flight = open_log(vision_log)
    topics = {k: v for k, v in flight.topics.items() if k != "estimator_sources"}
    on_the_compass = estimate(replace(flight, topics=topics), "ins").summary
    assert "mag" in on_the_compass["inputs_used"] and "ev_yaw" not in on_the_compass[
        "inputs_used"]
    assert on_the_compass["other_references"]["onboard"]["attitude_rmse_deg"]["yaw"] > 5.0


def test_without_the_vision_observations_px4s_yaw_and_height_are_not_scored(vision_log):
    """The same flight with the aid source topics and the simulator's truth gone: PX4 is the
    reference, its heading and height rest on vision the log no longer has."""
    flight = open_log(vision_log)
    topics = {k: v for k, v in flight.topics.items()
              if not k.startswith("aid_") and k != "truth"}
    s = estimate(replace(flight, topics=topics), "ins").summary
    assert s["reference"] == "onboard"
    assert s["reference_sources"]["comparable"] == {"yaw": False, "height": False}
    assert s["attitude_rmse_deg"]["yaw"] is None and s["altitude_rmse_m"] is None
    assert any("ev_yaw" in w and "not comparable" in w for w in s["warnings"])
