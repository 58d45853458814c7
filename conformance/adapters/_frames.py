"""The ``frames`` operations on a library's primitives (one base for every frames library).

A frames library supplies seven primitives (quaternion <-> matrix, roll-pitch-yaw <->
matrix, compose, invert, apply); the chain operations of thesis 4.4-4.10 are the
library's compose and invert applied in the order of the protocol's summaries. The
chapter-8 gates (``gated_vehicle_pose``) are a thesis rule, not a library call:
delegated. Quaternions reach a primitive as (x, y, z, w); each module converts to
its library's order.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from agvloc.conformance.adapters._base import LibraryAdapter

Array = NDArray[np.float64]
Pose = tuple[Array, Array]


def f64(value: Any) -> Array:
    return np.asarray(value, dtype=np.float64)


class FramesAdapter(LibraryAdapter):
    capabilities = frozenset({"frames"})
    delegated = frozenset({"gated_vehicle_pose"})

    # ---- the library's primitives (R, t as float arrays; q as x, y, z, w)
    def _q2m(self, q: Array) -> Array:
        raise NotImplementedError

    def _m2q(self, R: Array) -> Array:
        raise NotImplementedError

    def _rpy2m(self, rpy: Array) -> Array:
        raise NotImplementedError

    def _m2rpy(self, R: Array) -> Array:
        raise NotImplementedError

    def _compose(self, R_b_c: Array, t_b_c: Array, R_a_b: Array, t_a_b: Array) -> Pose:
        """a -> c: first a -> b, then b -> c."""
        raise NotImplementedError

    def _invert(self, R_a_b: Array, t_a_b: Array) -> Pose:
        raise NotImplementedError

    def _apply(self, R_a_b: Array, t_a_b: Array, points_a: Array) -> Array:
        raise NotImplementedError

    # ---- the operations
    def quaternion_to_matrix(self, q: Any) -> dict:
        return {"R": self._q2m(f64(q))}

    def matrix_to_quaternion(self, R: Any) -> dict:
        return {"q": self._m2q(f64(R))}

    def rpy_to_matrix(self, rpy: Any) -> dict:
        return {"R": self._rpy2m(f64(rpy))}

    def matrix_to_rpy(self, R: Any) -> dict:
        return {"rpy": self._m2rpy(f64(R))}

    def compose(self, R_b_c: Any, t_b_c: Any, R_a_b: Any, t_a_b: Any) -> dict:
        r, t = self._compose(f64(R_b_c), f64(t_b_c), f64(R_a_b), f64(t_a_b))
        return {"R_a_c": r, "t_a_c": t}

    def invert(self, R_a_b: Any, t_a_b: Any) -> dict:
        r, t = self._invert(f64(R_a_b), f64(t_a_b))
        return {"R_b_a": r, "t_b_a": t}

    def apply_transform(self, R_a_b: Any, t_a_b: Any, points_a: Any) -> dict:
        pts = f64(points_a).reshape(-1, 3)
        return {"points_b": self._apply(f64(R_a_b), f64(t_a_b), pts)}

    def vehicle_in_camera(self, R_c_v: Any, t_c_v: Any) -> dict:
        r, t = self._invert(f64(R_c_v), f64(t_c_v))
        return {"R_v_c": r, "t_v_c": t}

    def _vehicle_in_marker(self, R_t_c: Array, t_t_c: Array, R_v_c: Array, t_v_c: Array) -> Pose:
        R_c_t, t_c_t = self._invert(R_t_c, t_t_c)
        return self._compose(R_c_t, t_c_t, R_v_c, t_v_c)  # v -> c -> t

    def vehicle_in_marker(self, R_t_c: Any, t_t_c: Any, R_v_c: Any, t_v_c: Any) -> dict:
        r, t = self._vehicle_in_marker(f64(R_t_c), f64(t_t_c), f64(R_v_c), f64(t_v_c))
        return {"R_v_t": r, "t_v_t": t}

    def vehicle_in_world(self, R_t_w: Any, t_t_w: Any, R_v_t: Any, t_v_t: Any) -> dict:
        r, t = self._compose(f64(R_t_w), f64(t_t_w), f64(R_v_t), f64(t_v_t))  # v -> t -> w
        return {"R_v_w": r, "t_v_w": t}

    def vehicle_pose_from_marker(
        self, R_t_c: Any, t_t_c: Any, R_c_v: Any, t_c_v: Any, R_t_w: Any, t_t_w: Any
    ) -> dict:
        R_v_c, t_v_c = self._invert(f64(R_c_v), f64(t_c_v))
        R_v_t, t_v_t = self._vehicle_in_marker(f64(R_t_c), f64(t_t_c), R_v_c, t_v_c)
        r, t = self._compose(f64(R_t_w), f64(t_t_w), R_v_t, t_v_t)
        return {"R_v_w": r, "t_v_w": t}
