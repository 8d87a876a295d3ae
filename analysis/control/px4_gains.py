"""PX4's rate and attitude gains for an airframe, worked out from its inertia and actuator lags.

PX4's multicopter rate controller (``src/lib/rate_control/rate_control.cpp``) sends
``torque = K (P e + I integral(e) - D d(omega)/dt)`` per axis, in PX4's normalised torque,
with ``e`` the rate error and the derivative taken on the measured rate through the D-term
filter (``IMU_DGYRO_CUTOFF``, 30 Hz); the rate itself comes through the gyro filter
(``IMU_GYRO_CUTOFF``, 40 Hz). The attitude controller (``mc_att_control``) asks for
``rate = P_att (attitude error)``.

What one unit of normalised torque does on the ALIV3 comes from the model
(:func:`analysis.control.px4_allocation.rate_response`, PX4's mix on the linearised plant):
``b`` rad/s^2 per unit. Each axis is then the plant ``b e^(-s T) / (s (tau s + 1))``, with tau
the lag of the actuators that move it (the motors for roll and pitch, the theta servos for
yaw: the seed gives neither; ``Airframe`` names ours as assumptions) and T the delay of one
controller period held over one step (1.5 periods of PX4 SITL's 250 Hz loop).

The design, per axis:

1. D's zero on the actuator pole: ``D = P tau``.
2. I's zero a tenth of the crossover below it: ``I = P w_c / 10`` (a fifth wound the
   yaw rate up while MC_YAWRATE_MAX held its setpoint: 244 deg/s against 200, in PX4 SITL).
3. The crossover w_c is the highest one, up to the actuator's own corner 1/tau (no loop is
   asked to be faster than what moves it), whose loop keeps a 60 deg phase margin and 10 dB
   of gain margin as modelled, and 45 deg and 6 dB were the actuator twice as slow (the lags
   are assumptions); P puts the crossover there (|L(j w_c)| = 1).
4. The attitude loop a quarter of the rate loop's crossover: ``P_att = w_c / 4``.

Gains are then held to PX4's parameter ranges (``MC_ROLLRATE_P`` <= 0.5 and so on); a gain
held there is named in :attr:`RateAxisDesign.limited`, and the margins reported are those of
the gains as written.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.control.px4_allocation import rate_response
from analysis.model.airframe import ALIV3, Airframe

GYRO_CUTOFF_HZ = 40.0  # IMU_GYRO_CUTOFF's default
D_TERM_CUTOFF_HZ = 30.0  # IMU_DGYRO_CUTOFF's default
CONTROL_PERIOD_S = 0.004  # PX4 SITL's inner loop at the simulator's 250 Hz IMU
DELAY_S = 1.5 * CONTROL_PERIOD_S
INTEGRAL_RATIO = 10.0
ATTITUDE_RATIO = 4.0
PHASE_MARGIN_DEG = 60.0
GAIN_MARGIN_DB = 10.0
#: the margins still asked for were the actuators twice as slow as modelled
ROBUST_PHASE_MARGIN_DEG = 45.0
ROBUST_GAIN_MARGIN_DB = 6.0
ROBUST_LAG_FACTOR = 2.0

_FREQUENCIES = np.logspace(-1.0, 3.8, 5000)  # rad/s

#: PX4's ranges for the parameters written (module.yaml of mc_rate_control / mc_att_control)
PARAMETER_MAXIMA: dict[str, float] = {
    "MC_ROLLRATE_P": 0.5, "MC_ROLLRATE_D": 0.01, "MC_PITCHRATE_P": 0.6,
    "MC_YAWRATE_P": 0.6, "MC_ROLL_P": 12.0, "MC_PITCH_P": 12.0, "MC_YAW_P": 5.0,
}
AXES = ("roll", "pitch", "yaw")
_PREFIX = {"roll": ("MC_ROLLRATE", "MC_ROLL_P"), "pitch": ("MC_PITCHRATE", "MC_PITCH_P"),
           "yaw": ("MC_YAWRATE", "MC_YAW_P")}


@dataclass(frozen=True)
class RatePlant:
    """One axis as the rate controller sees it."""

    #: rad/s^2 per unit of PX4's normalised torque
    gain_rad_s2: float
    #: the actuators' first-order lag, s
    lag_s: float
    delay_s: float = DELAY_S


@dataclass(frozen=True)
class RateAxisDesign:
    axis: str
    plant: RatePlant
    p: float
    i: float
    d: float
    attitude_p: float
    crossover_rad_s: float
    phase_margin_deg: float
    gain_margin_db: float
    #: the margins were the actuator twice as slow
    robust_phase_margin_deg: float
    robust_gain_margin_db: float
    #: parameters held at PX4's maximum
    limited: tuple[str, ...] = field(default=())

    def parameters(self) -> dict[str, float]:
        rate, attitude = _PREFIX[self.axis]
        return {f"{rate}_P": self.p, f"{rate}_I": self.i, f"{rate}_D": self.d,
                attitude: self.attitude_p}

    def as_dict(self) -> dict:
        return {"axis": self.axis, "plant_gain_rad_s2": self.plant.gain_rad_s2,
                "actuator_lag_s": self.plant.lag_s, "delay_s": self.plant.delay_s,
                "parameters": self.parameters(), "crossover_rad_s": self.crossover_rad_s,
                "phase_margin_deg": self.phase_margin_deg, "gain_margin_db": self.gain_margin_db,
                "robust_phase_margin_deg": self.robust_phase_margin_deg,
                "robust_gain_margin_db": self.robust_gain_margin_db,
                "limited": list(self.limited)}


# --- the loop -----------------------------------------------------------------------------
def _butterworth2(w: np.ndarray, cutoff_hz: float) -> np.ndarray:
    wc = 2.0 * np.pi * cutoff_hz
    s = 1j * w
    return wc * wc / (s * s + np.sqrt(2.0) * wc * s + wc * wc)


def open_loop(w: np.ndarray, plant: RatePlant, p: float, i: float, d: float) -> np.ndarray:
    """L(jw): gyro filter, PX4's PID (D on the filtered derivative) and the plant."""
    s = 1j * w
    controller = p + i / s + d * s * _butterworth2(w, D_TERM_CUTOFF_HZ)
    g = plant.gain_rad_s2 * np.exp(-s * plant.delay_s) / (s * (plant.lag_s * s + 1.0))
    return controller * _butterworth2(w, GYRO_CUTOFF_HZ) * g


def margins(plant: RatePlant, p: float, i: float, d: float) -> tuple[float, float, float]:
    """(crossover rad/s, phase margin deg, gain margin dB) of the loop."""
    loop = open_loop(_FREQUENCIES, plant, p, i, d)
    magnitude = np.abs(loop)
    phase = np.unwrap(np.angle(loop))
    # the unwrapped phase starts in (-pi, pi]; a PI times an integrator starts near -pi, and
    # np.angle may put that at +pi: bring the start into (-3 pi / 2, -pi / 2]
    phase -= 2.0 * np.pi * np.ceil((phase[0] + np.pi / 2.0) / (2.0 * np.pi))
    above = np.flatnonzero(magnitude >= 1.0)
    if above.size == 0:
        return 0.0, 180.0, float("inf")
    k = above[-1]
    crossover = float(_FREQUENCIES[k])
    phase_margin = float(180.0 + np.degrees(phase[k]))
    after = np.flatnonzero((phase <= -np.pi) & (crossover < _FREQUENCIES))
    gain_margin = float(-20.0 * np.log10(magnitude[after[0]])) if after.size else float("inf")
    return crossover, phase_margin, gain_margin


def _gains_at(plant: RatePlant, crossover: float) -> tuple[float, float, float]:
    unit = open_loop(np.array([crossover]), plant, 1.0, crossover / INTEGRAL_RATIO,
                     plant.lag_s)[0]
    p = 1.0 / abs(unit)
    return p, p * crossover / INTEGRAL_RATIO, p * plant.lag_s


def _acceptable(plant: RatePlant, p: float, i: float, d: float) -> bool:
    _, pm, gm = margins(plant, p, i, d)
    slow = RatePlant(plant.gain_rad_s2, plant.lag_s * ROBUST_LAG_FACTOR, plant.delay_s)
    _, pm_slow, gm_slow = margins(slow, p, i, d)
    return (pm >= PHASE_MARGIN_DEG and gm >= GAIN_MARGIN_DB
            and pm_slow >= ROBUST_PHASE_MARGIN_DEG and gm_slow >= ROBUST_GAIN_MARGIN_DB)


def design_axis(axis: str, plant: RatePlant) -> RateAxisDesign:
    """Steps 1-4 of the module's design for one axis."""
    if plant.gain_rad_s2 <= 0:
        raise ValueError(f"{axis}: PX4's {axis} torque does not turn the model "
                         f"({plant.gain_rad_s2:.3g} rad/s^2 per unit)")
    # the margins fall as the crossover rises: the highest acceptable one by bisection
    low, high = 1.0, 1.0 / plant.lag_s
    if not _acceptable(plant, *_gains_at(plant, low)):
        raise ValueError(f"{axis}: no crossover keeps the margins (plant gain "
                         f"{plant.gain_rad_s2:.3g} rad/s^2, lag {plant.lag_s:.3g} s)")
    if _acceptable(plant, *_gains_at(plant, high)):
        low = high
    while high - low > 0.01:
        middle = 0.5 * (low + high)
        if _acceptable(plant, *_gains_at(plant, middle)):
            low = middle
        else:
            high = middle
    crossover = low
    p, i, d = _gains_at(plant, crossover)
    attitude_p = crossover / ATTITUDE_RATIO
    rate, attitude = _PREFIX[axis]
    limited = []
    held = {}
    for name, value in ((f"{rate}_P", p), (f"{rate}_D", d), (attitude, attitude_p)):
        top = PARAMETER_MAXIMA.get(name)
        if top is not None and value > top:
            limited.append(name)
            value = top
        held[name] = value
    p, d, attitude_p = held[f"{rate}_P"], held[f"{rate}_D"], held[attitude]
    w, pm, gm = margins(plant, p, i, d)
    slow = RatePlant(plant.gain_rad_s2, plant.lag_s * ROBUST_LAG_FACTOR, plant.delay_s)
    _, pm_slow, gm_slow = margins(slow, p, i, d)
    return RateAxisDesign(axis, plant, p, i, d, attitude_p, w, pm, gm, pm_slow, gm_slow,
                          tuple(limited))


def rate_plants(airframe: Airframe = ALIV3) -> dict[str, RatePlant]:
    """Each axis's plant: the model's response to PX4's torque and the lag that carries it."""
    gains = np.diag(rate_response(airframe))
    lags = (airframe.motor_time_constant_s, airframe.motor_time_constant_s,
            airframe.servo_time_constant_s)
    return {axis: RatePlant(float(g), lag) for axis, g, lag in zip(AXES, gains, lags,
                                                                   strict=True)}


def design_px4_gains(airframe: Airframe = ALIV3) -> dict[str, RateAxisDesign]:
    """The three axes' rate and attitude gains for ``airframe`` on PX4."""
    return {axis: design_axis(axis, plant) for axis, plant in rate_plants(airframe).items()}
