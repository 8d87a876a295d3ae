"""The model's rotor wrench over a whole log, with per-actuator gains and servo zero offsets.

The parameters :func:`replay.identify.identify` fits: ``motor_gain[i]`` scales rotor i's
thrust and drag torque (3)-(4) (its column of (23) relative to the model's), ``servo_gain[j]``
scales servo j's angle per microsecond (2), and ``servo_zero[j]`` is the PWM offset from the
model's centre at which servo j puts its rotor at zero tilt. Forces and moments come from the
model's own kernels (:func:`analysis.model.rotors.add_rotor_wrench`), so the fit sees the
same geometry as the simulator at any tilt (the tilt's cosine in the roll moment matters:
d T (1 - cos) at a 5 deg tilt is a tenth of a rad/s^2 on the ALIV3).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.model.actuators import rotor_thrust, rotor_torque
from analysis.model.rotors import add_rotor_wrench
from analysis.model.state import P_ARM, P_INERTIA_INV, P_KS, P_MASS, P_SERVO_CENTRE


@njit(cache=True)
def body_accelerations(motors: np.ndarray, servos: np.ndarray, motor_gain: np.ndarray,
                       servo_gain: np.ndarray, servo_zero: np.ndarray, params: np.ndarray
                       ) -> np.ndarray:
    """(N, 6): [I^-1 M, F / m] of the rotors for lagged motor PWMs (N, 4) and lagged servo
    PWMs (N, 4, seed order s_phi2, s_phi4, s_theta2, s_theta4), body FRD."""
    n = motors.shape[0]
    out = np.empty((n, 6))
    wrench = np.empty(6)
    inv = params[P_INERTIA_INV:P_INERTIA_INV + 9].reshape(3, 3)
    for k in range(n):
        wrench[:] = 0.0
        for i in range(4):
            thrust = motor_gain[i] * rotor_thrust(motors[k, i], params)
            tilt_phi = tilt_theta = 0.0
            if i == 1 or i == 3:  # rotors 2 and 4 tilt: servos (phi, theta) 0, 2 and 1, 3
                a, b = (0, 2) if i == 1 else (1, 3)
                tilt_phi = servo_gain[a] * params[P_KS] * (
                    servos[k, a] - params[P_SERVO_CENTRE] - servo_zero[a])
                tilt_theta = servo_gain[b] * params[P_KS] * (
                    servos[k, b] - params[P_SERVO_CENTRE] - servo_zero[b])
            add_rotor_wrench(i, thrust, rotor_torque(thrust, params), tilt_phi, tilt_theta,
                             params[P_ARM], wrench)
        for r in range(3):
            out[k, r] = (inv[r, 0] * wrench[3] + inv[r, 1] * wrench[4]
                         + inv[r, 2] * wrench[5])
            out[k, 3 + r] = wrench[r] / params[P_MASS]
    return out
