"""The full-model attitude EKF with gyro biases, as a registered estimator.

Offline it fuses the accelerometer (weighted by its three settings: unaided on the ground,
with the velocity aiding, unaided in flight) and the magnetometer, with the velocity aiding
where the flight has a velocity; its height is the height filter's (barometer with its bias on
the GNSS height) or, without GNSS, the altitude KF's. Its vehicle parameters are ``FEKF_*``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from analysis.estimators.entry import (
    Estimator,
    HeightConfigs,
    Knob,
    RerunOptions,
)
from analysis.estimators.full_ekf import FullEkfConfig, run_full_ekf
from analysis.estimators.inputs import SensorInputs
from analysis.estimators.live import live_block
from analysis.estimators.results import InnovationGroup, Rerun

NAME = "full"
#: deg: a calibrated magnetometer measures the WMM's dip to about a degree (the model's own
#: error is ~0.2 deg); more than this says the reading is not the site's field
INCLINATION_MISMATCH_DEG = 2.0
#: A knob whose weighting is used on fewer than this fraction of the samples is not searched
#: (it cannot change the objective: r_acc on a flight aided throughout, r_acc_aided without a
#: velocity), so the search does not wander along a flat direction into a bound.
MIN_KNOB_USE = 0.2

#: The full EKF's knobs, bounded by what the sensors of a Pixhawk-class vehicle can be. Lower
#: bounds: the quietest MEMS parts (ICM-42688-P: gyro 0.0028 deg/s/sqrt(Hz) = 4.9e-5
#: rad/s/sqrt(Hz), i.e. 2.4e-9 rad^2/s; accelerometer 70 ug/sqrt(Hz) over PX4's ~30 Hz
#: accelerometer filter, 0.004 m/s^2; magnetometer ~1.5 mG on a 0.5 G field), and a bias that
#: wanders a degree per second in 500 hours. Upper bounds: in-flight vibration of 5 m/s^2 rms
#: (well past Flight Review's "bad" level), a compass 30 deg off through motor currents, a
#: gyro bias that changes by 0.6 deg/s within a second.
FULL_KNOBS: tuple[Knob, ...] = (
    Knob("q_angle", "q", (0, 1, 2), 1e-9, 1e-2,
         "gyro white noise as an angle random walk: ICM-42688-P's 2.4e-9 rad^2/s up to "
         "6 deg/sqrt(s) of vibration and integration error"),
    Knob("q_bias", "q", (3, 4, 5), 1e-12, 1e-4,
         "gyro-bias random walk: from 1 deg/s in 500 h to 0.6 deg/s within a second"),
    Knob("r_acc", "r_acc", (0, 1, 2), 1e-5, 25.0,
         "accelerometer noise unaided: 0.003 m/s^2 (ICM-42688-P) to 5 m/s^2 of vibration"),
    Knob("r_acc_aided", "r_acc_aided", (0, 1, 2), 1e-5, 25.0,
         "accelerometer noise with the velocity aiding (the velocity derivative's own "
         "variance is added to it): as r_acc"),
    Knob("r_acc_flight", "r_acc_flight", (), 1e-2, 100.0,
         "accelerometer noise in flight without a velocity (its readings are then thrust "
         "and drag over mass, not gravity): 0.1 m/s^2 to 10 m/s^2"),
    Knob("r_mag", "r_mag", (0, 1, 2), 1e-6, 0.25,
         "normalised magnetometer noise: 1.5 mG on 0.5 G to a 30 deg disturbance"),
)


def rerun_full(inputs: SensorInputs, config: FullEkfConfig, use_mag: bool = True,
               use_velocity: bool = True) -> Rerun:
    """The full EKF with its innovations: :func:`analysis.estimators.full_ekf.run_full_ekf`
    on the flight's inputs."""
    cfg = replace(config, declination_rad=inputs.declination_rad) if (
        config.declination_rad == 0.0) else config
    if cfg.mag_bias0_gauss is None and inputs.mag_bias0_gauss is not None:
        cfg = replace(cfg, mag_bias0_gauss=inputs.mag_bias0_gauss)
    t = inputs.t
    have_mag = use_mag and inputs.mag is not None and bool(inputs.mag_mask.any())
    velocity = use_velocity and inputs.velocity_ned is not None
    res = run_full_ekf(
        cfg, t, inputs.gyro, inputs.accel, inputs.mag if have_mag else None,
        inputs.mag_mask if have_mag else None, store_cov=False,
        velocity_t=inputs.velocity_t if velocity else None,
        velocity_ned=inputs.velocity_ned if velocity else None,
        velocity_valid=inputs.velocity_valid if velocity else None,
        velocity_sigma=inputs.velocity_sigma, gyro_interval_mean=inputs.gyro_interval_mean,
        innovations=True)
    n = t.size
    aided = res.aided if res.aided is not None else np.zeros(n, dtype=bool)
    flying = (res.in_flight if res.in_flight is not None else np.zeros(n, dtype=bool)) & ~aided
    weighting = {"r_acc": float(np.mean(~aided & ~flying)) if n else 0.0,
                 "r_acc_aided": float(np.mean(aided)) if n else 0.0,
                 "r_acc_flight": float(np.mean(flying)) if n else 0.0}
    groups = {}
    for gname, innov, labels in (("accel", res.accel_innovations, ("f_x", "f_y", "f_z")),
                                 ("mag", res.mag_innovations, ("m_x", "m_y", "m_z"))):
        group = InnovationGroup.fused(gname, t, innov, labels)
        if group.t.size:
            groups[gname] = group
    notes = ([f"full EKF: {res.gaps} gaps in the IMU times (> {cfg.max_gap_s:g} s)"]
             if res.gaps else [])
    if not have_mag:
        notes.append("full EKF: no magnetometer, yaw from the gyro alone (starts at 0)")
    elif inputs.earth_field is not None and cfg.n_I is None and cfg.inclination_rad is None:
        measured = math.degrees(math.asin(max(-1.0, min(1.0, float(res.n_I[2])))))
        wmm = math.degrees(inputs.earth_field.inclination_rad)
        if abs(measured - wmm) > INCLINATION_MISMATCH_DEG:
            notes.append(f"mag: the field's inclination at rest is {measured:.1f} deg, the WMM's "
                         f"at the fix {wmm:.1f} deg: the magnetometer does not read the site's "
                         "field (calibration, mounting, or a simulator's own field), so the "
                         "heading against true north is uncertain")
    if "velocity" in res.inputs_used:
        notes.append(f"full EKF: velocity aiding on {100 * res.aided_fraction:.0f} % of the "
                     "samples")
    if res.in_flight is not None:
        notes.append(f"full EKF: unaided in flight (rotor vibration) on "
                     f"{100 * res.in_flight.mean():.0f} % of the samples: accelerometer R "
                     f"{cfg.r_acc_flight:g} (m/s^2)^2")
    return Rerun(NAME, t, res.angles, res.gyro_bias, None, None, None, groups,
                 res.inputs_used, tuple(notes), weighting)


def _rerun(inputs: SensorInputs, config: FullEkfConfig, heights: HeightConfigs,
           options: RerunOptions) -> Rerun:
    return rerun_full(inputs, config, options.use_mag, options.use_velocity)


def _searched_knobs(inputs: SensorInputs, config: FullEkfConfig, heights: HeightConfigs,
                    knobs: tuple[Knob, ...]) -> tuple[Knob, ...]:
    """The accelerometer settings only where the flight uses them (:data:`MIN_KNOB_USE`, from
    one run with ``config``)."""
    used = rerun_full(inputs, config).accel_weighting
    return tuple(k for k in knobs if k.field not in used or used[k.field] >= MIN_KNOB_USE)


def _qr(config: FullEkfConfig) -> tuple[list[float], list[float]]:
    return list(config.q), list(config.r_acc) + list(config.r_mag)


def _parameters(config: FullEkfConfig) -> list[tuple[str, float]]:
    """One value for the three axes: the first."""
    return [("FEKF_Q_ANG", config.q[0]), ("FEKF_Q_BIAS", config.q[3]),
            ("FEKF_R_ACC", config.r_acc[0]), ("FEKF_R_MAG", config.r_mag[0]),
            ("FEKF_R_ACC_AID", config.r_acc_aided[0]), ("FEKF_R_ACC_FLT", config.r_acc_flight)]


def _warm_up(inputs: SensorInputs) -> None:
    for store_cov in (False, True):
        run_full_ekf(FullEkfConfig(), inputs.t, inputs.gyro, inputs.accel, inputs.mag,
                     inputs.mag_mask, store_cov=store_cov)
        run_full_ekf(FullEkfConfig(), inputs.t, inputs.gyro, inputs.accel, inputs.mag,
                     inputs.mag_mask, store_cov=store_cov, velocity_t=inputs.velocity_t,
                     velocity_ned=inputs.velocity_ned)


ENTRY = Estimator(
    name=NAME,
    title="the full-model attitude EKF with gyro biases and velocity aiding",
    config_type=FullEkfConfig, rerun=_rerun, height="height_kf", knobs=FULL_KNOBS, qr=_qr,
    parameters=_parameters,
    nis_note="NIS groups: accelerometer (3 dof), magnetometer (3 dof, normalised reading: its "
             "radial noise drops out, so a matched filter shows a mean near 2), barometer "
             "(1 dof)",
    searched_knobs=_searched_knobs, live=live_block(NAME), live_aided=True, warm_up=_warm_up)
