"""The state of the 15-state EKF (thesis eq 6.10) and the constants of its sensors.

Layout, with the named slices of this module::

    index  0  1  2 | 3    4     5   | 6  7  8  | 9      10      11    | 12 13 14
           x  y  z | roll pitch yaw | vx vy vz | vroll  vpitch  vyaw  | ax ay az
           POSITION| ORIENTATION    | LINEAR_VELOCITY | ANGULAR_VELOCITY | LINEAR_ACCELERATION

Conventions:

- **Frames** (REP-103): position and orientation are in the world frame (x forward/east,
  y left/north, z up); velocities, angular rates and accelerations in the body frame
  (x forward, y left, z up).
- **Units** (SI): m, rad, m/s, rad/s, m/s^2.
- **Angles**: roll, pitch, yaw in this order, with the body-to-world rotation
  ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (:func:`agvloc.reference.frames.rpy_to_matrix`; scipy
  ``Rotation.from_euler("xyz", [roll, pitch, yaw])``), each wrapped to (-pi, pi]
  (:func:`agvloc.reference.frames.wrap_angle`) in the state and in the innovation.

The defaults are robot_localization's (the node the thesis ran): its process noise, its
initial covariance, its variance floor and its ``two_d_mode``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ANGLE_INDICES",
    "ANGULAR_VELOCITY",
    "DEFAULT_INITIAL_COVARIANCE",
    "LINEAR_ACCELERATION",
    "LINEAR_VELOCITY",
    "MEASUREMENT_INDICES",
    "MINIMUM_MEASUREMENT_VARIANCE",
    "ORIENTATION",
    "PITCH_SINGULARITY_TOLERANCE",
    "POSITION",
    "ROBOT_LOCALIZATION_PROCESS_NOISE",
    "STATE_NAMES",
    "STATE_SIZE",
    "TWO_D_INDICES",
    "TWO_D_VARIANCE",
    "QConvention",
]

FloatArray = NDArray[np.float64]

#: Length of the state vector of eq 6.10.
STATE_SIZE = 15
#: Position ``x, y, z`` in the world frame [m] (eq 6.10, items 1).
POSITION = slice(0, 3)
#: Orientation ``roll, pitch, yaw`` w.r.t. the world frame [rad] (eq 6.10, items 2).
ORIENTATION = slice(3, 6)
#: Linear velocity ``vx, vy, vz`` in the body frame [m/s] (eq 6.10, items 3).
LINEAR_VELOCITY = slice(6, 9)
#: Angular velocity ``vroll, vpitch, vyaw`` in the body frame [rad/s] (eq 6.10, items 4).
ANGULAR_VELOCITY = slice(9, 12)
#: Linear acceleration ``ax, ay, az`` in the body frame [m/s^2] (eq 6.10, items 5).
LINEAR_ACCELERATION = slice(12, 15)
#: Indices of the angle entries, wrapped to (-pi, pi] in the state and the innovation.
ANGLE_INDICES: tuple[int, ...] = (3, 4, 5)
#: Names of the state entries in order (robot_localization spells them the same way).
STATE_NAMES: tuple[str, ...] = (
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
    "vx",
    "vy",
    "vz",
    "vroll",
    "vpitch",
    "vyaw",
    "ax",
    "ay",
    "az",
)

#: The entries each sensor of the thesis measures (ch. 6.4.2 and ch. 8): marker poses give
#: position and orientation, Wi-Fi trilateration position only, the IMU angular velocity
#: and (gravity removed) linear acceleration. ``h`` is a selection, so ``H`` is constant.
MEASUREMENT_INDICES: dict[str, tuple[int, ...]] = {
    "marker_pose": (0, 1, 2, 3, 4, 5),
    "wifi_position": (0, 1, 2),
    "imu": (9, 10, 11, 12, 13, 14),
}

#: robot_localization's default process noise (a rate: multiply by dt), the diagonal of
#: ``process_noise_covariance`` in its ``ekf_template.yaml``.
ROBOT_LOCALIZATION_PROCESS_NOISE: FloatArray = np.diag(
    [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04, 0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
)
#: robot_localization's default initial estimate covariance, ``1e-9 I``.
DEFAULT_INITIAL_COVARIANCE: FloatArray = 1e-9 * np.eye(STATE_SIZE)
#: robot_localization raises measurement variances below this to it (``filter_base.cpp``).
MINIMUM_MEASUREMENT_VARIANCE = 1e-9
#: Entries robot_localization's ``two_d_mode`` fuses as zero: z, roll, pitch, vz, vroll,
#: vpitch, az (the thesis's chapter 8 evaluates only x, y and yaw).
TWO_D_INDICES: tuple[int, ...] = (2, 3, 4, 8, 9, 10, 14)
#: Variance of the ``two_d_mode`` pseudo-measurement, as robot_localization uses.
TWO_D_VARIANCE = 1e-6
#: |cos(pitch)| below which the Euler-rate matrix is treated as singular (gimbal lock).
PITCH_SINGULARITY_TOLERANCE = 1e-9

#: How ``Q`` enters the prediction (eq 6.6): ``"per_step"`` adds ``Q`` (the thesis),
#: ``"rate"`` adds ``dt * Q`` (robot_localization).
QConvention = Literal["per_step", "rate"]
