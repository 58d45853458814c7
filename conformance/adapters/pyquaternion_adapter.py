"""pyquaternion: ``frames`` through ``Quaternion``.

pyquaternion's quaternions are (w, x, y, z): reordered both ways. It has no
roll-pitch-yaw constructor: ``rpy_to_matrix`` is the product of its axis-angle
quaternions ``q(z, yaw) q(y, pitch) q(x, roll)`` (ROS's extrinsic x-y-z). Its
``yaw_pitch_roll`` is named "intrinsic z-y'-x''" but, as the same docstring's formula
says, gives ``R = Rx(roll) Ry(pitch) Rz(yaw)`` (extrinsic z-y-x; pyquaternion issue
#72): not ROS's ``Rz Ry Rx``. Since ``R^T = Rx(-roll) Ry(-pitch) Rz(-yaw)`` for ROS's
angles, ``matrix_to_rpy`` reads ``yaw_pitch_roll`` of the *inverse* quaternion and
negates it: ``(a, b, c) -> (roll, pitch, yaw) = (-c, -b, -a)``. Poses are (quaternion, t):
compose ``q_b_c * q_a_b`` with ``t = q_b_c.rotate(t_a_b) + t_b_c``, invert with
``inverse``, apply with ``rotate``.

One variant, its defaults: ``Quaternion(matrix=R)``'s orthogonality check as shipped
(atol 1e-8) accepts every valid matrix of the suite, so its ``atol`` keyword is not
needed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pyquaternion import Quaternion

from agvloc.conformance.adapters._frames import Array, FramesAdapter, Pose

__all__ = ["PyquaternionFrames"]


class PyquaternionFrames(FramesAdapter):
    """``frames`` through pyquaternion.Quaternion, its defaults."""

    name = "pyquaternion"
    library = "pyquaternion"

    def _q(self, R: Array) -> Quaternion:
        return Quaternion(matrix=R)

    def _q2m(self, q: Array) -> Array:
        return np.asarray(Quaternion(q[3], q[0], q[1], q[2]).rotation_matrix)

    def _m2q(self, R: Array) -> Array:
        q = self._q(R)
        return np.array([q.x, q.y, q.z, q.w])

    def _rpy2m(self, rpy: Array) -> Array:
        q = (
            Quaternion(axis=[0.0, 0.0, 1.0], angle=rpy[2])
            * Quaternion(axis=[0.0, 1.0, 0.0], angle=rpy[1])
            * Quaternion(axis=[1.0, 0.0, 0.0], angle=rpy[0])
        )
        return np.asarray(q.rotation_matrix)

    def _m2rpy(self, R: Array) -> Array:
        a, b, c = self._q(R).inverse.yaw_pitch_roll  # R^T = Rx(c) Ry(b) Rz(a)
        return np.array([-c, -b, -a])

    def _compose(self, R_b_c: Array, t_b_c: Array, R_a_b: Array, t_a_b: Array) -> Pose:
        q_b_c, q_a_b = self._q(R_b_c), self._q(R_a_b)
        return (
            np.asarray((q_b_c * q_a_b).rotation_matrix),
            np.asarray(q_b_c.rotate(t_a_b)) + t_b_c,
        )

    def _invert(self, R_a_b: Array, t_a_b: Array) -> Pose:
        inv = self._q(R_a_b).inverse
        return np.asarray(inv.rotation_matrix), -np.asarray(inv.rotate(t_a_b))

    def _apply(self, R_a_b: Array, t_a_b: Array, points_a: Array) -> Array:
        q = self._q(R_a_b)
        out: list[Any] = [np.asarray(q.rotate(p)) + t_a_b for p in points_a]
        return np.asarray(out, dtype=np.float64).reshape(-1, 3)
