"""Rerun the inertial EKF (:mod:`analysis.estimators.ins_ekf`) over a flight's inputs.

What it fuses, from :class:`~analysis.estimators.inputs.SensorInputs`:

* the IMU as its input (the accelerometer is not a measurement here);
* the velocity: the GNSS receiver's own (``gps`` vn, ve and, where the receiver gives it,
  vd; its reported speed accuracy with ``gps_vel_noise`` as the floor), as PX4's EKF2 fuses
  it; without a receiver velocity, ``local_position``'s (the vehicle's own estimate, which is
  not a measurement: its errors are the onboard filter's, correlated, so that group's NIS
  says little; it is given ``gps_vel_noise`` as its sigma, and ``aliv tune`` does not tune
  that knob on it);
* the barometric height (20) about the mean of the first readings, with a bias state, and the
  GNSS height on WGS-84 in the barometer's frame
  (:func:`analysis.estimators.inputs.gnss_heights_on_baro`; epv, with 1.5 ``gps_pos_noise``
  as the floor);
* the magnetometer in its own unit against the earth field the first readings measure
  (direction: the declination the inputs chose, the inclination measured at rest, as the full
  EKF);
* on PX4's own sources: where the log says PX4's EKF2 took its heading, height, horizontal
  position or velocity from external vision, a dual-antenna GNSS or a range finder, and logged
  the observations it fused (``estimator_aid_src_*``, :class:`~analysis.estimators.inputs.
  LoggedAid`), those observations with the variances PX4 gave them
  (:mod:`analysis.estimators.ins_external`); the magnetometer then only where PX4 fused it
  too, and the GNSS height not beside another height reference, as on the vehicle.

Noise: the log's own ``EKF2_*`` parameters where it has them (:meth:`InsEkfConfig.from_px4_params`;
a config file's ``[ins]`` keys win over the log: ``InsEkfConfig.fixed``), else PX4's defaults.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from analysis.estimators.aiding import hold_onto
from analysis.estimators.altitude_kf import AltitudeKfConfig
from analysis.estimators.entry import Estimator, HeightConfigs, Knob, RerunOptions
from analysis.estimators.full_ekf import FullEkfConfig, in_flight_mask, initial_field_and_state
from analysis.estimators.inputs import (
    HEIGHT_SOURCES,
    LOGGED_AID_OF_SOURCE,
    SIGMA_LOCAL_POSITION,
    YAW_SOURCES,
    SensorInputs,
    baro_heights,
    gnss_heights_on_baro,
    onboard_source,
)
from analysis.estimators.ins_ekf import PX4_PARAMS, InsEkfConfig, InsEkfResult, run_ins_ekf
from analysis.estimators.ins_external import InsExternal
from analysis.estimators.results import InnovationGroup, Rerun

NAME = "ins"

GROUP_LABELS = {"velocity": ("v_n", "v_e", "v_d"), "baro": ("z",), "gps_height": ("z",),
                "mag": ("m_x", "m_y", "m_z"), "ev_pos": ("p_n", "p_e"), "ev_hgt": ("z",),
                "rng_hgt": ("z",), "ev_yaw": ("psi",), "gnss_yaw": ("psi",)}
#: the external groups of the run (:mod:`.ins_external`) and the PX4 sources that fill them
EXTERNAL_GROUPS = {"ext_pos": ("ev_pos",), "ext_height": ("ev_hgt", "rng_hgt"),
                   "ext_yaw": ("ev_yaw", "gps_yaw")}
#: each external group's fields of :class:`InsExternal`: the values, their mask, their R
EXTERNAL_FIELDS = {"ext_pos": ("pos", "pos_mask", "r_pos"),
                   "ext_height": ("height", "height_mask", "r_height"),
                   "ext_yaw": ("yaw", "yaw_mask", "r_yaw")}
MAG_SOURCES = ("mag_3d", "mag_hdg")


def external_aiding(inputs: SensorInputs) -> tuple[InsExternal | None, dict[str, str]]:
    """The logged observations of the sources PX4 relied on (its heading, its height
    reference, its vision position), on the IMU times; and for each external group the aid
    source that fills it. None where the log has none of them."""
    fused = inputs.onboard_fused
    chosen = {"ext_pos": "ev_pos" if fused is not None and "ev_pos" in fused else None,
              "ext_height": onboard_source(fused, HEIGHT_SOURCES),
              "ext_yaw": onboard_source(fused, YAW_SOURCES)}
    names: dict[str, str] = {}
    changes: dict[str, np.ndarray] = {}
    for group, source in chosen.items():
        aid = inputs.logged_aid.get(LOGGED_AID_OF_SOURCE.get(source or "", ""))
        if source not in EXTERNAL_GROUPS[group] or aid is None or not aid.fused.any():
            continue
        value, mask = hold_onto(inputs.t, aid.t[aid.fused], aid.observation[aid.fused])
        variance, _ = hold_onto(inputs.t, aid.t[aid.fused], aid.variance[aid.fused])
        if group != "ext_pos":  # one row: the height's or the heading's
            value, variance = value[:, 0], variance[:, 0]
        changes.update(zip(EXTERNAL_FIELDS[group], (value, mask, variance), strict=True))
        names[group] = LOGGED_AID_OF_SOURCE[source]
    if not names:
        return None, {}
    return InsExternal.none(inputs.samples)._replace(**changes), names


def ins_config(inputs: SensorInputs, base: InsEkfConfig) -> tuple[InsEkfConfig, tuple[str, ...]]:
    """``base`` with the log's EKF2 noise parameters, except the fields ``base.fixed`` names."""
    return InsEkfConfig.from_px4_params(inputs.ekf2_params, base, keep=base.fixed)


def _velocity(inputs: SensorInputs, use_velocity: bool
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, str | None]:
    """The velocity on the IMU times (N, 3), its fresh mask and accuracy ((N,), or (N, 3) per
    axis for the vision's), and its source ("ev_vel" where PX4 fused external vision's and no
    GNSS, "gps", "local_position" or None)."""
    t = inputs.t
    n = t.size
    fused = inputs.onboard_fused
    vision = inputs.logged_aid.get("ev_vel")
    if (use_velocity and vision is not None and fused is not None and "ev_vel" in fused
            and "gps" not in fused and vision.fused.any()):  # PX4's velocity: the vision's
        vel, mask = hold_onto(t, vision.t[vision.fused], vision.observation[vision.fused])
        variance, _ = hold_onto(t, vision.t[vision.fused], vision.variance[vision.fused])
        return vel, mask, np.sqrt(variance), "ev_vel"
    if use_velocity and inputs.gnss_velocity_t is not None:
        vel, mask = hold_onto(t, inputs.gnss_velocity_t, inputs.gnss_velocity_ned)
        sigma, _ = hold_onto(t, inputs.gnss_velocity_t, inputs.gnss_velocity_sigma)
        if mask.any():
            return vel, mask, sigma, "gps"
    if use_velocity and inputs.velocity_t is not None and inputs.velocity_valid is not None:
        ok = inputs.velocity_valid
        vel, mask = hold_onto(t, inputs.velocity_t[ok], inputs.velocity_ned[ok])
        if mask.any():
            return vel, mask, np.full(n, SIGMA_LOCAL_POSITION), "local_position"
    return np.zeros((n, 3)), np.zeros(n, dtype=bool), np.full(n, np.nan), None


def rerun_ins(inputs: SensorInputs, base: InsEkfConfig, altitude: AltitudeKfConfig,
              use_mag: bool = True, use_velocity: bool = True) -> Rerun:
    """The INS EKF over the flight's inputs, with its innovations per sensor."""
    config, taken = ins_config(inputs, base)
    t = inputs.t
    n = t.size
    notes: list[str] = []
    used = ["gyro", "accel"]
    vel, vel_mask, vel_sigma, source = _velocity(inputs, use_velocity)
    _velocity_note(source, use_velocity, vel, vel_mask, config, notes)
    if source is not None:
        used.append("velocity" if source != "ev_vel" else "ev_vel")
    external, external_names = external_aiding(inputs)
    for group, name in external_names.items():
        notes.append(f"INS EKF: {EXTERNAL_WHAT[group]} from {name}, as PX4 fused it "
                     f"(estimator_aid_src_{name}: the observations and variances it logged)")
    used.extend(external_names.values())
    baro_z = baro_mask = None
    baro = baro_heights(inputs, altitude)
    if baro is not None:
        baro_z, baro_mask = hold_onto(t, *baro)
        used.append("baro")
    gnss_z = gnss_mask = gnss_sigma = None
    gnss_on_baro = gnss_heights_on_baro(inputs, baro)
    if gnss_on_baro is not None and "ext_height" in external_names:
        notes.append("INS EKF: the GNSS height left out beside PX4's height reference "
                     f"({external_names['ext_height']})")
        gnss_on_baro = None
    if gnss_on_baro is not None:
        gnss_z, gnss_mask = hold_onto(t, inputs.gps_height_t, gnss_on_baro)
        gnss_sigma, _ = hold_onto(t, inputs.gps_height_t, inputs.gps_height_sigma)
        used.append("gps_height")
    have_mag = use_mag and inputs.mag is not None and bool(inputs.mag_mask.any())
    if have_mag and "ext_yaw" in external_names and not _px4_fused_mag(inputs):
        notes.append("INS EKF: the magnetometer left out: PX4 took its heading from "
                     f"{external_names['ext_yaw']} and did not fuse it")
        have_mag = False
    mag = inputs.mag if have_mag else np.zeros((n, 3))
    mag_mask = inputs.mag_mask if have_mag else np.zeros(n, dtype=bool)
    field_cfg = FullEkfConfig(declination_rad=inputs.declination_rad,
                              init_samples=config.init_samples)
    n_I, _ = initial_field_and_state(field_cfg, inputs.accel, mag, mag_mask)
    if have_mag:
        used.append("mag")
    elif "ext_yaw" not in external_names:
        notes.append("INS EKF: no magnetometer: yaw only from the velocity (when the vehicle "
                     "accelerates), from 0 at the start")
    flying = in_flight_mask(FullEkfConfig(), t, inputs.accel)
    res = run_ins_ekf(config, t, inputs.gyro, inputs.accel, n_I, vel=vel, vel_mask=vel_mask,
                      vel_sigma=vel_sigma if vel_sigma.ndim == 1 else np.full(n, np.nan),
                      baro_z=baro_z, baro_mask=baro_mask, gnss_z=gnss_z,
                      gnss_mask=gnss_mask, gnss_sigma=gnss_sigma, mag=mag if have_mag else None,
                      mag_mask=mag_mask if have_mag else None, flying=flying,
                      vel_variance=vel_sigma ** 2 if vel_sigma.ndim == 2 else None,
                      external=external)
    _run_notes(res, config, taken, notes)
    groups = {}
    for name, innov in res.innovations.items():
        if name in EXTERNAL_GROUPS:
            if name not in external_names:
                continue
            name = external_names[name]
        group = InnovationGroup.fused(name, t, innov, GROUP_LABELS[name])
        if group.t.size:
            groups[name] = group
    if baro is None and gnss_on_baro is None and "ext_height" not in external_names:
        notes.append("INS EKF: no barometer or GNSS height: no altitude estimate")
        return Rerun(NAME, t, res.angles, res.gyro_bias, None, None, None, groups,
                     tuple(used), tuple(notes))
    return Rerun(NAME, t, res.angles, res.gyro_bias, t, res.z, res.velocity[:, 2], groups,
                 tuple(used), tuple(notes))


EXTERNAL_WHAT = {"ext_pos": "horizontal position", "ext_height": "height (PX4's reference)",
                 "ext_yaw": "heading"}


def _px4_fused_mag(inputs: SensorInputs) -> bool:
    """Whether PX4 fused the magnetometer (True where the log does not say)."""
    return inputs.onboard_fused is None or any(m in inputs.onboard_fused for m in MAG_SOURCES)


def _velocity_note(source: str | None, use_velocity: bool, vel: np.ndarray,
                   vel_mask: np.ndarray, config: InsEkfConfig, notes: list[str]) -> None:
    """What the velocity is, in the rerun's notes."""
    if source is None:
        what = ("velocity left out (--no-velocity)" if not use_velocity
                else "no velocity (GNSS or local position)")
        notes.append(f"INS EKF: {what}: a fake position holds it ({config.noaid_ground_m:g} m "
                     f"on the ground, {config.noaid_noise:g} m in flight, as PX4's EKF2 "
                     "without aiding), so its velocity drifts and its tilt rests on the "
                     "magnetometer and that fake position")
    elif source == "ev_vel":
        notes.append("INS EKF: velocity from external vision, as PX4 fused it "
                     "(estimator_aid_src_ev_vel: the observations and variances it logged)")
    elif source == "local_position":
        notes.append("INS EKF: velocity from local_position, the vehicle's own estimate "
                     "(no receiver velocity in the log): its errors are the onboard "
                     "filter's, so the velocity NIS says little")
    elif not np.isfinite(vel[vel_mask, 2]).any():
        notes.append("INS EKF: the receiver gives ground speed and course only: the "
                     "horizontal velocity is fused, the vertical comes from the heights")
    else:
        notes.append("INS EKF: velocity from the GNSS receiver (vn, ve, vd; its speed "
                     f"accuracy, at least {config.gps_vel_noise:g} m/s, the down axis "
                     "1.5 times)")


def _run_notes(res: InsEkfResult, config: InsEkfConfig, taken: tuple[str, ...],
               notes: list[str]) -> None:
    if taken:
        notes.append(f"INS EKF: the log's own noise parameters {', '.join(taken)}")
    if res.rejected:
        notes.append(f"INS EKF: {res.rejected} measurements rejected by their innovation gates")
    if res.resets:
        notes.append(f"INS EKF: {res.resets} resets of a state to its measurement after "
                     f"{config.reset_after_s:g} s of rejections (the filter had left it)")
    if res.gaps:
        notes.append(f"INS EKF: {res.gaps} gaps in the IMU times (> {config.max_gap_s:g} s)")


#: The inertial EKF's knobs: PX4's own EKF2 parameters, in their own units and within the
#: ranges PX4 allows (src/modules/ekf2/module.yaml, params_magnetometer.yaml,
#: params_barometer.yaml, params_gnss.yaml), so that the tuned values can be pushed to a PX4.
INS_KNOBS: tuple[Knob, ...] = (
    Knob("gyro_noise", "gyro_noise", (), 1e-4, 0.1, "EKF2_GYR_NOISE, rad/s: PX4's range"),
    Knob("accel_noise", "accel_noise", (), 0.01, 1.0, "EKF2_ACC_NOISE, m/s^2: PX4's range"),
    Knob("mag_noise_gauss", "mag_noise_gauss", (), 1e-3, 1.0,
         "EKF2_MAG_NOISE, gauss: PX4's range"),
    Knob("baro_noise_m", "baro_noise_m", (), 0.01, 15.0, "EKF2_BARO_NOISE, m: PX4's range"),
    Knob("gps_vel_noise", "gps_vel_noise", (), 0.01, 5.0, "EKF2_GPS_V_NOISE, m/s: PX4's range"),
)
#: The INS EKF's knobs and the innovation group each needs: a knob whose sensor the flight
#: lacks is not searched.
INS_KNOB_GROUPS = {"mag_noise_gauss": "mag", "baro_noise_m": "baro", "gps_vel_noise": "velocity"}


def knob_floors(inputs: SensorInputs) -> dict[str, float]:
    """The knobs that EKF2 takes only as a floor under what the sensor itself reports, with
    the smallest report on this flight: below it a knob changes nothing here, and the
    likelihood is flat. EKF2 fuses the receiver's velocity with ``max(sacc,
    EKF2_GPS_V_NOISE)`` (analysis.estimators.ins_ekf); a flight on which one fix reports no
    accuracy has no floor (that fix is fused with the knob itself)."""
    sigma = inputs.gnss_velocity_sigma
    if sigma is None or sigma.size == 0 or not np.all(np.isfinite(sigma)):
        return {}
    return {"gps_vel_noise": float(np.min(sigma))}


def _rerun(inputs: SensorInputs, config: InsEkfConfig, heights: HeightConfigs,
           options: RerunOptions) -> Rerun:
    return rerun_ins(inputs, config, heights.altitude, options.use_mag, options.use_velocity)


def _searched_knobs(inputs: SensorInputs, config: InsEkfConfig, heights: HeightConfigs,
                    knobs: tuple[Knob, ...]) -> tuple[Knob, ...]:
    """A knob whose sensor the flight lacks is not searched (:data:`INS_KNOB_GROUPS`)."""
    groups = set(rerun_ins(inputs, config, heights.altitude).groups)
    if inputs.gnss_velocity_t is None:  # local_position's: the vehicle's own estimate,
        groups.discard("velocity")  # not the receiver that EKF2_GPS_V_NOISE describes
    return tuple(k for k in knobs
                 if k.field not in INS_KNOB_GROUPS or INS_KNOB_GROUPS[k.field] in groups)


def _owned_by_user(config: InsEkfConfig, names: Iterable[str]) -> InsEkfConfig:
    """What a file or the search sets, a log's EKF2_* does not replace."""
    return config.fixing(names)


def _tuning_start(inputs: SensorInputs, config: InsEkfConfig) -> InsEkfConfig:
    """The log's own EKF2 values, which the search then owns."""
    start, _ = ins_config(inputs, config)
    return start.fixing([k.field for k in INS_KNOBS] + ["filter_period_s", "p0"])


def _qr(config: InsEkfConfig) -> tuple[list[float], list[float]]:
    """The standard deviations PX4 names: Q [gyro, accel, gyro bias, accel bias], R
    [magnetometer, barometer, GNSS velocity, GNSS position]."""
    return ([config.gyro_noise, config.accel_noise, config.gyro_bias_noise,
             config.accel_bias_noise],
            [config.mag_noise_gauss, config.baro_noise_m, config.gps_vel_noise,
             config.gps_pos_noise])


def _parameters(config: InsEkfConfig) -> list[tuple[str, float]]:
    """PX4's own EKF2 parameters: a real PX4 takes them as they are."""
    return [(PX4_PARAMS[f], getattr(config, f)) for f in
            ("gyro_noise", "accel_noise", "mag_noise_gauss", "baro_noise_m", "gps_vel_noise")]


ENTRY = Estimator(
    name=NAME,
    title="the inertial EKF (IMU in; GNSS velocity, heights and magnetometer fused, as PX4's "
          "EKF2; offline)",
    config_type=InsEkfConfig, rerun=_rerun, height="own", knobs=INS_KNOBS, qr=_qr,
    parameters=_parameters,
    nis_note="NIS groups: velocity (3 dof; 2 where the receiver gives no down velocity), "
             "barometer (1 dof, with its bias state), GNSS height (1 dof), magnetometer (3 dof, "
             "in gauss); the accelerometer and gyro are the prediction's input, not measured",
    searched_knobs=_searched_knobs, knob_floors=knob_floors, owned_by_user=_owned_by_user,
    tuning_start=_tuning_start, reference_objective=False)
