"""The flight controller's tunable parameters: names, defaults, limits, meaning.

Named in PX4's style (upper case, at most 16 characters) so that the parameter protocol and
parameter files carry them unchanged. The defaults are the seed's: LQR weights (36), which
it used with the estimators in the loop (4.1); EKF weights (32); altitude KF weights (35).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from analysis.control.lqr import SIMULATION_WEIGHTS, LoopWeights, LqrWeights
from analysis.estimators import AltitudeKfConfig, FullEkfConfig, SeedEkfConfig
from analysis.estimators.altitude_kf import Q_ALT, R_ALT_PA2
from analysis.estimators.full_ekf import (
    Q_ANGLE,
    Q_BIAS,
    R_ACC,
    R_ACC_AIDED,
    R_ACC_FLIGHT,
    R_MAG,
)
from analysis.estimators.ins_ekf import FILTER_PERIOD_S
from analysis.estimators.seed_ekf import Q_SEED, R_SEED
from analysis.model.sensors import GNSS_H_ACC_M, GNSS_VEL_ACC_M_S, SensorConfig


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    minimum: float
    maximum: float
    description: str
    integer: bool = False


def _weights(prefix: str, labels: tuple[str, ...], values: tuple[float, ...],
             what: str) -> list[ParamSpec]:
    return [ParamSpec(f"{prefix}{label}", float(v), 1e-6, 1e9, f"{what} {label.lower()}")
            for label, v in zip(labels, values, strict=True)]


#: The simulated IMU has no bias: its walks and initial uncertainties are small ones (not 0:
#: the filter that reads them needs some).
SIM_GYRO_BIAS_NOISE = 1e-5
SIM_ACCEL_BIAS_NOISE = 1e-4
SIM_GYRO_BIAS_INIT = 0.01
SIM_ACCEL_BIAS_INIT = 0.05
SENSOR_NOISE_MEANING = {
    "EKF2_PREDICT_US": "the period the IMU noises are per step of, us",
    "EKF2_GYR_NOISE": "gyro noise, rad/s", "EKF2_ACC_NOISE": "accelerometer noise, m/s^2",
    "EKF2_GYR_B_NOISE": "gyro bias random walk, rad/s^2",
    "EKF2_ACC_B_NOISE": "accelerometer bias random walk, m/s^3",
    "EKF2_GBIAS_INIT": "initial gyro bias uncertainty, rad/s",
    "EKF2_ABIAS_INIT": "initial accelerometer bias uncertainty, m/s^2",
    "EKF2_MAG_NOISE": "magnetometer noise, gauss", "EKF2_BARO_NOISE": "barometer noise, m",
    "EKF2_GPS_V_NOISE": "GNSS velocity noise, m/s", "EKF2_GPS_P_NOISE": "GNSS position noise, m",
}


def sensor_noise_params(sensors: SensorConfig) -> dict[str, float]:
    """The simulated sensors as PX4's EKF2 parameters describe a vehicle's sensors: what a
    PX4 tuned to them would hold, so that a recording says what its sensors' noise was.

    EKF2's IMU noises are per step of its own period (EKF2_PREDICT_US, 10 ms), densities
    ``sigma^2 T``: the simulated IMU's white noise per sample at ``imu_rate_hz`` is stated as
    ``sigma sqrt(tau_IMU / T)`` (0.005 rad/s per 4 ms sample: 0.0032 rad/s)."""
    per_period = math.sqrt(1.0 / sensors.imu_rate_hz / FILTER_PERIOD_S)
    return {"EKF2_GYR_NOISE": sensors.gyro_noise_rad_s * per_period,
            "EKF2_ACC_NOISE": sensors.accel_noise_m_s2 * per_period,
            "EKF2_PREDICT_US": FILTER_PERIOD_S * 1e6,
            "EKF2_GYR_B_NOISE": SIM_GYRO_BIAS_NOISE, "EKF2_ACC_B_NOISE": SIM_ACCEL_BIAS_NOISE,
            "EKF2_GBIAS_INIT": SIM_GYRO_BIAS_INIT, "EKF2_ABIAS_INIT": SIM_ACCEL_BIAS_INIT,
            "EKF2_MAG_NOISE": sensors.mag_noise_gauss, "EKF2_BARO_NOISE": sensors.baro_noise_m,
            "EKF2_GPS_V_NOISE": GNSS_VEL_ACC_M_S, "EKF2_GPS_P_NOISE": GNSS_H_ACC_M}


_ATT = SIMULATION_WEIGHTS.attitude
_ALT = SIMULATION_WEIGHTS.altitude
_POS = SIMULATION_WEIGHTS.position

PARAMS: tuple[ParamSpec, ...] = (
    *_weights("LQR_ATT_Q_", ("P", "Q", "R", "PHI", "THE", "PSI"), _ATT.q,
              "attitude LQR state weight (36a) on"),
    ParamSpec("LQR_ATT_R_MOT", _ATT.r[0], 1e-6, 1e6, "attitude LQR input weight, motors"),
    ParamSpec("LQR_ATT_R_SRV", _ATT.r[4], 1e-6, 1e6, "attitude LQR input weight, servos"),
    *_weights("LQR_ALT_Q_", ("W", "Z"), _ALT.q, "altitude LQR state weight (36b) on"),
    ParamSpec("LQR_ALT_R", _ALT.r[0], 1e-6, 1e6, "altitude LQR input weight"),
    *_weights("LQR_POS_Q_", ("U", "V", "X", "Y"), _POS.q, "position LQR state weight (36c) on"),
    ParamSpec("LQR_POS_R", _POS.r[0], 1e-6, 1e6, "position LQR input weight"),
    *_weights("EKF_Q_", ("PHI", "THE", "PSI"), Q_SEED, "attitude EKF process noise (32a),"),
    *_weights("EKF_R_", ("AX", "AY", "GX", "GY", "GZ", "PHIM", "THEM", "NZ"), R_SEED,
              "attitude EKF measurement noise (32b),"),
    *_weights("KF_ALT_Q_", ("VZ", "Z"), Q_ALT, "altitude KF process noise (35a),"),
    ParamSpec("KF_ALT_R", R_ALT_PA2, 1e-6, 1e9, "altitude KF barometer noise (35b), Pa^2"),
    ParamSpec("FEKF_Q_ANG", Q_ANGLE, 1e-12, 1.0, "full EKF angle process density, rad^2/s"),
    ParamSpec("FEKF_Q_BIAS", Q_BIAS, 1e-14, 1.0, "full EKF gyro-bias density, (rad/s)^2/s"),
    ParamSpec("FEKF_R_ACC", R_ACC[0], 1e-6, 1e3, "full EKF accelerometer noise, (m/s^2)^2"),
    ParamSpec("FEKF_R_ACC_AID", R_ACC_AIDED[0], 1e-6, 1e3,
              "full EKF accelerometer noise with velocity aiding, (m/s^2)^2"),
    ParamSpec("FEKF_R_ACC_FLT", R_ACC_FLIGHT, 1e-6, 1e3,
              "full EKF accelerometer noise in flight without velocity, (m/s^2)^2"),
    ParamSpec("FEKF_R_MAG", R_MAG[0], 1e-8, 10.0, "full EKF magnetometer noise (unit field)"),
    *[ParamSpec(f"TRIM_{s}", 0.0, -200.0, 200.0, f"servo trim of {s.lower()}, us")
      for s in ("PHI2", "PHI4", "THE2", "THE4")],
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "takeoff altitude, m"),
    ParamSpec("MPC_LAND_SPEED", 0.7, 0.1, 3.0, "landing descent speed, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_UP", 1.0, 0.1, 5.0, "climb speed in takeoff, m/s"),
    ParamSpec("SYS_HITL", 0, 0, 1, "hardware in the loop (read only here)", integer=True),
    *(ParamSpec(name, value, 0.0, 1e3 if name != "EKF2_PREDICT_US" else 1e5,
                f"{SENSOR_NOISE_MEANING[name]} (the simulated sensors'; PX4 EKF2's name; "
                "read by `aliv estimate --estimator ins`, not used on board)",
                integer=name == "EKF2_PREDICT_US")
      for name, value in sensor_noise_params(SensorConfig()).items()),
)

PARAM_SPECS: dict[str, ParamSpec] = {p.name: p for p in PARAMS}


def default_params() -> dict[str, float]:
    return {p.name: p.default for p in PARAMS}


def check_param(name: str, value: float) -> float:
    """The value to store for ``name``, or ValueError naming what is wrong."""
    spec = PARAM_SPECS.get(name)
    if spec is None:
        raise ValueError(f"unknown parameter {name!r}")
    if not (value == value) or not spec.minimum <= value <= spec.maximum:
        raise ValueError(f"{name}: {value!r} outside {spec.minimum:g}..{spec.maximum:g}")
    return float(round(value)) if spec.integer else float(value)


def lqr_weights(params: dict[str, float]) -> LqrWeights:
    """The LQR weights the parameters describe."""
    att_r = (params["LQR_ATT_R_MOT"],) * 4 + (params["LQR_ATT_R_SRV"],) * 4
    return LqrWeights(
        attitude=LoopWeights(
            q=tuple(params[f"LQR_ATT_Q_{s}"] for s in ("P", "Q", "R", "PHI", "THE", "PSI")),
            r=att_r),
        altitude=LoopWeights(q=(params["LQR_ALT_Q_W"], params["LQR_ALT_Q_Z"]),
                             r=(params["LQR_ALT_R"],) * 8),
        position=LoopWeights(q=tuple(params[f"LQR_POS_Q_{s}"] for s in ("U", "V", "X", "Y")),
                             r=(params["LQR_POS_R"],) * 8),
    )


def servo_trims_us(params: dict[str, float]) -> tuple[float, float, float, float]:
    return tuple(params[f"TRIM_{s}"] for s in ("PHI2", "PHI4", "THE2", "THE4"))  # type: ignore


def seed_ekf_config(params: dict[str, float], base: SeedEkfConfig) -> SeedEkfConfig:
    return replace(
        base,
        q=tuple(params[f"EKF_Q_{s}"] for s in ("PHI", "THE", "PSI")),
        r=tuple(params[f"EKF_R_{s}"] for s in ("AX", "AY", "GX", "GY", "GZ", "PHIM", "THEM",
                                               "NZ")),
    )


def full_ekf_config(params: dict[str, float], base: FullEkfConfig) -> FullEkfConfig:
    q_ang, q_bias = params["FEKF_Q_ANG"], params["FEKF_Q_BIAS"]
    return replace(base, q=(q_ang,) * 3 + (q_bias,) * 3, r_acc=(params["FEKF_R_ACC"],) * 3,
                   r_acc_aided=(params["FEKF_R_ACC_AID"],) * 3,
                   r_acc_flight=params["FEKF_R_ACC_FLT"], r_mag=(params["FEKF_R_MAG"],) * 3)


def altitude_kf_config(params: dict[str, float], base: AltitudeKfConfig) -> AltitudeKfConfig:
    return replace(base, q=(params["KF_ALT_Q_VZ"], params["KF_ALT_Q_Z"]),
                   r_pa2=params["KF_ALT_R"])
