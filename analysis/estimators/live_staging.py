"""The ground station's sensor events staged for the live batches: one kernel call a block.

The ground station's estimate (:mod:`groundstation.ground_estimate`) takes three kinds of
event per vehicle, in arrival order: an IMU sample (HIGHRES_IMU or HIL_SENSOR), a
SCALED_PRESSURE reading and a LOCAL_POSITION_NED velocity. Each IMU sample becomes one staged
row (:mod:`.live_batch`'s columns) that the live estimators step in a batch; the pressure and
velocity events only change what the next IMU rows hold. Done in Python this staging was about
4 us an IMU sample, as much as the two estimators' kernels; a poll's backlog, decoded into
numpy columns by the station, is staged here by :func:`stage_events` in one call.

What a sample's row holds, and why:

* a sample with a NaN or infinite accelerometer, gyroscope or time value is skipped (counted):
  the filters' predict and update would carry the NaN for ever;
* the magnetometer: the latest finite reading whose ``fields_updated`` bits say it is new
  (marked new in the row only then: the full EKF fuses (19) on new readings only);
* the barometer: SCALED_PRESSURE while it is current (one came within :data:`BARO_STALE_S`
  of ground time), each new one marked new once, at the next IMU sample; else HIGHRES_IMU's
  ``abs_pressure`` when its bit says it is new; before any reading the standard atmosphere,
  not marked new (the altitude KF (33)-(34) fuses nothing);
* the linear acceleration for the aided filters (the full EKF's (17) with ``a`` kept): the
  causal least-squares slope dv/dt of the velocities of the last ``window`` seconds, while
  the newest is fresh (``stale``) and there are at least ``min_samples`` of them.

The velocity window keeps, beside its velocities (a ring of at most :data:`WINDOW_CAPACITY`),
the sums of the slope dv/dt = S_tv / S_tt (S_tt = sum t^2 - (sum t)^2 / n, S_tv = sum t v -
sum t sum v / n), updated as velocities come and go: a velocity in or out adds or takes its own
terms, where a fit would go through the whole window about 60 times a second. The times in the
sums are taken from a reference time, moved to the oldest velocity (the sums built again) once
that is ``rebase`` past it, and to the first velocity into an empty window: the terms stay of
the window's size, and the slope keeps its digits on a boot time of hours.

All the staging state lives in two small float arrays (:func:`new_state`), updated in place,
so that the one-event path (a message at a time) and a block share it: the state
(:data:`STATE_SIZE` floats: the latched magnetometer and pressure, the counters, the window's
sums) and the window's velocities (rows of t, v_north, v_east, v_down).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from analysis.model.simulated_airframe import IMU_UPDATED, MAG_UPDATED, PRESSURE_UPDATED

from . import live_batch as row

# --- an event: its kind, and the columns of its values (float64, EVENT_COLUMNS wide) -------
#: the kinds of event (an int8 each)
IMU, PRESSURE, VELOCITY = 0, 1, 2
#: an IMU event's values: HIGHRES_IMU's fields as the message has them (abs_pressure in hPa)
XACC, YACC, ZACC, XGYRO, YGYRO, ZGYRO, XMAG, YMAG, ZMAG = range(9)
ABS_PRESSURE, TEMPERATURE, FIELDS_UPDATED = 9, 10, 11
#: a PRESSURE event's value: the pressure (Pa); a VELOCITY event's: v_north, v_east, v_down
PRESSURE_PA = 0
VN, VE, VD = 0, 1, 2
EVENT_COLUMNS = 12

#: HIGHRES_IMU / HIL_SENSOR fields_updated: abs_pressure is new
ABS_PRESSURE_BIT = 1 << 9
#: A stream of SCALED_PRESSURE is "current" when one came within this time (s).
BARO_STALE_S = 2.0
#: The standard atmosphere's pressure (Pa): what the filters are given before any reading.
NO_PRESSURE_PA = 101325.0
#: The most velocities the window holds (the oldest leaves first).
WINDOW_CAPACITY = 256

# --- the state: one float64 array ----------------------------------------------------------
#: the latest magnetometer reading (3), the latest pressure (Pa, NaN: none), the ground time of
#: the last SCALED_PRESSURE (s), 1.0 while that reading waits for an IMU sample
_MAG, _PRESSURE, _BARO_T, _NEW_BARO = 0, 3, 4, 5
#: the window's slope (3: what linear_accel found), 1.0 when there is one, 1.0 when it is that
#: of the window as it is
SLOPE, _HAS_SLOPE, _FITTED = 6, 9, 10
#: counters: IMU samples taken since the start, those with a linear acceleration, the samples
#: skipped (NaN; kept over a restart); the samples staged and not stepped, the time of the first
SAMPLES, AIDED_SAMPLES, SKIPPED, PENDING, PENDING_T0 = 11, 12, 13, 14, 15
#: the window: its oldest velocity's row, its count, the sums' reference time, the sums
_HEAD, _COUNT, _T_REF, _ST, _STT, _SV, _STV = 16, 17, 18, 19, 20, 21, 24
STATE_SIZE = 27

# --- the settings: one float64 array --------------------------------------------------------
#: the window (s; NaN: no aiding), its fewest velocities, the newest's oldest age (s), the
#: rebase (s), the batch's span (s), 1.0 when an estimator is aided, 1.0 to stop after each
#: IMU sample (an estimator steps each sample)
_WINDOW_S, _MIN_SAMPLES, _STALE_S, _REBASE_S, _BATCH_S, _AIDED, _EACH = range(7)
SETTINGS_SIZE = 7

# --- why stage_events stopped ----------------------------------------------------------------
#: an IMU sample was staged (row PENDING - 1) and the settings ask to stop after each
STAGED_ONE = 1
#: the batch spans batch_s or the staging array is full: step it before staging more
STEP_BATCH = 2


def new_state() -> tuple[np.ndarray, np.ndarray]:
    """A vehicle's staging state and its velocity window, as at a start (:func:`restart`)."""
    state = np.zeros(STATE_SIZE)
    window = np.zeros((WINDOW_CAPACITY, 4))
    restart(state)
    return state, window


def restart(state: np.ndarray) -> None:
    """The state as at a (re)boot: no readings, no velocities, nothing staged; the count of
    skipped samples kept."""
    skipped = state[SKIPPED]
    state[:] = 0.0
    state[_PRESSURE] = math.nan
    state[_BARO_T] = -math.inf
    state[SKIPPED] = skipped


def settings(window_s: float | None, min_samples: int, stale_s: float, batch_s: float,
             aided: bool, each: bool) -> np.ndarray:
    """The staging's settings (GroundEstimateConfig's); the rebase is 3 windows, at least 1 s."""
    out = np.zeros(SETTINGS_SIZE)
    out[_WINDOW_S] = math.nan if window_s is None else window_s
    out[_MIN_SAMPLES] = min_samples
    out[_STALE_S] = stale_s
    out[_REBASE_S] = max(1.0, 3.0 * (window_s or 0.0))
    out[_BATCH_S] = batch_s
    out[_AIDED] = float(aided)
    out[_EACH] = float(each)
    return out


# --- the velocity window ----------------------------------------------------------------------
@njit(cache=True)
def _window_add(state: np.ndarray, window: np.ndarray, j: int, sign: float) -> None:
    """Velocity j's terms into the sums (sign 1) or out of them (-1: the same terms negated,
    exactly)."""
    t = window[j, 0] - state[_T_REF]
    w = sign * t
    state[_ST] += w
    state[_STT] += w * t
    for c in range(3):
        v = window[j, 1 + c]
        state[_SV + c] += sign * v
        state[_STV + c] += w * v


@njit(cache=True)
def _window_rebuild(state: np.ndarray, window: np.ndarray) -> None:
    """The sums built again, from the oldest velocity's time."""
    head, n = int(state[_HEAD]), int(state[_COUNT])
    state[_T_REF] = window[head, 0] if n else 0.0
    state[_ST:_STV + 3] = 0.0
    for k in range(n):
        _window_add(state, window, (head + k) % window.shape[0], 1.0)


@njit(cache=True)
def window_append(state: np.ndarray, window: np.ndarray, t: float, vn: float, ve: float,
                  vd: float, rebase_s: float) -> None:
    """A velocity newer than the window's (the oldest leaves a full window)."""
    capacity = window.shape[0]
    head, n = int(state[_HEAD]), int(state[_COUNT])
    if n == capacity:
        _window_add(state, window, head, -1.0)
        head = (head + 1) % capacity
        n -= 1
    j = (head + n) % capacity
    window[j, 0], window[j, 1], window[j, 2], window[j, 3] = t, vn, ve, vd
    n += 1
    state[_HEAD], state[_COUNT] = head, n
    if n == 1 or window[head, 0] - state[_T_REF] > rebase_s:
        _window_rebuild(state, window)
    else:
        _window_add(state, window, j, 1.0)


@njit(cache=True)
def window_drop_older(state: np.ndarray, window: np.ndarray, start: float,
                      rebase_s: float) -> None:
    """The velocities before ``start`` leave the window."""
    capacity = window.shape[0]
    head, n = int(state[_HEAD]), int(state[_COUNT])
    while n and window[head, 0] < start:
        _window_add(state, window, head, -1.0)
        head = (head + 1) % capacity
        n -= 1
    state[_HEAD], state[_COUNT] = head, n
    if n and window[head, 0] - state[_T_REF] > rebase_s:
        _window_rebuild(state, window)


@njit(cache=True)
def window_slope(state: np.ndarray, out: np.ndarray) -> bool:
    """dv/dt (NED m/s^2) of the window into ``out`` (3,); False when its times do not spread
    (or it is empty)."""
    n = state[_COUNT]
    if n == 0:
        return False
    mean_t = state[_ST] / n
    sxx = state[_STT] - state[_ST] * mean_t
    if sxx <= 1e-12:
        return False
    for c in range(3):
        out[c] = (state[_STV + c] - mean_t * state[_SV + c]) / sxx
    return True


@njit(cache=True)
def linear_accel(state: np.ndarray, window: np.ndarray, t_boot: float,
                  settings: np.ndarray) -> bool:
    """Is there a linear acceleration (state's slope) at ``t_boot``, from the velocities just
    before it? The window's velocities older than the window leave it."""
    window_s = settings[_WINDOW_S]
    n = int(state[_COUNT])
    if math.isnan(window_s) or n == 0:
        return False
    newest = (int(state[_HEAD]) + n - 1) % window.shape[0]
    if t_boot - window[newest, 0] > settings[_STALE_S]:
        return False
    if window[int(state[_HEAD]), 0] < t_boot - window_s:
        window_drop_older(state, window, t_boot - window_s, settings[_REBASE_S])
        state[_FITTED] = 0.0
    if state[_COUNT] < settings[_MIN_SAMPLES]:
        return False
    if state[_FITTED] == 0.0:  # the window changed (~60 times a second)
        state[_HAS_SLOPE] = 1.0 if window_slope(state, state[SLOPE:SLOPE + 3]) else 0.0
        state[_FITTED] = 1.0
    return state[_HAS_SLOPE] != 0.0


# --- the events -------------------------------------------------------------------------------
@njit(cache=True)
def _velocity(state: np.ndarray, window: np.ndarray, t_boot: float, v: np.ndarray,
              settings: np.ndarray) -> None:
    """A LOCAL_POSITION_NED velocity: into the window when finite and newer than its newest (an
    older or repeated one adds nothing to a causal slope)."""
    if math.isnan(settings[_WINDOW_S]) or not math.isfinite(t_boot + v[VN] + v[VE] + v[VD]):
        return
    n = int(state[_COUNT])
    if n and t_boot <= window[(int(state[_HEAD]) + n - 1) % window.shape[0], 0]:
        return
    window_append(state, window, t_boot, v[VN], v[VE], v[VD], settings[_REBASE_S])
    state[_FITTED] = 0.0


@njit(cache=True)
def _pressure(state: np.ndarray, t_ground: float, pressure_pa: float) -> None:
    """A SCALED_PRESSURE reading (Pa): the barometer while current, used at the next sample."""
    if math.isfinite(pressure_pa) and pressure_pa > 0:
        state[_PRESSURE] = pressure_pa
        state[_BARO_T] = t_ground
        state[_NEW_BARO] = 1.0


@njit(cache=True)
def _imu(state: np.ndarray, window: np.ndarray, t_ground: float, t_boot: float,
         v: np.ndarray, staged: np.ndarray, settings: np.ndarray) -> int:
    """An IMU sample into the next staged row (module docstring); why to stop (0: go on)."""
    ax, ay, az, gx, gy, gz = v[XACC], v[YACC], v[ZACC], v[XGYRO], v[YGYRO], v[ZGYRO]
    # one sum is NaN or infinite when any term is (or when values are absurd: skip too)
    if not math.isfinite(ax + ay + az + gx + gy + gz + t_boot):
        state[SKIPPED] += 1.0
        return 0
    f = v[FIELDS_UPDATED]
    fields = int(f) if math.isfinite(f) else 0
    if fields == 0:
        fields = 0xFFFF  # an old sender that never sets the bits
    updated = IMU_UPDATED
    if fields & MAG_UPDATED and math.isfinite(v[XMAG] + v[YMAG] + v[ZMAG]):
        state[_MAG], state[_MAG + 1], state[_MAG + 2] = v[XMAG], v[YMAG], v[ZMAG]
        updated |= MAG_UPDATED
    if t_ground - state[_BARO_T] < BARO_STALE_S:
        if state[_NEW_BARO] != 0.0:
            updated |= PRESSURE_UPDATED
            state[_NEW_BARO] = 0.0
    elif fields & ABS_PRESSURE_BIT:
        p = v[ABS_PRESSURE] * 100.0
        if math.isfinite(p) and p > 0:
            state[_PRESSURE] = p
            updated |= PRESSURE_UPDATED
    pressure = state[_PRESSURE]
    if not math.isfinite(pressure):
        updated &= ~PRESSURE_UPDATED
        pressure = NO_PRESSURE_PA
    state[SAMPLES] += 1.0
    aided = settings[_AIDED] != 0.0 and linear_accel(state, window, t_boot, settings)
    k = int(state[PENDING])
    s = staged[k]
    s[row.T] = t_boot
    s[row.ACCEL], s[row.ACCEL + 1], s[row.ACCEL + 2] = ax, ay, az
    s[row.GYRO], s[row.GYRO + 1], s[row.GYRO + 2] = gx, gy, gz
    s[row.MAG:row.MAG + 3] = state[_MAG:_MAG + 3]
    s[row.PRESSURE] = pressure
    s[row.TEMPERATURE] = v[TEMPERATURE]
    s[row.UPDATED] = updated
    if aided:
        state[AIDED_SAMPLES] += 1.0
        s[row.AIDED] = 1.0
        s[row.A_LIN:row.A_LIN + 3] = state[SLOPE:SLOPE + 3]
    else:
        s[row.AIDED] = 0.0
        s[row.A_LIN:row.A_LIN + 3] = 0.0
    s[row.T_GROUND] = t_ground
    if k == 0:
        state[PENDING_T0] = t_boot
    state[PENDING] = k + 1
    stop = STAGED_ONE if settings[_EACH] != 0.0 else 0
    if t_boot - state[PENDING_T0] >= settings[_BATCH_S] or k + 1 == staged.shape[0]:
        stop |= STEP_BATCH
    return stop


@njit(cache=True)
def stage_events(kinds: np.ndarray, t_ground: np.ndarray, t_boot: np.ndarray,
                 values: np.ndarray, start: int, staged: np.ndarray, state: np.ndarray,
                 window: np.ndarray, settings: np.ndarray) -> tuple[int, int]:
    """Take events ``start``, ``start + 1``, ... in order into the state and the staged rows,
    until the end or until the caller must act: the batch to step (STEP_BATCH: it spans the
    batch's time or fills ``staged``), or a sample staged with ``settings`` asking to stop
    after each (STAGED_ONE). An event of another kind is passed over. Returns (the next event
    to take, why it stopped: 0 at the end)."""
    for i in range(start, kinds.shape[0]):
        kind = kinds[i]
        if kind == IMU:
            stop = _imu(state, window, t_ground[i], t_boot[i], values[i], staged, settings)
            if stop:
                return i + 1, stop
        elif kind == PRESSURE:
            _pressure(state, t_ground[i], values[i, PRESSURE_PA])
        elif kind == VELOCITY:
            _velocity(state, window, t_boot[i], values[i], settings)
    return kinds.shape[0], 0
