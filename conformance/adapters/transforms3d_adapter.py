"""transforms3d: ``frames`` through ``quaternions``, ``euler`` and ``affines``.

transforms3d's quaternions are (w, x, y, z): the adapter reorders to the protocol's
(x, y, z, w) both ways. Roll-pitch-yaw is ``euler2mat(roll, pitch, yaw, "sxyz")``
(static, i.e. extrinsic, x-y-z: ROS's convention). Poses are the 4x4 affines of
``affines.compose(t, R, ones)``, composed by matrix product and inverted with
``numpy.linalg.inv`` (transforms3d has no compose or invert of its own), split by
``affines.decompose``. One variant: no parameter changes the answers.
"""

from __future__ import annotations

import numpy as np
from transforms3d import affines, euler, quaternions

from agvloc.conformance.adapters._frames import Array, FramesAdapter, Pose

__all__ = ["Transforms3dFrames"]


def _affine(R: Array, t: Array) -> Array:
    return np.asarray(affines.compose(t, R, np.ones(3)))


def _split(A: Array) -> Pose:
    t, R, _, _ = affines.decompose(A)
    return np.asarray(R), np.asarray(t)


class Transforms3dFrames(FramesAdapter):
    """``frames`` through transforms3d (wxyz quaternions converted)."""

    name = "transforms3d"
    library = "transforms3d"

    def _q2m(self, q: Array) -> Array:
        return np.asarray(quaternions.quat2mat([q[3], q[0], q[1], q[2]]))

    def _m2q(self, R: Array) -> Array:
        w, x, y, z = quaternions.mat2quat(R)
        return np.array([x, y, z, w])

    def _rpy2m(self, rpy: Array) -> Array:
        return np.asarray(euler.euler2mat(rpy[0], rpy[1], rpy[2], "sxyz"))

    def _m2rpy(self, R: Array) -> Array:
        return np.asarray(euler.mat2euler(R, "sxyz"))

    def _compose(self, R_b_c: Array, t_b_c: Array, R_a_b: Array, t_a_b: Array) -> Pose:
        return _split(_affine(R_b_c, t_b_c) @ _affine(R_a_b, t_a_b))

    def _invert(self, R_a_b: Array, t_a_b: Array) -> Pose:
        return _split(np.asarray(np.linalg.inv(_affine(R_a_b, t_a_b)), dtype=np.float64))

    def _apply(self, R_a_b: Array, t_a_b: Array, points_a: Array) -> Array:
        homogeneous = np.column_stack([points_a, np.ones(len(points_a))])
        return (homogeneous @ _affine(R_a_b, t_a_b).T)[:, :3]
