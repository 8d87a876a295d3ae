"""Index layout of the flat float64 arrays that the numba kernels share.

numba compiles module-level integers as constants, so these names cost nothing inside a
kernel and keep the kernels readable (``state[PHI]`` rather than ``state[6]``).
"""

from __future__ import annotations

# --- Rigid-body state, in the seed's order (21): [p q r | u v w | phi theta psi | x y z] ---
P_RATE, Q_RATE, R_RATE = 0, 1, 2  # body rates, rad/s
U_VEL, V_VEL, W_VEL = 3, 4, 5  # body velocities, m/s
PHI, THETA, PSI = 6, 7, 8  # Euler angles ZYX, rad
X_POS, Y_POS, Z_POS = 9, 10, 11  # NED position, m
N_RIGID = 12

#: Plant state = rigid body + actuator states: the lagged motor PWM (us) of the four
#: motors (1) and the four servo angles (rad) of (2), in the input order of (21).
MOTOR0 = 12
SERVO0 = 16
N_STATE = 20

STATE_NAMES: tuple[str, ...] = (
    "p", "q", "r", "u", "v", "w", "phi", "theta", "psi", "x", "y", "z",
)

# --- Packed airframe parameters (see Airframe.as_array) -----------------------------------
P_MASS = 0
P_INERTIA = 1  # 9 entries, row-major
P_INERTIA_INV = 10  # 9 entries, row-major
P_ARM = 19
P_KT = 20  # K_T K^2, N/us^2
P_KQ_KT = 21  # K_Q / K_T, m
P_KS = 22  # servo gain, rad/us
P_SERVO_CENTRE = 23
P_TAU_MOTOR = 24
P_TAU_SERVO = 25
P_PWM_MIN = 26  # 8 entries
P_PWM_MAX = 34  # 8 entries
P_GRAVITY = 42
P_IMU_POS = 43  # 3 entries: r of (17), the IMU from the centre of gravity, body FRD, m
P_DRAG = 46  # 3 entries: linear drag per body axis x, y, z, N per m/s (Airframe.drag_n_s_per_m)
N_PARAMS = 49
