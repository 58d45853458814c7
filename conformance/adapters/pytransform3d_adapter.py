"""pytransform3d: ``frames`` through ``rotations``, ``transformations`` and
``TransformManager`` (the frame chains of thesis 4.4-4.10).

pytransform3d's quaternions are (w, x, y, z): reordered both ways. Roll-pitch-yaw is
``matrix_from_euler(rpy, 0, 1, 2, extrinsic=True)`` / ``euler_from_matrix(R, 0, 1,
2, extrinsic=True)`` (extrinsic x-y-z: ROS's convention). ``A2B`` maps points of A
to B, the protocol's ``R_a_b, t_a_b``; ``concat(A2B, B2C)`` is A2C. The chains
(``vehicle_in_marker``, ``vehicle_in_world``, ``vehicle_pose_from_marker``) are
graphs in a ``TransformManager`` asked for ``get_transform(vehicle, target)``.

One variant, its defaults: pytransform3d's checks as shipped (``strict_check=True``,
a matrix that is not a rotation to 1e-6 raises) accept every valid matrix of the
suite, so ``strict_check=False`` is not needed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytransform3d.rotations as pr
import pytransform3d.transformations as pt
from pytransform3d.transform_manager import TransformManager

from agvloc.conformance.adapters._frames import Array, FramesAdapter, Pose, f64

__all__ = ["Pytransform3dFrames"]


class Pytransform3dFrames(FramesAdapter):
    """``frames`` through pytransform3d with strict checks (its default)."""

    name = "pytransform3d"
    library = "pytransform3d"
    strict = True

    def _A2B(self, R: Array, t: Array) -> Array:
        return np.asarray(pt.transform_from(R, t, strict_check=self.strict))

    def _split(self, A2B: Array) -> Pose:
        return A2B[:3, :3].copy(), A2B[:3, 3].copy()

    def _q2m(self, q: Array) -> Array:
        return np.asarray(pr.matrix_from_quaternion([q[3], q[0], q[1], q[2]]))

    def _m2q(self, R: Array) -> Array:
        w, x, y, z = pr.quaternion_from_matrix(R, strict_check=self.strict)
        return np.array([x, y, z, w])

    def _rpy2m(self, rpy: Array) -> Array:
        return np.asarray(pr.matrix_from_euler(rpy, 0, 1, 2, extrinsic=True))

    def _m2rpy(self, R: Array) -> Array:
        return np.asarray(
            pr.euler_from_matrix(R, 0, 1, 2, extrinsic=True, strict_check=self.strict)
        )

    def _compose(self, R_b_c: Array, t_b_c: Array, R_a_b: Array, t_a_b: Array) -> Pose:
        return self._split(
            pt.concat(self._A2B(R_a_b, t_a_b), self._A2B(R_b_c, t_b_c), strict_check=self.strict)
        )

    def _invert(self, R_a_b: Array, t_a_b: Array) -> Pose:
        return self._split(pt.invert_transform(self._A2B(R_a_b, t_a_b), strict_check=self.strict))

    def _apply(self, R_a_b: Array, t_a_b: Array, points_a: Array) -> Array:
        out = pt.transform(
            self._A2B(R_a_b, t_a_b), pt.vectors_to_points(points_a), strict_check=self.strict
        )
        return np.asarray(out)[:, :3]

    def _chain(self, edges: list[tuple[str, str, Any, Any]], target: str) -> Pose:
        tm = TransformManager(strict_check=self.strict)
        for a, b, R, t in edges:
            tm.add_transform(a, b, self._A2B(f64(R), f64(t)))
        return self._split(tm.get_transform("vehicle", target))

    def vehicle_in_marker(self, R_t_c: Any, t_t_c: Any, R_v_c: Any, t_v_c: Any) -> dict:
        r, t = self._chain(
            [("marker", "camera", R_t_c, t_t_c), ("vehicle", "camera", R_v_c, t_v_c)], "marker"
        )
        return {"R_v_t": r, "t_v_t": t}

    def vehicle_in_world(self, R_t_w: Any, t_t_w: Any, R_v_t: Any, t_v_t: Any) -> dict:
        r, t = self._chain(
            [("marker", "world", R_t_w, t_t_w), ("vehicle", "marker", R_v_t, t_v_t)], "world"
        )
        return {"R_v_w": r, "t_v_w": t}

    def vehicle_pose_from_marker(
        self, R_t_c: Any, t_t_c: Any, R_c_v: Any, t_c_v: Any, R_t_w: Any, t_t_w: Any
    ) -> dict:
        r, t = self._chain(
            [
                ("marker", "camera", R_t_c, t_t_c),
                ("camera", "vehicle", R_c_v, t_c_v),
                ("marker", "world", R_t_w, t_t_w),
            ],
            "world",
        )
        return {"R_v_w": r, "t_v_w": t}
