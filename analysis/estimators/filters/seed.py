"""The seed's attitude EKF (27)-(32), with the altitude KF (33)-(35), as a registered estimator.

Its rerun fuses the 5 informative rows of (30) (the three gyro rows are zero rows of C (31));
the magnetometer rows only where a fresh reading arrived. Its knobs are Q's three entries and
R's five informative ones; its vehicle parameters ``EKF_Q_*`` and ``EKF_R_*``.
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
from analysis.estimators.inputs import SensorInputs
from analysis.estimators.live import live_block
from analysis.estimators.outputs import Innovations
from analysis.estimators.results import InnovationGroup, Rerun
from analysis.estimators.seed_ekf import (
    SeedEkfConfig,
    mag_level_alignment,
    run_seed_ekf,
    seed_ekf_run,
    seed_initial_state,
    seed_measurements,
)

NAME = "seed"

SEED_KNOBS: tuple[Knob, ...] = (
    Knob("q_phi", "q", (0,), 1e-6, 10.0),
    Knob("q_theta", "q", (1,), 1e-6, 10.0),
    Knob("q_psi", "q", (2,), 1e-6, 10.0),
    Knob("r_ax", "r", (0,), 1e-6, 1e3),
    Knob("r_ay", "r", (1,), 1e-6, 1e3),
    Knob("r_phi_mag", "r", (5,), 1e-6, 1e3),
    Knob("r_theta_mag", "r", (6,), 1e-6, 1e3),
    Knob("r_nz", "r", (7,), 1e-6, 1e3),
)


def seed_measurement_rows(inputs: SensorInputs, config: SeedEkfConfig,
                          use_mag: bool = True) -> tuple[np.ndarray, np.ndarray, bool]:
    """y (N, 8) of (30) for the seed EKF, its x0, and whether the magnetometer is used.

    The magnetometer rows (phi_mag, theta_mag, N_z) are NaN where no fresh reading arrived
    (R is per reading); the calibration A of (27)-(28) is the alignment of the mean of the
    first ``mag_calibration_samples`` fresh readings (taken as level, at the start)."""
    n = inputs.samples
    have_mag = use_mag and inputs.mag is not None and bool(inputs.mag_mask.any())
    if have_mag:
        fresh = np.flatnonzero(inputs.mag_mask)
        n_cal = min(config.mag_calibration_samples, fresh.size)
        align = mag_level_alignment(inputs.mag[fresh[:n_cal]].mean(axis=0)) if n_cal else None
        mag = np.where(inputs.mag_mask[:, None], inputs.mag, inputs.mag[fresh[0]])
        y = seed_measurements(inputs.accel, inputs.gyro, mag, config.declination_rad,
                              config.g, align)
        y[~inputs.mag_mask, 5:8] = np.nan
        k0 = int(fresh[0])
        x0 = seed_initial_state(inputs.accel[k0], inputs.mag[k0], config.declination_rad)
    else:
        y = seed_measurements(inputs.accel, inputs.gyro, np.tile([1.0, 0.0, 0.0], (n, 1)),
                              config.declination_rad, config.g)
        y[:, 5:8] = np.nan
        f = inputs.accel[0]
        x0 = np.array([math.atan2(-f[1], -f[2]), math.atan2(f[0], math.hypot(f[1], f[2])),
                       0.0])
    if config.x0 is not None:
        x0 = np.asarray(config.x0, dtype=np.float64)
    return np.ascontiguousarray(y), x0, have_mag


def rerun_seed(inputs: SensorInputs, config: SeedEkfConfig, use_mag: bool = True) -> Rerun:
    """The seed EKF (27)-(32) with the innovations of its 5 informative rows."""
    if len(config.r) != 8 or len(config.q) != 3 or len(config.p0) != 3:
        raise ValueError("seed EKF configuration: q and p0 need 3 entries, r needs 8")
    cfg = replace(config, declination_rad=inputs.declination_rad) if (
        config.declination_rad == 0.0) else config
    y, x0, have_mag = seed_measurement_rows(inputs, cfg, use_mag)
    innov = Innovations.empty(inputs.samples, 5)
    X, _, _ = seed_ekf_run(
        x0, np.diag(np.asarray(cfg.p0, dtype=np.float64)), inputs.t, inputs.gyro, y,
        np.asarray(cfg.q, dtype=np.float64), np.asarray(cfg.r, dtype=np.float64),
        float(cfg.g), False, innov)
    groups = {NAME: InnovationGroup.fused(
        NAME, inputs.t, innov, ("a_x", "a_y", "phi_mag", "theta_mag", "N_z"))}
    used = ("gyro", "accel", "mag") if have_mag else ("gyro", "accel")
    notes = () if have_mag else ("seed EKF: no magnetometer: rows phi_mag, theta_mag, N_z "
                                 "not fused, yaw from the gyro alone",)
    return Rerun(NAME, inputs.t, X, None, None, None, None, groups, used, notes)


def _rerun(inputs: SensorInputs, config: SeedEkfConfig, heights: HeightConfigs,
           options: RerunOptions) -> Rerun:
    return rerun_seed(inputs, config, options.use_mag)


def _qr(config: SeedEkfConfig) -> tuple[list[float], list[float]]:
    return list(config.q), list(config.r)


def _parameters(config: SeedEkfConfig) -> list[tuple[str, float]]:
    out = [(f"EKF_Q_{s}", v) for s, v in zip(("PHI", "THE", "PSI"), config.q, strict=True)]
    out += [(f"EKF_R_{s}", v) for s, v in zip(
        ("AX", "AY", "GX", "GY", "GZ", "PHIM", "THEM", "NZ"), config.r, strict=True)]
    return out


def _warm_up(inputs: SensorInputs) -> None:
    for store_cov in (False, True):
        run_seed_ekf(SeedEkfConfig(), inputs.t, inputs.gyro, inputs.accel, inputs.mag,
                     store_cov=store_cov)


ENTRY = Estimator(
    name=NAME,
    title="the seed's attitude EKF (27)-(32) with the altitude KF (33)-(35)",
    config_type=SeedEkfConfig, rerun=_rerun, height="altitude_kf", knobs=SEED_KNOBS, qr=_qr,
    parameters=_parameters,
    nis_note="NIS groups: the seed EKF's 5 informative rows of (30) [a_x, a_y, phi_mag, "
             "theta_mag, N_z] (5 dof; 2 where no fresh magnetometer reading), barometer "
             "(1 dof); the 3 gyro rows are left out: zero rows of C (31), innovation 0",
    former_names=("paper",), live=live_block(NAME), warm_up=_warm_up)
