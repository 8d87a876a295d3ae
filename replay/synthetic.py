"""Synthetic flights with truth, for tests and benchmarks of the reruns (no file I/O).

:func:`synthetic_flight` builds a flight in the schema's topics (imu, mag, baro, attitude,
local_position, truth) from exact kinematics (15)-(16) and sensor models (17)-(20) with
Gaussian noise. With ``matched=True`` the data follow the filters' own noise models exactly
(full EKF: gyro white noise of density q_angle, bias random walk of density q_bias, accelerometer
noise r_acc, no linear acceleration; altitude KF: the random walk (33) with Q per step and a
barometer with R Pa^2), so their innovations should be consistent (NIS inside its 95 % bounds
95 % of the time); the magnetometer reading is normalised by the filter, which removes the
radial part of its noise, so that group's NIS is about 2/3 of chi-square 3's.

:class:`SimpleFlight` is the :class:`flightdata.flight.Flight` API reduced to what the reruns use,
for flights built in memory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.estimators.altitude_kf import BARO_EXPONENT, BARO_SCALE_M, P0_SEA_LEVEL
from analysis.estimators.full_ekf import Q_ANGLE, Q_BIAS, R_ACC, R_MAG
from analysis.model.airframe import GRAVITY_M_S2
from analysis.model.frames import body_to_ned_many

G = GRAVITY_M_S2  # the model's gravity (the airframe default), defined once
EPOCH = 1.7e9  # s: flights are stamped in ground time (seconds since the Unix epoch)


@dataclass
class SimpleFlight:
    """A flight held in memory with the reader's API (topics of flightdata.schema)."""

    topics: dict[str, dict[str, np.ndarray]]
    format: str = "synthetic"
    path: Path = Path("synthetic")
    vehicle: dict[str, str] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)
    messages: list = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    time_base: str = "synthetic"

    def has(self, topic: str, *columns: str) -> bool:
        cols = self.topics.get(topic)
        return cols is not None and all(c in cols for c in columns)

    def column(self, topic: str, name: str) -> np.ndarray:
        return self.topics[topic][name]

    @property
    def duration_s(self) -> float:
        ts = [c["t"] for c in self.topics.values() if len(c.get("t", ())) > 0]
        return float(max(t[-1] for t in ts) - min(t[0] for t in ts)) if ts else 0.0

    def span(self) -> tuple[float, float]:
        ts = [c["t"] for c in self.topics.values() if len(c.get("t", ())) > 0]
        return float(min(t[0] for t in ts)), float(max(t[-1] for t in ts))


def _every(t: np.ndarray, rate_hz: float, imu_hz: float) -> np.ndarray:
    step = max(1, int(round(imu_hz / rate_hz)))
    return np.arange(0, t.shape[0], step)


def synthetic_flight(
    duration_s: float = 60.0, imu_hz: float = 250.0, seed: int = 0, *, matched: bool = False,
    mag_hz: float = 50.0, baro_hz: float = 50.0, attitude_hz: float = 50.0,
    position_hz: float = 10.0, mag_topic: bool = True, accel_sigma: float | None = None,
    gyro_sigma: float | None = None, gyro_bias: tuple[float, float, float] = (0.01, -0.02, 0.005),
    mag_sigma: float | None = None, baro_sigma_pa: float = 3.0, onboard_sigma_deg: float = 0.2,
    alt_q: tuple[float, float] = (1e-4, 1e-6), inclination_deg: float = 60.0,
) -> SimpleFlight:
    """A flight with truth (module docstring). Motion: roll and pitch swinging by up to
    ~17 deg, yaw turning at 0.2 rad/s, altitude climbing to ~5 m and back (or, when
    ``matched``, the altitude KF's random walk with ``alt_q`` per barometer step); horizontal
    acceleration of up to ~1 m/s^2 unless ``matched``. Noise: accelerometer ``accel_sigma``
    (m/s^2; default sqrt(r_acc) when matched, else 0.3), gyro ``gyro_sigma`` (rad/s; default
    sqrt(q_angle / dt) when matched, else 0.01), magnetometer ``mag_sigma`` (gauss, field
    0.5 gauss; default sqrt(r_mag) of it when matched, else 0.005), barometer
    ``baro_sigma_pa``; no velocity in local_position when matched; the onboard estimate is
    the truth plus ``onboard_sigma_deg`` of noise, delayed by 20 ms."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * imu_hz)) + 1
    dt = 1.0 / imu_hz
    t = np.arange(n) * dt
    w1, w2 = 2 * math.pi * 0.11, 2 * math.pi * 0.07
    phi = 0.3 * np.sin(w1 * t)
    theta = 0.25 * np.sin(w2 * t + 0.7)
    psi = 0.2 * t
    dphi, dtheta, dpsi = 0.3 * w1 * np.cos(w1 * t), 0.25 * w2 * np.cos(w2 * t + 0.7), 0.2 + 0 * t
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    omega = np.stack([dphi - st * dpsi, cf * dtheta + sf * ct * dpsi,
                      -sf * dtheta + cf * ct * dpsi], axis=1)
    S = body_to_ned_many(phi, theta, psi)
    if matched:
        a_ned = np.zeros((n, 3))
        v_ned = np.zeros((n, 3))
        pos = np.zeros((n, 3))
        sa = math.sqrt(R_ACC[0]) if accel_sigma is None else accel_sigma
        sg = math.sqrt(Q_ANGLE / dt) if gyro_sigma is None else gyro_sigma
        bias = np.asarray(gyro_bias) + np.cumsum(
            math.sqrt(Q_BIAS * dt) * rng.standard_normal((n, 3)), axis=0)
    else:
        wa = 2 * math.pi * 0.05
        a_ned = np.stack([1.0 * np.sin(wa * t), 0.6 * np.cos(1.3 * wa * t), 0 * t], axis=1)
        v_ned = np.stack([-1.0 / wa * np.cos(wa * t), 0.6 / (1.3 * wa) * np.sin(1.3 * wa * t),
                          0 * t], axis=1)
        pos = np.cumsum(v_ned * dt, axis=0)
        sa = 0.3 if accel_sigma is None else accel_sigma
        sg = 0.01 if gyro_sigma is None else gyro_sigma
        bias = np.tile(np.asarray(gyro_bias, dtype=np.float64), (n, 1))
    f = np.einsum("nij,ni->nj", S, a_ned - np.array([0.0, 0.0, G]))
    accel = f + sa * rng.standard_normal((n, 3))
    # the gyro's sample k is the rate over the step to t[k + 1] (the filter's predict)
    gyro = omega + bias + sg * rng.standard_normal((n, 3))
    inc = math.radians(inclination_deg)
    n_I = np.array([math.cos(inc), 0.0, math.sin(inc)])
    km = _every(t, mag_hz, imu_hz)
    if mag_sigma is None:  # matched: r_mag on the unit field, 0.5 gauss
        mag_sigma = 0.5 * math.sqrt(R_MAG[0]) if matched else 0.005
    mag = 0.5 * np.einsum("nij,i->nj", S[km], n_I) + mag_sigma * rng.standard_normal((km.size, 3))
    # altitude (NED down, relative) on the barometer times
    kb = _every(t, baro_hz, imu_hz)
    if matched:
        nb = kb.size
        dtb = kb[1] * dt if nb > 1 else dt
        wz = rng.standard_normal((nb, 2)) * np.sqrt(np.asarray(alt_q))
        zd = np.cumsum(wz[:, 0])
        z_b = np.concatenate([[0.0], np.cumsum(dtb * zd[:-1] + wz[1:, 1])])
        z_all = np.interp(t, t[kb], z_b)
    else:
        z_all = -5.0 * np.sin(math.pi * t / max(duration_s, 1e-9)) ** 2
        z_b = z_all[kb]
    h_ref = 200.0
    p = P0_SEA_LEVEL * (1.0 - (h_ref - z_b) / BARO_SCALE_M) ** BARO_EXPONENT
    p = p + baro_sigma_pa * rng.standard_normal(kb.size)
    te = EPOCH + t
    ka = _every(t, attitude_hz, imu_hz)
    kp = _every(t, position_hz, imu_hz)
    on = np.radians(onboard_sigma_deg) * rng.standard_normal((ka.size, 3))
    lag = 0.02
    nan = np.full(n, np.nan)

    def cols(idx: np.ndarray, **c: np.ndarray) -> dict[str, np.ndarray]:
        base = {"t": te[idx], "t_boot_s": t[idx], "sysid": np.ones(idx.size)}
        return {**base, **c}

    imu = cols(np.arange(n), accel_x=accel[:, 0], accel_y=accel[:, 1], accel_z=accel[:, 2],
               gyro_x=gyro[:, 0], gyro_y=gyro[:, 1], gyro_z=gyro[:, 2])
    topics = {"imu": imu, "baro": cols(kb, pressure_pa=p)}
    if mag_topic:
        topics["mag"] = cols(km, mag_x=mag[:, 0], mag_y=mag[:, 1], mag_z=mag[:, 2])
    else:
        for i, c in enumerate("xyz"):
            m = nan.copy()
            m[km] = mag[:, i]
            imu[f"mag_{c}"] = m
    wrap = (psi + math.pi) % (2 * math.pi) - math.pi
    true_att = np.stack([phi, theta, wrap], axis=1)
    delayed = np.stack([np.interp(t[ka] - lag, t, a) for a in (phi, theta, np.unwrap(psi))],
                       axis=1) + on
    delayed[:, 2] = (delayed[:, 2] + math.pi) % (2 * math.pi) - math.pi
    topics["attitude"] = cols(ka, roll=delayed[:, 0], pitch=delayed[:, 1], yaw=delayed[:, 2])
    topics["truth"] = cols(ka, roll=true_att[ka, 0], pitch=true_att[ka, 1], yaw=true_att[ka, 2],
                           alt_m=h_ref - z_all[ka], vn=v_ned[ka, 0], ve=v_ned[ka, 1],
                           vd=v_ned[ka, 2])
    lp = cols(kp, x=pos[kp, 0], y=pos[kp, 1], z=z_all[kp])
    if not matched:  # matched: no velocity aiding (its R would not match the data)
        lp.update(vx=v_ned[kp, 0], vy=v_ned[kp, 1], vz=v_ned[kp, 2])
    topics["local_position"] = lp
    return SimpleFlight(topics=topics, path=Path(f"synthetic-{duration_s:g}s-seed{seed}"))
