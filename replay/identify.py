"""Servo trims and actuator effectiveness identified from a flight log (``aliv identify``).

Equation error on the rigid body around hover, with the model as the reference. Per IMU
sample, the measured body wrench per unit inertia and mass

    y = [ Omega' + I^-1 (Omega x I Omega) ;  f ]             (12), (13), (17)

(Omega' from the differentiated gyro, f the accelerometer's specific force, both body FRD)
is regressed on the actuator states, the logged PWMs passed through the model's first-order
lags (1)-(2):

    y = sum_motors k_j B_j m_j^2 / (2 PWM0)                  motors: (1), (3) have no offset
      + sum_servos k_j B_j (s_j - c - delta_j)               servos: (2) about a true zero
      + e

B_j is column j of the model's hover input matrix (23) (rows p q r u v w of
:func:`analysis.control.linear_model.linearize_hover`), PWM0 the model's hover PWM, c the
model's servo centre. The unknowns are the effectiveness k_j of each column relative to the
model's (8) and the servo trim offsets delta_j (4): the PWM, relative to the model's centre,
at which each servo puts its rotor at zero tilt. A trim offset shows as a constant wrench
(-k_j delta_j B_j) that the controller balances; the four servo columns are independent in
the u, v, q and r rows, so the four offsets are separable from hover alone. With
theta_j = k_j delta_j the model is linear: least squares, weighted per row by the residual
variance, with a heteroscedasticity-and-autocorrelation-consistent (Newey-West) covariance,
because the residuals of filtered, differentiated signals are correlated in time.

Both sides are low-passed by the same zero-phase filter before the fit (what a linear
relation keeps), so the gyro's derivative does not amplify noise; only samples in the air
(the model's thrust from the logged motors above ``airborne_thrust_fraction`` of the weight,
the tilt below ``max_tilt_deg``) are used, away from take-off and landing.

A quantity the log cannot support is reported as such, never as a number: no actuator
outputs, outputs that are not the ALIV3's eight channels (a generic quadrotor's log carries
motors only, no servos), no IMU, outputs or IMU too slow for the actuator dynamics, too little
time in the air, a column that hardly moves (its effectiveness is then held at the model's,
and the trims are relative to it), or a confidence interval wider than the configured limit.

JSON (:meth:`Identification.as_dict`):

- ``log``, ``format``: the file and its format; ``airframe_reference``: what the model is;
- ``supported``: whether anything could be identified; ``why_not``: the reasons that hold
  for the whole log (empty when none);
- ``samples``, ``airborne_s``, ``imu_rate_hz``, ``output_rate_hz``, ``has_attitude``: the
  data the fit used;
- ``servo_trim_us``: per servo (``s_phi2``, ``s_phi4``, ``s_theta2``, ``s_theta4``)
  ``value`` (us, the PWM offset from the model's ``servo_centre_us`` at which the servo is at
  zero tilt: the value for its ``TRIM_*`` parameter), ``ci95`` [low, high], ``supported``,
  ``why_not`` (null when supported), ``param`` (the ``TRIM_*`` name), ``log_param_us`` (its
  value in the log, or null) and ``note`` (e.g. relative to the model's effectiveness);
- ``effectiveness``: per actuator (``m1`` .. ``s_theta4``) ``value`` (column j of B relative
  to the model's, 1 = as modelled), ``ci95``, ``supported``, ``why_not``, ``excitation_us``
  (standard deviation of the lagged PWM in the fit) and ``model_column`` (the model's B
  column: p', q', r' in rad/s^2/us, u', v', w' in m/s^2/us);
- ``fit``: per row (``p_dot`` ``q_dot`` ``r_dot`` ``f_x`` ``f_y`` ``f_z``) ``r2`` and
  ``residual_std``.

Values not identified are null.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, signal

from analysis.control.linear_model import linearize_hover
from analysis.model.airframe import ACTUATOR_NAMES, ALIV3, Airframe
from flightdata.flight import FlightLike
from replay.identify_wrench import body_accelerations
from replay.vehicle_clock import on_vehicle_clock

SERVO_NAMES: tuple[str, ...] = ACTUATOR_NAMES[4:]
TRIM_PARAMS: dict[str, str] = {"s_phi2": "TRIM_PHI2", "s_phi4": "TRIM_PHI4",
                               "s_theta2": "TRIM_THE2", "s_theta4": "TRIM_THE4"}
ROWS: tuple[str, ...] = ("p_dot", "q_dot", "r_dot", "f_x", "f_y", "f_z")
Z95 = 1.959963984540054  # two-sided 95 % of the standard normal


@dataclass(frozen=True)
class IdentifyConfig:
    """What the identification asks of a log, and how it filters it."""

    #: Zero-phase low-pass (Butterworth, order 4) on every signal of the fit, Hz. Far above
    #: the closed loop's bandwidth (about 1-3 Hz), below the gyro derivative's noise.
    cutoff_hz: float = 10.0
    #: The fit's sample rate after filtering (decimation), Hz.
    fit_rate_hz: float = 30.0
    #: In the air: the model's thrust from the logged motors above this fraction of m g ...
    airborne_thrust_fraction: float = 0.8
    #: ... and the tilt (from the log's attitude, when it has one) below this.
    max_tilt_deg: float = 35.0
    #: Seconds left out at each end of every airborne stretch (take-off, landing, filter).
    edge_s: float = 1.0
    min_airborne_s: float = 10.0
    min_imu_rate_hz: float = 100.0
    #: The servo lag is 0.06 s: outputs much slower than that cannot show the servos' motion.
    min_output_rate_hz: float = 20.0
    #: A column whose lagged PWM moves less than this (standard deviation) is not excited.
    min_excitation_us: float = 1.0
    #: Largest 95 % half-width to call an effectiveness identified (relative to the model).
    max_effectiveness_ci: float = 0.25
    #: Largest 95 % half-width to call a trim identified, us.
    max_trim_ci_us: float = 10.0
    #: Newey-West lag window, seconds of the fit's samples.
    hac_window_s: float = 2.0


@dataclass
class Estimate:
    """One identified quantity, or why it could not be."""

    value: float | None = None
    ci95: tuple[float, float] | None = None
    supported: bool = False
    why_not: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "value": _finite(self.value),
            "ci95": None if self.ci95 is None else [_finite(v) for v in self.ci95],
            "supported": self.supported,
            "why_not": self.why_not,
        }
        out.update(self.extra)
        return out


@dataclass
class Identification:
    """What :func:`identify` found (see the module doc for the JSON)."""

    log: str
    format: str
    airframe_reference: str
    why_not: list[str] = field(default_factory=list)
    servo_trim_us: dict[str, Estimate] = field(default_factory=dict)
    effectiveness: dict[str, Estimate] = field(default_factory=dict)
    fit: dict[str, dict[str, float]] = field(default_factory=dict)
    samples: int = 0
    airborne_s: float = 0.0
    imu_rate_hz: float | None = None
    output_rate_hz: float | None = None
    has_attitude: bool = False

    @property
    def supported(self) -> bool:
        return any(e.supported for e in (*self.servo_trim_us.values(),
                                         *self.effectiveness.values()))

    def as_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "format": self.format,
            "airframe_reference": self.airframe_reference,
            "supported": self.supported,
            "why_not": list(self.why_not),
            "samples": self.samples,
            "airborne_s": round(self.airborne_s, 3),
            "imu_rate_hz": _finite(self.imu_rate_hz),
            "output_rate_hz": _finite(self.output_rate_hz),
            "has_attitude": self.has_attitude,
            "servo_trim_us": {k: v.as_dict() for k, v in self.servo_trim_us.items()},
            "effectiveness": {k: v.as_dict() for k, v in self.effectiveness.items()},
            "fit": self.fit,
        }


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


# --- the data --------------------------------------------------------------------------------
@dataclass
class _Series:
    t: np.ndarray  # uniform grid, s
    pwm: np.ndarray  # (N, 8) logged PWM held between messages, seed input order
    gyro: np.ndarray  # (N, 3)
    accel: np.ndarray  # (N, 3)
    tilt: np.ndarray | None  # (N,) rad, from the log's attitude


def _rate(t: np.ndarray) -> float:
    d = np.diff(t)
    d = d[d > 0]
    return float(1.0 / np.median(d)) if d.size else math.nan


def _outputs(flight: FlightLike, airframe: Airframe) -> tuple[np.ndarray, np.ndarray] | str:
    """(t, PWM (N, 8) in the seed's input order), or why the log has none usable."""
    table = flight.topics.get("actuator_outputs")
    if not table or len(table.get("t", ())) == 0:
        return "the log has no actuator outputs (PWM)"
    named = np.column_stack([np.asarray(table.get(n, np.full(len(table["t"]), np.nan)),
                                        dtype=float) for n in ACTUATOR_NAMES])
    rows = np.isfinite(named).all(axis=1)
    if not rows.any():
        why = flight.vehicle.get("output_names", "")
        port0 = np.asarray(table.get("port", np.zeros(len(table["t"]))), dtype=float) == 0
        moving = []
        for i in range(1, 17):
            ch = np.asarray(table.get(f"servo{i}", np.full(len(port0), np.nan)), dtype=float)
            ch = ch[port0 & np.isfinite(ch)]
            if ch.size > 1 and float(np.std(ch)) > 1.0:
                moving.append(f"servo{i}")
        text = "the outputs are not the ALIV3's 8 channels (4 motors + 4 tilt servos)"
        if why:
            text += f": {why}"
        if moving:
            text += (f"; channels moving: {', '.join(moving)}"
                     + (" (a quadrotor's motors, no servos)" if len(moving) == 4 else ""))
        return text
    t = np.asarray(table["t"], dtype=float)[rows]
    pwm = named[rows]
    if tuple(airframe.output_mapping) != ACTUATOR_NAMES and all(
            f"servo{i}" in table for i in range(1, 9)):
        # the reader named the channels by ALIV3's mapping; the model's airframe has its own
        raw = np.column_stack([np.asarray(table[f"servo{i}"], dtype=float)[rows]
                               for i in range(1, 9)])
        pwm = raw[:, airframe.output_to_actuator]
    order = np.argsort(t, kind="stable")
    return t[order], pwm[order]


def _imu(flight: FlightLike) -> tuple[np.ndarray, np.ndarray, np.ndarray] | str:
    table = flight.topics.get("imu")
    cols = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
    if not table or len(table.get("t", ())) == 0 or any(c not in table for c in cols):
        return "the log has no IMU (specific force and body rates)"
    data = np.column_stack([np.asarray(table[c], dtype=float) for c in cols])
    rows = np.isfinite(data).all(axis=1)
    raw = table.get("raw_counts")
    if raw is not None:
        rows &= ~(np.asarray(raw, dtype=float) == 1)
    ids = table.get("imu_id")
    if ids is not None and rows.any():  # one sensor instance: the first the log has
        ids = np.asarray(ids, dtype=float)
        finite = ids[rows & np.isfinite(ids)]
        if finite.size:
            rows &= ids == finite.min()
    if not rows.any():
        return "the log's IMU has no specific force and body rates in SI units"
    t = np.asarray(table["t"], dtype=float)[rows]
    order = np.argsort(t, kind="stable")
    return t[order], data[rows][order, :3], data[rows][order, 3:]


def _tilt(flight: FlightLike) -> tuple[np.ndarray, np.ndarray] | None:
    table = flight.topics.get("attitude")
    if not table or len(table.get("t", ())) < 2 or "roll" not in table:
        return None
    t = np.asarray(table["t"], dtype=float)
    roll, pitch = np.asarray(table["roll"], float), np.asarray(table["pitch"], float)
    ok = np.isfinite(t) & np.isfinite(roll) & np.isfinite(pitch)
    if ok.sum() < 2:
        return None
    order = np.argsort(t[ok])
    tilt = np.arccos(np.clip(np.cos(roll[ok]) * np.cos(pitch[ok]), -1.0, 1.0))
    return t[ok][order], tilt[order]


def _resample(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The outputs on the IMU's grid, linearly between messages: an output stream slower
    than the controller samples it, and holding each sample until the next would delay it by
    half a period on average (10 ms at 50 Hz, a sixth of the servo lag), which biases the
    effectiveness low."""
    return np.column_stack([np.interp(t, t_src, values[:, j]) for j in range(values.shape[1])])


# --- the regression --------------------------------------------------------------------------
def _lag(x: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """First-order lag (1), (2), exact for an input held between samples: the state at t_k
    comes from the outputs up to t_{k-1}, a_k = a_{k-1} + alpha (u_{k-1} - a_{k-1}); it starts
    at the first value."""
    alpha = 1.0 - math.exp(-dt / tau)
    num, den = [0.0, alpha], [1.0, alpha - 1.0]
    zi = signal.lfiltic(num, den, y=[x[0]], x=[x[0]])
    return signal.lfilter(num, den, x, zi=zi)[0]


def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _newey_west(scores: np.ndarray, lags: int) -> np.ndarray:
    """Long-run covariance of the per-sample scores (N, P), Bartlett weights (Newey-West)."""
    s = scores.T @ scores
    for lag in range(1, min(lags, len(scores) - 1) + 1):
        gamma = scores[lag:].T @ scores[:-lag]
        s += (1.0 - lag / (lags + 1.0)) * (gamma + gamma.T)
    return s


def identify(flight: FlightLike, airframe: Airframe = ALIV3,
             config: IdentifyConfig | None = None, source: str = "") -> Identification:
    """Identify the servo trims and the actuator effectiveness of ``flight`` against
    ``airframe``; everything the log cannot support says why (never raises for that)."""
    cfg = config or IdentifyConfig()
    flight = on_vehicle_clock(flight)  # derivatives over the time the samples were taken in
    result = Identification(
        log=source, format=str(getattr(flight, "format", "")),
        airframe_reference="ALIV3" if airframe == ALIV3 else "the given airframe")
    for name in ACTUATOR_NAMES:
        result.effectiveness[name] = Estimate()
    for name in SERVO_NAMES:
        param = TRIM_PARAMS[name]
        logged = flight.parameters.get(param)
        result.servo_trim_us[name] = Estimate(extra={
            "param": param, "log_param_us": None if logged is None else float(logged),
            "note": None})

    series = _series(flight, airframe, cfg, result)
    if series is None:
        _not_supported(result, "; ".join(result.why_not))
        return result
    _fit(series, airframe, cfg, result)
    return result


def _not_supported(result: Identification, why: str) -> None:
    for est in (*result.servo_trim_us.values(), *result.effectiveness.values()):
        if not est.supported and est.why_not is None:
            est.why_not = why


def _series(flight: FlightLike, airframe: Airframe, cfg: IdentifyConfig,
            result: Identification) -> _Series | None:
    outputs = _outputs(flight, airframe)
    imu = _imu(flight)
    for part in (outputs, imu):
        if isinstance(part, str):
            result.why_not.append(part)
    raw = flight.topics.get("actuator_outputs")
    if raw and len(raw.get("t", ())) > 1:  # the rate tells even of outputs not usable
        t_raw = np.asarray(raw["t"], dtype=float)
        port = raw.get("port")
        if port is not None:
            t_raw = t_raw[np.asarray(port, dtype=float) == 0]
        result.output_rate_hz = _rate(np.sort(t_raw))
    if not isinstance(imu, str):
        result.imu_rate_hz = _rate(imu[0])
    if not isinstance(outputs, str):
        result.output_rate_hz = _rate(outputs[0])
    imu_rate, out_rate = result.imu_rate_hz, result.output_rate_hz
    if imu_rate is not None and not imu_rate >= cfg.min_imu_rate_hz:
        result.why_not.append(f"the IMU is logged at {imu_rate:.1f} Hz: too slow to "
                              f"differentiate the body rates (at least "
                              f"{cfg.min_imu_rate_hz:.0f} Hz)")
    if out_rate is not None and not out_rate >= cfg.min_output_rate_hz:
        result.why_not.append(
            f"the actuator outputs are logged at {out_rate:.1f} Hz: too slow for the "
            f"actuators' dynamics (servo lag {airframe.servo_time_constant_s:g} s; at least "
            f"{cfg.min_output_rate_hz:.0f} Hz)")
    if isinstance(outputs, str) or isinstance(imu, str) or result.why_not:
        return None
    t_out, pwm = outputs
    t_imu, accel, gyro = imu
    dt = 1.0 / result.imu_rate_hz
    start, end = max(t_out[0], t_imu[0]), min(t_out[-1], t_imu[-1])
    if not end - start > cfg.min_airborne_s:
        result.why_not.append(f"the outputs and the IMU overlap for {max(end - start, 0):.1f} s "
                              f"(at least {cfg.min_airborne_s:g} s in the air are needed)")
        return None
    t = np.arange(start, end, dt)
    grid_gyro = np.column_stack([np.interp(t, t_imu, gyro[:, a]) for a in range(3)])
    grid_accel = np.column_stack([np.interp(t, t_imu, accel[:, a]) for a in range(3)])
    attitude = _tilt(flight)
    result.has_attitude = attitude is not None
    tilt = None if attitude is None else np.interp(t, *attitude)
    return _Series(t, _resample(t_out, pwm, t), grid_gyro, grid_accel, tilt)


def _fit(s: _Series, airframe: Airframe, cfg: IdentifyConfig, result: Identification) -> None:
    dt = float(s.t[1] - s.t[0])
    lo, hi = airframe.pwm_min_us, airframe.pwm_max_us
    pwm = np.clip(s.pwm, lo, hi)
    pwm[:, :4] = np.where(s.pwm[:, :4] < lo[:4], 0.0, pwm[:, :4])  # a stopped motor (1)
    taus = [airframe.motor_time_constant_s] * 4 + [airframe.servo_time_constant_s] * 4
    act = np.column_stack([_lag(pwm[:, j], taus[j], dt) for j in range(8)])

    # in the air: the model's thrust of the logged motors holds most of the weight
    thrust = airframe.thrust_per_pwm2_n_per_us2 * np.sum(act[:, :4] ** 2, axis=1)
    air = thrust > cfg.airborne_thrust_fraction * airframe.mass_kg * airframe.gravity_m_s2
    if s.tilt is not None:
        air &= s.tilt < math.radians(cfg.max_tilt_deg)
    edge = int(round(cfg.edge_s / dt))
    keep = np.zeros_like(air)
    for a, b in _segments(air):
        if b - a > 2 * edge:
            keep[a + edge:b - edge] = True
    result.airborne_s = float(keep.sum() * dt)
    if result.airborne_s < cfg.min_airborne_s:
        msg = (f"only {result.airborne_s:.1f} s in the air (the model's thrust from the logged "
               f"motors above {cfg.airborne_thrust_fraction:.0%} of the weight"
               + (f", tilt below {cfg.max_tilt_deg:g} deg" if s.tilt is not None else "")
               + f"); at least {cfg.min_airborne_s:g} s are needed")
        result.why_not.append(msg)
        _not_supported(result, msg)
        return

    # the same zero-phase low-pass on both sides (the model's wrench is filtered after it is
    # computed, so the comparison is exact for the model), then the filtered gyro's derivative
    sos = signal.butter(4, cfg.cutoff_hz, fs=1.0 / dt, output="sos")

    def filt(x: np.ndarray) -> np.ndarray:
        return signal.sosfiltfilt(sos, x, axis=0)

    gyro = filt(s.gyro)
    inertia = airframe.inertia_kg_m2
    gyroscopic = np.cross(gyro, gyro @ inertia.T) @ np.linalg.inv(inertia).T  # (12)
    y_all = np.column_stack([np.gradient(gyro, dt, axis=0) + gyroscopic, filt(s.accel)])
    step = max(1, int(round(1.0 / (dt * cfg.fit_rate_hz))))
    idx = np.flatnonzero(keep)[::step]
    y = y_all[idx]
    result.samples = len(idx)
    excitation = np.std(act[keep], axis=0)
    params = airframe.as_array()
    motors, servos = np.ascontiguousarray(act[:, :4]), np.ascontiguousarray(act[:, 4:])

    def predict(beta: np.ndarray) -> np.ndarray:
        w = body_accelerations(motors, servos, beta[:4], beta[4:8], beta[8:], params)
        return filt(w)[idx]

    b = linearize_hover(airframe).B[:6]
    fixed = np.zeros(N_PARAMS, dtype=bool)
    for j, name in enumerate(ACTUATOR_NAMES):
        result.effectiveness[name].extra = {
            "excitation_us": round(float(excitation[j]), 3),
            "model_column": [float(v) for v in b[:, j]]}
        if excitation[j] < cfg.min_excitation_us:
            fixed[j] = True
            result.effectiveness[name].why_not = (
                f"{name} hardly moves in the air (standard deviation {excitation[j]:.2f} us, "
                f"less than {cfg.min_excitation_us:g} us): held at the model's")
    lags = max(1, int(round(cfg.hac_window_s * cfg.fit_rate_hz)))
    while True:  # refit holding the columns a fit could not resolve at the model's
        beta, cov, resid = _solve(y, predict, fixed, lags)
        half = Z95 * np.sqrt(np.maximum(np.diag(cov), 0.0))
        wide = [j for j in range(8) if not fixed[j] and half[j] > cfg.max_effectiveness_ci]
        if not wide:
            break
        for j in wide:
            fixed[j] = True
            result.effectiveness[ACTUATOR_NAMES[j]].why_not = (
                f"too little excitation: the 95 % interval is +-{half[j]:.2f} of the "
                f"model's (at most +-{cfg.max_effectiveness_ci:g}); held at the model's")

    for j, name in enumerate(ACTUATOR_NAMES):
        est = result.effectiveness[name]
        if not fixed[j]:
            est.value = float(beta[j])
            est.ci95 = (float(beta[j] - half[j]), float(beta[j] + half[j]))
            est.supported, est.why_not = True, None
    for i, name in enumerate(SERVO_NAMES):
        p = 8 + i
        est = result.servo_trim_us[name]
        if fixed[4 + i]:
            est.extra["note"] = f"with the model's effectiveness of {name}"
        if half[p] <= cfg.max_trim_ci_us:
            est.value = float(beta[p])
            est.ci95 = (float(beta[p] - half[p]), float(beta[p] + half[p]))
            est.supported = True
        else:
            est.why_not = (f"too little information: the 95 % interval is +-{half[p]:.1f} us "
                           f"(at most +-{cfg.max_trim_ci_us:g} us)")
    total = np.sum((y - y.mean(axis=0)) ** 2, axis=0)
    for r, row in enumerate(ROWS):
        res = float(np.sum(resid[:, r] ** 2))
        result.fit[row] = {"r2": round(1.0 - res / total[r], 4) if total[r] > 0 else None,
                           "residual_std": float(np.sqrt(res / len(idx)))}


N_PARAMS = 12  # [motor gains (4), servo gains (4), servo zero offsets (4), us]


def _solve(y: np.ndarray, predict: Callable[[np.ndarray], np.ndarray], fixed: np.ndarray,
           hac_lags: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nonlinear least squares (scipy), rows weighted by their residual variance (two
    passes), with the Newey-West covariance; held parameters keep the model's value."""
    prior = np.concatenate([np.ones(8), np.zeros(4)])
    free = ~fixed

    def full(x: np.ndarray) -> np.ndarray:
        beta = prior.copy()
        beta[free] = x
        return beta

    weights = 1.0 / np.maximum(np.var(y, axis=0), 1e-12)
    x = prior[free]
    sw = np.sqrt(weights)
    for _ in range(2):
        sw = np.sqrt(weights)

        def residuals(x: np.ndarray, sw: np.ndarray = sw) -> np.ndarray:
            return ((predict(full(x)) - y) * sw).ravel()

        sol = optimize.least_squares(residuals, x, method="trf", x_scale="jac")
        x = sol.x
        resid = predict(full(x)) - y
        weights = 1.0 / np.maximum(np.mean(resid**2, axis=0), 1e-18)
    jac = sol.jac.reshape(len(y), 6, -1)  # of the last pass's weighted residuals
    scores = np.einsum("nrp,nr->np", jac, resid * sw[None, :])
    hinv = np.linalg.inv(jac.reshape(-1, jac.shape[2]).T @ jac.reshape(-1, jac.shape[2]))
    cov_free = hinv @ _newey_west(scores, hac_lags) @ hinv
    cov = np.zeros((N_PARAMS, N_PARAMS))
    cov[np.ix_(free, free)] = cov_free
    return full(x), cov, resid
