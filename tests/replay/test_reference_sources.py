"""What PX4's own estimate rested on (``aliv estimate --json``: ``reference_sources``), and its
yaw and height not scored where it rested on a source the rerun lacks."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from aliv.main import main
from flightdata.schema import ESTIMATOR_SOURCES
from flightdata.topics import table
from replay.estimate import estimate
from replay.formats.reader import open_log
from replay.reference_sources import reference_sources
from replay.synthetic import synthetic_flight
from tests.helpers import flight_path


@pytest.mark.reallogs
def test_a_px4_1_14_log_says_it_fused_the_magnetometer_and_the_barometer(capsys):
    assert main(["estimate", str(flight_path("ulog/quadrotor_local.ulg")), "--json"]) == 0
    sources = json.loads(capsys.readouterr().out)["reference_sources"]
    assert sources["yaw"] == "mag_3d" and sources["height"] == "baro_hgt"
    assert sources["comparable"] == {"yaw": True, "height": True}
    assert sources["fused"]["ev_yaw"] == 0.0 and sources["fused"]["baro_hgt"] == 1.0


@pytest.mark.reallogs
def test_an_older_log_is_read_from_its_control_mode_flags():
    flight = open_log(flight_path("ulog/sample_log_small.ulg"))
    assert "estimator_sources" in flight.topics
    sources = reference_sources(flight)
    assert sources["yaw"] == "mag_hdg" and sources["height"] == "baro_hgt"


def _vision_aided(seconds: float = 20.0):
    """A synthetic flight whose vehicle estimate (no truth) rested on external vision."""
    flight = synthetic_flight(seconds, seed=5)
    t = flight.topics["attitude"]["t"]
    flags = {name: np.zeros(t.size) for name, _ in ESTIMATOR_SOURCES}
    flags.update(in_air=np.ones(t.size), ev_yaw=np.ones(t.size), ev_hgt=np.ones(t.size),
                 ev_pos=np.ones(t.size))
    topics = {k: v for k, v in flight.topics.items() if k != "truth"}
    topics["estimator_sources"] = table("estimator_sources", {"t": t, **flags})
    return replace(flight, topics=topics)


def test_yaw_and_height_resting_on_vision_are_not_scored_against_the_rerun():
    est = estimate(_vision_aided(), "full")
    s = est.summary
    assert s["reference"] == "onboard"
    assert s["reference_sources"]["yaw"] == "ev_yaw"
    assert s["reference_sources"]["comparable"] == {"yaw": False, "height": False}
    assert s["attitude_rmse_deg"]["yaw"] is None and s["altitude_rmse_m"] is None
    assert s["attitude_rmse_deg"]["roll"] is not None  # roll and pitch still compare
    assert isinstance(s["not_comparable"]["attitude_rmse_deg.yaw"], float)
    assert any("ev_yaw" in w and "not comparable" in w for w in s["warnings"])


def test_a_flight_that_does_not_say_has_no_sources():
    assert reference_sources(synthetic_flight(5.0)) is None
    assert estimate(synthetic_flight(5.0), "seed").summary["reference_sources"] is None


@pytest.mark.reallogs
def test_px4s_own_innovations_stand_beside_the_ins_reruns(capsys):
    """quadrotor_local (PX4 1.14) logs its magnetometer's and barometer's aid sources: their
    innovations, variances and test ratios, read into topics aid_mag and aid_baro_hgt, and
    reported beside the INS EKF's groups of the same sensors."""
    flight = open_log(flight_path("ulog/quadrotor_local.ulg"))
    mag = flight.topics["aid_mag"]
    assert {"innovation_0", "innovation_2", "test_ratio_1", "fused"} <= set(mag)
    assert main(["estimate", str(flight_path("ulog/quadrotor_local.ulg")), "--estimator", "ins",
                 "--json"]) == 0
    beside = json.loads(capsys.readouterr().out)["onboard_innovations"]
    assert set(beside) == {"mag", "baro_hgt"}
    for source, group, axes in (("mag", "mag", 3), ("baro_hgt", "baro", 1)):
        px4, rerun = beside[source]["px4"], beside[source]["rerun"]
        assert beside[source]["rerun_group"] == group
        assert len(px4["innovation_rms"]) == len(rerun["innovation_rms"]) == axes
        assert px4["samples"] > 50 and rerun["samples"] > 50
        assert 0.0 <= px4["fused_fraction"] <= 1.0 and px4["gate_sigmas"] > 0
