"""pyquaternion 0.9.9: ``Quaternion.yaw_pitch_roll`` at pitch +-90 degrees.

Calls pyquaternion (and numpy) only. In pyquaternion's own documented convention
(``R = Rx(roll) Ry(pitch) Rz(yaw)``, the formula of its docstring), the angles it
returns for a rotation at pitch +-90 degrees must rebuild that rotation (yaw and roll
are then not unique, their combination is). They do not:

1. the atan2 formulas for yaw and roll have 0/0 arguments at gimbal lock and return
   angles that miss the rotation by ~0.13 (largest matrix entry);
2. ``arcsin`` is not clipped: 2 (w y + x z) exceeding 1 by rounding gives pitch NaN.

Exit status 1 while either happens (the defect), 0 once fixed.
Run: ``python docs/ecosystem/reproducers/pyquaternion_gimbal_lock.py``
"""

from __future__ import annotations

import sys

import numpy as np
from pyquaternion import Quaternion


def rebuild(yaw: float, pitch: float, roll: float) -> Quaternion:
    # pyquaternion's documented R = Rx(roll) Ry(pitch) Rz(yaw)
    return (
        Quaternion(axis=[1, 0, 0], angle=roll)
        * Quaternion(axis=[0, 1, 0], angle=pitch)
        * Quaternion(axis=[0, 0, 1], angle=yaw)
    )


failed = False
q = rebuild(yaw=0.0, pitch=np.pi / 2, roll=0.3)
angles = q.yaw_pitch_roll
error = np.abs(rebuild(*angles).rotation_matrix - q.rotation_matrix).max()
print(f"roll 0.3, pitch +90 deg: yaw_pitch_roll = {angles}, rebuilt rotation off by {error:.3f}")
failed |= not error < 1e-9

# The inverse of ROS's rpy (0, -pi/2, 1) as printed to 16 digits: pitch +90 deg in
# pyquaternion's convention.
R = np.array(
    [
        [3.308397447266758e-17, -0.8414709848078965, -0.5403023058681398],
        [5.152523740601808e-17, 0.5403023058681398, -0.8414709848078965],
        [1.0, 0.0, 6.123233995736766e-17],
    ]
)
angles = Quaternion(matrix=R).inverse.yaw_pitch_roll
print(f"a rotation at gimbal lock: yaw_pitch_roll = {angles}")
failed |= not np.all(np.isfinite(angles))

print("DEFECT: yaw_pitch_roll is wrong at gimbal lock" if failed else "fixed")
sys.exit(1 if failed else 0)
