"""The ALIV3 for PX4's stock controllers: PX4's allocation as its source builds it, what it
does on the model, the gains designed on that, and the airframe parameters and script.

PX4 itself checks the same in ``tests/groundstation/test_px4_sitl.py`` (the mix fitted from
PX4's own log, the flights); these tests hold the pieces to their contracts without it.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from aliv.px4_airframe_file import airframe_script, check_file_name
from analysis.control import px4_allocation as alloc
from analysis.control.px4_airframe import output_function, px4_airframe
from analysis.control.px4_gains import (
    GAIN_MARGIN_DB,
    PARAMETER_MAXIMA,
    PHASE_MARGIN_DEG,
    ROBUST_PHASE_MARGIN_DEG,
    RatePlant,
    design_axis,
    design_px4_gains,
    margins,
)
from analysis.model.actuators import rotor_thrust
from analysis.model.airframe import ALIV3

S = 1 / np.sqrt(2)


def test_px4s_mix_for_the_aliv3_is_the_plus_quad_with_theta_tilts_for_yaw():
    """PX4's normalised mix (pseudo-inverse, v1.14's scaling): roll on rotors 2 and 4, pitch
    on 1 and 3, each at 1/sqrt(2); yaw only on the theta tilts (the rotors' yaw row is
    zeroed when a tilt yaws); collective thrust -1 on every rotor; the phi tilts unused."""
    mix = alloc.allocation_matrix(alloc.px4_geometry())
    expected = np.zeros((8, 6))
    expected[0, 1], expected[2, 1] = S, -S  # pitch: front up, back down
    expected[1, 0], expected[3, 0] = S, -S  # roll: left up, right down
    expected[6, 2], expected[7, 2] = -1.0, 1.0  # yaw: s_theta2 back, s_theta4 forward
    expected[0:4, 5] = -1.0
    assert np.allclose(mix, expected, atol=1e-9)


def test_each_px4_axis_turns_the_model_its_own_way():
    """The signs that a wrong tilt direction or spin would flip: PX4's positive roll, pitch
    and yaw torque give the model positive p, q, r, and the coupling is small beside it."""
    response = alloc.rate_response(ALIV3)
    assert np.all(np.diag(response) > 0)
    off = response - np.diag(np.diag(response))
    # the largest: the yaw the drag torques give in a roll (rotors 2 and 4 spin oppositely)
    assert np.all(np.abs(off) < 0.15 * np.diag(response)[:, None])
    # the torque one unit buys, in N m: roll and pitch alike (the same arm and motors)
    torque = np.diag(ALIV3.inertia_kg_m2) * np.diag(response)
    assert torque[0] == pytest.approx(torque[1], rel=1e-6)


def test_thr_mdl_fac_makes_the_models_thrust_affine_in_px4s_thrust():
    geometry = alloc.px4_geometry(ALIV3)
    assert geometry.thrust_model_factor == pytest.approx(1 / 3)
    params = ALIV3.as_array()
    span = ALIV3.motor_pwm_max_us - ALIV3.motor_pwm_min_us
    idle, full = alloc.idle_thrust_n(), alloc.full_thrust_n()
    for t in np.linspace(0, 1, 11):
        u = alloc.motor_output(t, geometry.thrust_model_factor)
        pwm = ALIV3.motor_pwm_min_us + span * u
        assert rotor_thrust(pwm, params) == pytest.approx(idle + (full - idle) * t, rel=1e-9)
    hover = alloc.hover_thrust_command()
    pwm = ALIV3.motor_pwm_min_us + span * alloc.motor_output(hover, geometry.thrust_model_factor)
    assert pwm == pytest.approx(ALIV3.hover_pwm_us, rel=1e-9)


def test_the_rate_gains_keep_their_margins_within_px4s_ranges():
    gains = design_px4_gains(ALIV3)
    for axis, design in gains.items():
        assert design.phase_margin_deg >= PHASE_MARGIN_DEG - 1, axis
        assert design.gain_margin_db >= GAIN_MARGIN_DB - 0.5, axis
        assert design.robust_phase_margin_deg >= ROBUST_PHASE_MARGIN_DEG - 1, axis
        assert design.limited == ()
        for name, value in design.parameters().items():
            assert 0 < value <= PARAMETER_MAXIMA.get(name, np.inf), name
        # the crossover is the actuator's corner at most
        assert design.crossover_rad_s <= 1.0 / design.plant.lag_s + 1.0
    # the servos are slower than the motors: yaw is the slower loop
    assert gains["yaw"].crossover_rad_s < gains["roll"].crossover_rad_s


def test_a_heavier_core_asks_proportionally_more_gain():
    light, heavy = (design_axis("roll", RatePlant(gain, 0.03)) for gain in (200.0, 100.0))
    assert light.limited == heavy.limited == ()
    assert heavy.p == pytest.approx(2 * light.p, rel=1e-6)
    assert heavy.crossover_rad_s == pytest.approx(light.crossover_rad_s, rel=1e-6)


def test_margins_of_a_plain_integrator_loop():
    """A check of the frequency-response code on a loop whose answer is known: with no lag,
    no delay and no filters' worth of phase, P alone on b/s crosses at P b with 90 deg."""
    plant = RatePlant(10.0, 1e-6, delay_s=0.0)
    crossover, phase_margin, _ = margins(plant, 2.0, 0.0, 0.0)
    assert crossover == pytest.approx(20.0, rel=0.01)
    assert phase_margin == pytest.approx(90.0 - np.degrees(  # the 40 Hz gyro filter's phase
        np.arctan2(np.sqrt(2) * 20 / (2 * np.pi * 40), 1 - (20 / (2 * np.pi * 40)) ** 2)),
        abs=0.5)


def test_the_airframe_parameters_for_sitl_and_hitl():
    sitl, hitl = px4_airframe(ALIV3).values(), px4_airframe(ALIV3, hitl=True).values()
    assert sitl["CA_AIRFRAME"] == 8 and sitl["CA_ROTOR_COUNT"] == 4
    assert [sitl[f"CA_ROTOR{i}_PX"] for i in range(4)] == [0.32, 0.0, -0.32, 0.0]
    assert [sitl[f"CA_ROTOR{i}_PY"] for i in range(4)] == [0.0, -0.32, 0.0, 0.32]
    assert [np.sign(sitl[f"CA_ROTOR{i}_KM"]) for i in range(4)] == [-1, 1, 1, -1]
    assert sitl["CA_ROTOR1_TILT"] == 3 and sitl["CA_ROTOR3_TILT"] == 4
    assert [sitl[f"CA_SV_TL{i}_CT"] for i in range(4)] == [0, 0, 1, 1]
    assert sitl["CA_SV_TL2_MAXA"] == pytest.approx(np.degrees(2.04e-3 * 500), abs=0.01)
    assert sitl["MPC_THR_HOVER"] == pytest.approx(alloc.hover_thrust_command(), abs=1e-4)
    assert [sitl[f"PWM_MAIN_FUNC{i}"] for i in range(1, 9)] == [101, 102, 103, 104, 201, 202,
                                                                 203, 204]
    assert "HIL_ACT_FUNC1" not in sitl and "SYS_HITL" not in sitl
    assert [hitl[f"HIL_ACT_FUNC{i}"] for i in range(1, 9)] == [101, 102, 103, 104, 201, 202,
                                                                203, 204]
    assert hitl["SYS_HITL"] == 1 and "PWM_MAIN_FUNC1" not in hitl


def test_an_edited_airframe_gives_its_own_px4_airframe():
    edited = dataclasses.replace(
        ALIV3, arm_m=0.25, mass_kg=2.2, ixx_kg_m2=0.05,
        output_mapping=("m2", "m1", "m3", "m4", "s_theta2", "s_theta4", "s_phi2", "s_phi4"))
    values = px4_airframe(edited).values()
    assert values["CA_ROTOR0_PX"] == 0.25 and values["CA_ROTOR3_PY"] == 0.25
    assert [values[f"PWM_MAIN_FUNC{i}"] for i in range(1, 9)] == [102, 101, 103, 104, 203, 204,
                                                                   201, 202]
    assert values["MPC_THR_HOVER"] > px4_airframe(ALIV3).values()["MPC_THR_HOVER"]
    assert values["MC_ROLLRATE_P"] > px4_airframe(ALIV3).values()["MC_ROLLRATE_P"]
    assert output_function("s_theta4") == 204


def test_an_airframe_px4_cannot_hover_is_refused_naming_the_key():
    weak = dataclasses.replace(ALIV3, mass_kg=1.3)  # the armed idle thrust almost lifts it
    with pytest.raises(ValueError, match="thrust_per_pwm2_n_per_us2.*MPC_THR_HOVER"):
        px4_airframe(weak)


def test_the_script_is_px4s_airframe_format():
    px4 = px4_airframe(ALIV3)
    text = airframe_script(px4, "aliv's ALIV3 airframe model", "0.1.0")
    lines = text.splitlines()
    assert lines[0] == "#!/bin/sh"
    assert "# @name ALIV3 tilt-quadrotor" in lines and "# @class Copter" in lines
    assert "# @output Servo3 output 7: s_theta2" in lines
    assert ". ${R}etc/init.d/rc.mc_defaults" in lines
    setting = re.compile(r"^param set(?:-default)? (?P<name>[A-Z0-9_]+) (?P<value>-?[0-9.e-]+)$")
    parsed = {}
    for line in lines:
        if line.startswith("param"):
            match = setting.match(line)
            assert match, line  # NuttX's shell: nothing after the value
            parsed[match["name"]] = float(match["value"])
        else:
            assert line == "" or line.startswith("#") or line.startswith(". "), line
    assert parsed == pytest.approx({k: float(v) for k, v in px4.values().items()}, rel=1e-5)
    hitl = airframe_script(px4_airframe(ALIV3, hitl=True), "x", "0.1.0")
    assert "param set SYS_HITL 1" in hitl.splitlines()


@pytest.mark.parametrize("name,ok", [
    ("4901_none_aliv3", True), ("dir/22001_aliv3", True), ("1003_aliv3.hil", True),
    ("none_aliv3", False), ("4901-none", False), ("0_none_aliv3", False),
    ("10017_jmavsim", False), ("4901_none_aliv3.post", False)])
def test_airframe_file_names_px4_finds(name, ok):
    if ok:
        autostart, model = check_file_name(name)
        assert autostart == int(name.split("/")[-1].split("_")[0]) and model
    else:
        with pytest.raises(ValueError, match="-o"):
            check_file_name(name)


@pytest.mark.px4
@pytest.mark.parametrize("hitl", [False, True])
def test_every_parameter_is_px4s_own_with_its_type_and_range(hitl):
    """PX4 v1.14's own parameter metadata (../shared/px4-sitl/etc/extras/parameters.json.xz,
    generated from its module.yaml files): each name the airframe sets exists there, is an
    integer where PX4's is, and lies in PX4's range. HIL_ACT_FUNCn are a HITL build's
    (pwm_out_sim's module_hil.yaml), absent from SITL's metadata."""
    import json
    import lzma

    from tests.px4_sitl import PX4_SITL
    metadata = json.loads(lzma.decompress(
        (PX4_SITL / "etc" / "extras" / "parameters.json.xz").read_bytes()))
    known = {p["name"]: p for p in metadata["parameters"]}
    for param in px4_airframe(ALIV3, hitl=hitl).parameters:
        if param.name.startswith("HIL_ACT_FUNC"):
            continue
        meta = known.get(param.name)
        assert meta is not None, f"{param.name} is not a PX4 v1.14 parameter"
        assert isinstance(param.value, int) == (meta["type"] == "Int32"), param.name
        low, high = meta.get("min"), meta.get("max")
        assert low is None or param.value >= low, (param.name, param.value, low)
        assert high is None or param.value <= high, (param.name, param.value, high)
        if "values" in meta and low is None and high is None:  # a choice, not a range
            assert param.value in {v["value"] for v in meta["values"]}, param.name
