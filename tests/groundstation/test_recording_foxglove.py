"""Recordings that Foxglove shows fully: the map (foxglove.LocationFix), the log panel
(foxglove.Log), the vehicle model (foxglove.SceneUpdate) and the parameter channels.

Each recording is read back with the mcap library and every message of each Foxglove-type
channel is validated against the schema recorded with it (jsonschema): a live recording (the
simulated vehicle and the ground station) and a converted real ULog.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from aliv.main import main
from analysis.model.airframe import ALIV3
from analysis.model.rotors import rotor_axis
from flightdata.flight import Flight
from flightdata.recording import foxglove
from flightdata.recording.flight_writer import recorder_for, write_flight
from flightdata.recording.writer import Recorder
from groundstation.autopilot.endpoint import SimSettings, build_simulation
from groundstation.link.connection import LinkConfig
from groundstation.link.protocol import free_udp_port
from groundstation.station import GroundStation, StationConfig
from replay.formats.reader import open_log
from tests.helpers import flight_path, flying, wait_for

#: The channels whose every message is validated (by schema name).
CHECKED_SCHEMAS = ("foxglove.", "aliv.Parameter")
MAP_TOPICS = (foxglove.GPS_LOCATION_TOPIC, foxglove.LOCATION_TOPIC,
              foxglove.HOME_LOCATION_TOPIC, foxglove.TRUTH_LOCATION_TOPIC)


def _foxglove_messages(path: Path, topics: tuple[str, ...] | None = None
                       ) -> dict[str, list[tuple[str, dict[str, Any]]]]:
    """{topic: [(schema name, payload)]} of the Foxglove-type channels (or of ``topics``
    only), each payload validated against its recorded schema."""
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    out: dict[str, list[tuple[str, dict[str, Any]]]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema is None or not schema.name.startswith(CHECKED_SCHEMAS) or (
                    topics is not None and channel.topic not in topics):
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            validator = validators.get(schema.id)
            if validator is None:
                data = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(data)
                validator = validators[schema.id] = jsonschema.Draft202012Validator(data)
            payload = json.loads(message.data)
            validator.validate(payload)
            out.setdefault(channel.topic, []).append((schema.name, payload))
    return out


def _no_type_lists(schema: Any) -> None:
    """Foxglove cannot parse a schema whose ``type`` is a list (see the writer's doc)."""
    if isinstance(schema, dict):
        assert not isinstance(schema.get("type"), list), schema
        for value in schema.values():
            _no_type_lists(value)
    elif isinstance(schema, list):
        for value in schema:
            _no_type_lists(value)


def test_the_schemas_are_valid_and_named_as_foxglove_names_them() -> None:
    for topic, (name, schema) in foxglove.CHANNELS.items():
        jsonschema.Draft202012Validator.check_schema(schema)
        _no_type_lists(schema)
        assert schema["title"] == name, topic
    entity = foxglove.SCENE_UPDATE_SCHEMA["properties"]["entities"]["items"]
    assert {"timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "cubes",
            "cylinders", "arrows"} <= set(entity["properties"])
    levels = foxglove.LOG_SCHEMA["properties"]["level"]["oneOf"]
    assert [(c["title"], c["const"]) for c in levels] == [
        ("UNKNOWN", 0), ("DEBUG", 1), ("INFO", 2), ("WARNING", 3), ("ERROR", 4), ("FATAL", 5)]


def test_mavlink_severities_and_log_levels_map_to_foxglove_levels() -> None:
    # MAV_SEVERITY: EMERGENCY ALERT CRITICAL ERROR WARNING NOTICE INFO DEBUG
    assert [foxglove.level_of_severity(s) for s in range(8)] == [5, 5, 5, 4, 3, 2, 2, 1]
    assert [foxglove.level_of_severity(s) for s in (8, -1, None, "x")] == [0, 0, 0, 0]
    assert foxglove.level_of_name("ERROR") == foxglove.ERROR
    assert foxglove.level_of_name("warning") == foxglove.WARNING
    assert foxglove.level_of_name("EVENT") == foxglove.INFO
    assert foxglove.level_of_name("nonsense") == foxglove.UNKNOWN


def test_location_fix_refuses_positions_that_are_not_there() -> None:
    assert foxglove.location_fix(0, "f", math.nan, 8.5, 400.0) is None
    assert foxglove.location_fix(0, "f", 95.0, 8.5, 400.0) is None
    fix = foxglove.location_fix(1_500_000_000, "f", 47.4, 8.5, math.nan, 2.0, 3.0)
    assert fix is not None and fix["altitude"] == 0.0
    assert fix["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    assert fix["position_covariance"] == [4.0, 0, 0, 0, 4.0, 0, 0, 0, 9.0]
    assert fix["position_covariance_type"] == 2  # DIAGONAL_KNOWN
    jsonschema.validate(fix, foxglove.LOCATION_FIX_SCHEMA)


def _disc_axis(cylinder: dict[str, Any]) -> np.ndarray:
    q = cylinder["pose"]["orientation"]
    return Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).apply([0.0, 0.0, 1.0])


def _arrow_axis(arrow: dict[str, Any]) -> np.ndarray:
    q = arrow["pose"]["orientation"]
    return Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).apply([1.0, 0.0, 0.0])


def test_the_vehicle_model_tilts_rotors_2_and_4_as_the_servos_command() -> None:
    centre, gain = ALIV3.servo_centre_us, ALIV3.servo_gain_rad_per_us
    outputs = {"m1": 1500.0, "m2": 1500.0, "m3": 1500.0, "m4": 900.0,  # m4 stopped
               "s_phi2": centre + 100.0, "s_theta2": centre, "s_phi4": centre,
               "s_theta4": centre - 150.0}
    scene = foxglove.vehicle_scene(10**9, 3, outputs)
    jsonschema.validate(scene, foxglove.SCENE_UPDATE_SCHEMA)
    (entity,) = scene["entities"]
    assert entity["frame_id"] == "base_link_3" and entity["frame_locked"]
    assert len(entity["cubes"]) == 5  # the core and four arms
    rotors, arrows = entity["cylinders"], entity["arrows"]
    tilts = [(0.0, 0.0), (100.0 * gain, 0.0), (0.0, 0.0), (0.0, -150.0 * gain)]
    flip = np.array([1.0, -1.0, -1.0])  # FRD -> FLU
    frd_positions = [(1, 0, 0), (0, -1, 0), (-1, 0, 0), (0, 1, 0)]  # front, left, back, right
    for rotor, arrow, (phi, theta), r in zip(rotors, arrows, tilts, frd_positions,
                                             strict=True):
        p = rotor["pose"]["position"]
        np.testing.assert_allclose([p["x"], p["y"], p["z"]],
                                   flip * np.array(r) * ALIV3.arm_m, atol=1e-12)
        expected = flip * np.array(rotor_axis(phi, theta))  # n_i of (5), in FLU
        np.testing.assert_allclose(_disc_axis(rotor), expected, atol=1e-12)
        np.testing.assert_allclose(_arrow_axis(arrow), expected, atol=1e-12)
    assert _disc_axis(rotors[1])[1] < -0.1  # phi2 > 0 tilts rotor 2's thrust to the right
    hover_pwm = 1500.0
    assert arrows[0]["shaft_length"] == pytest.approx(
        0.06 * ALIV3.thrust_per_pwm2_n_per_us2 * hover_pwm**2)
    assert arrows[3]["shaft_length"] == 0.0  # below the minimum PWM: stopped
    meta = {kv["key"]: kv["value"] for kv in entity["metadata"]}
    assert meta["rotor2_tilt_phi_deg"] == f"{math.degrees(100 * gain):.1f}"
    assert meta["rotor4_tilt_theta_deg"] == f"{math.degrees(-150 * gain):.1f}"
    # no outputs: untilted
    idle = foxglove.vehicle_scene(0, 1, None)["entities"][0]
    for rotor in idle["cylinders"]:
        np.testing.assert_allclose(_disc_axis(rotor), [0, 0, 1], atol=1e-12)


def test_a_converted_aliv3_flight_draws_the_model_at_its_outputs(tmp_path: Path) -> None:
    t = 100.0 + np.arange(40) * 0.02  # 50 Hz: the model at most 10 Hz
    centre = ALIV3.servo_centre_us
    columns = {"t": t, "t_boot_s": t - 100.0, "sysid": np.full(t.shape, 2.0)}
    for m in foxglove.MOTORS:
        columns[m] = np.full(t.shape, 1400.0)
    columns["s_phi2"] = centre + np.linspace(0.0, 200.0, t.size)
    for s in ("s_phi4", "s_theta2", "s_theta4"):
        columns[s] = np.full(t.shape, centre)
    flight = Flight("ulog", tmp_path / "x.ulg", {"actuator_outputs": columns},
                    parameters={"MPC_XY_P": 0.95, "SYS_AUTOSTART": 4001.0},
                    parameter_changes=[(100.5, "MPC_XY_P", 1.1)],
                    messages=[(100.1, "CRITICAL", "motor 3 failed")])
    with recorder_for(tmp_path, {}) as rec:
        counts = write_flight(rec, flight)
    got = _foxglove_messages(rec.path)
    models = [p for _, p in got[foxglove.VEHICLE_MODEL_TOPIC]]
    assert len(models) == 8 and counts.foxglove == sum(len(v) for v in got.values())
    phis = [float(m["entities"][0]["metadata"][0]["value"]) for m in models]
    assert phis == sorted(phis) and phis[0] == 0.0 and phis[-1] > 10.0
    assert {m["entities"][0]["frame_id"] for m in models} == {"base_link_2"}
    params = [p for _, p in got[foxglove.PARAMETERS_TOPIC]]
    assert [(p["name"], p["value"], p["source"]) for p in params] == [
        ("MPC_XY_P", 0.95, "log start"), ("SYS_AUTOSTART", 4001.0, "log start"),
        ("MPC_XY_P", 1.1, "log change")]
    (logged,) = [p for _, p in got[foxglove.LOG_TOPIC]]
    assert logged["level"] == foxglove.FATAL and logged["message"] == "motor 3 failed"


@pytest.mark.reallogs
def test_a_converted_ulog_validates_on_every_foxglove_channel(tmp_path: Path, capsys) -> None:
    src = flight_path("ulog/sample_log_small.ulg")
    out = tmp_path / "small.mcap"
    assert main(["convert", str(src), "-o", str(out)]) == 0
    capsys.readouterr()
    flight = open_log(src)
    got = _foxglove_messages(out)
    gps = flight.topics["gps"]
    with_fix = int(np.sum(~(gps["fix_type"] < 2)))
    fixes = [p for _, p in got[foxglove.GPS_LOCATION_TOPIC]]
    assert len(fixes) == with_fix > 0
    assert fixes[0]["latitude"] == pytest.approx(float(gps["lat_deg"][gps["fix_type"] >= 2][0]))
    assert all(f["position_covariance_type"] == 1 for f in fixes)  # PX4's eph/epv: estimates
    logs = [p for _, p in got[foxglove.LOG_TOPIC]]
    assert [entry["message"] for entry in logs] == [text for _, _, text in flight.messages]
    assert [entry["level"] for entry in logs] == [
        foxglove.level_of_name(level) for _, level, _ in flight.messages]
    params = [p for _, p in got[foxglove.PARAMETERS_TOPIC]]
    assert len(params) == len(flight.parameters) + len(flight.parameter_changes)
    (the_set,) = [p for _, p in got[foxglove.PARAMETER_SET_TOPIC]]
    assert {p["name"]: p["value"] for p in the_set["parameters"]} == pytest.approx(
        flight.parameters)
    # not an ALIV3 (its outputs are not named): one untilted model, at the first pose
    (model,) = [p for _, p in got[foxglove.VEHICLE_MODEL_TOPIC]]
    assert model["entities"][0]["frame_id"] == "base_link_1"


def _motors_run(station: GroundStation) -> bool:
    row = station.latest(1, "actuator_outputs")
    return row is not None and all(row[m] >= ALIV3.motor_pwm_min_us for m in foxglove.MOTORS)


@pytest.mark.realtime
@pytest.mark.usefixtures("no_threads_left")
def test_a_live_recording_validates_on_every_foxglove_channel(tmp_path: Path) -> None:
    port = free_udp_port()
    # the demo scenario arms and takes off: STATUSTEXT, motors running
    endpoint = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{port}",
                                            scenario="demo"))
    recorder = Recorder(tmp_path)
    station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}")),
                            recorder=recorder)
    with flying(endpoint, station):
        counts = station.foxglove.counts
        models_since_running: list[int] = []  # the model count when the motors first ran

        def everything_seen() -> bool:
            several = (foxglove.GPS_LOCATION_TOPIC, foxglove.LOCATION_TOPIC,
                       foxglove.VEHICLE_MODEL_TOPIC, foxglove.PARAMETERS_TOPIC)
            once = (foxglove.HOME_LOCATION_TOPIC, foxglove.PARAMETER_SET_TOPIC)
            if not models_since_running and _motors_run(station):
                models_since_running.append(counts.get(foxglove.VEHICLE_MODEL_TOPIC, 0))
            return (all(counts.get(topic, 0) >= 2 for topic in several)
                    and all(counts.get(topic) for topic in once)
                    and counts.get(foxglove.LOG_TOPIC, 0) >= 3
                    and bool(models_since_running)
                    and counts[foxglove.VEHICLE_MODEL_TOPIC] > models_since_running[0] + 1)

        wait_for(lambda: f"every Foxglove channel (so far {counts})", everything_seen, 120.0,
                 step=lambda: station.poll(0.05))
    assert station.recorder_error is None
    got = _foxglove_messages(recorder.path)
    assert {name for topic in got for name, _ in got[topic]} == {
        "foxglove.LocationFix", "foxglove.Log", "foxglove.SceneUpdate", "aliv.Parameter",
        "aliv.ParameterSet", "foxglove.FrameTransform", "foxglove.PoseInFrame"}
    home = got[foxglove.HOME_LOCATION_TOPIC][0][1]
    fix = got[foxglove.GPS_LOCATION_TOPIC][-1][1]
    assert fix["frame_id"] == "base_link_1"
    assert abs(fix["latitude"] - home["latitude"]) < 1e-3  # on the simulator's home field
    assert abs(fix["longitude"] - home["longitude"]) < 1e-3
    logs = [p for _, p in got[foxglove.LOG_TOPIC]]
    by_vehicle = [e for e in logs if e["name"].startswith("vehicle 1")]
    assert by_vehicle and all(e["level"] == foxglove.INFO for e in by_vehicle)
    assert any(e["message"].startswith("parameters_fetched") for e in logs)
    params = [p for _, p in got[foxglove.PARAMETERS_TOPIC]]
    (the_set,) = [p for _, p in got[foxglove.PARAMETER_SET_TOPIC]]
    assert the_set["count"] == params[0]["count"] == len({p["name"] for p in params})
    assert {p["name"]: p["value"] for p in params} == {
        p["name"]: p["value"] for p in the_set["parameters"]}
    models = [p["entities"][0] for _, p in got[foxglove.VEHICLE_MODEL_TOPIC]]
    assert {m["frame_id"] for m in models} == {"base_link_1"}
    # drawn from the outputs: the last ones after the motors ran have four thrust arrows
    assert all(sum(a["shaft_length"] > 0 for a in m["arrows"]) == 4 for m in models[-1:])


@pytest.mark.reallogs
def test_a_converted_tlog_puts_its_fixes_on_the_map_and_no_fix_nowhere(tmp_path: Path,
                                                                        capsys) -> None:
    got = {}
    for name in ("vtol", "test"):  # ArduPlane SITL with a fix; a real log without one
        out = tmp_path / f"{name}.mcap"
        assert main(["convert", str(flight_path(f"tlog/{name}.tlog")), "-o", str(out)]) == 0
        got[name] = _foxglove_messages(out, MAP_TOPICS)
    capsys.readouterr()
    vtol = got["vtol"]
    gps = [p for _, p in vtol[foxglove.GPS_LOCATION_TOPIC]]
    fused = [p for _, p in vtol[foxglove.LOCATION_TOPIC]]
    (home, *_) = [p for _, p in vtol[foxglove.HOME_LOCATION_TOPIC]]
    assert len(gps) > 100 and len(fused) > 100
    for fix in gps + fused:  # over the field the vehicle took off from
        assert abs(fix["latitude"] - home["latitude"]) < 0.05
        assert abs(fix["longitude"] - home["longitude"]) < 0.05
    # test.tlog's GPS_RAW_INT says fix_type 1 at 0, 0: nothing is put on the map
    assert not {foxglove.GPS_LOCATION_TOPIC, foxglove.LOCATION_TOPIC} & set(got["test"])
