"""Broken ``frames`` implementations (thesis 4.1.3 and Listing B.1)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.reference import frames


def _m(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float)


class _Chain(BrokenReference):
    """A chain whose full form is built from this class's own (broken) steps."""

    claims = ("frames",)

    def vehicle_pose_from_marker(
        self, R_t_c: Any, t_t_c: Any, R_c_v: Any, t_c_v: Any, R_t_w: Any, t_t_w: Any
    ) -> dict:
        vc = self.vehicle_in_camera(R_c_v, t_c_v)
        vt = self.vehicle_in_marker(R_t_c, t_t_c, vc["R_v_c"], vc["t_v_c"])
        return self.vehicle_in_world(R_t_w, t_t_w, vt["R_v_t"], vt["t_v_t"])

    def vehicle_in_camera(self, R_c_v: Any, t_c_v: Any) -> dict:
        return self.reference("vehicle_in_camera", R_c_v=R_c_v, t_c_v=t_c_v)

    def vehicle_in_marker(self, R_t_c: Any, t_t_c: Any, R_v_c: Any, t_v_c: Any) -> dict:
        return self.reference(
            "vehicle_in_marker", R_t_c=R_t_c, t_t_c=t_t_c, R_v_c=R_v_c, t_v_c=t_v_c
        )

    def vehicle_in_world(self, R_t_w: Any, t_t_w: Any, R_v_t: Any, t_v_t: Any) -> dict:
        return self.reference(
            "vehicle_in_world", R_t_w=R_t_w, t_t_w=t_t_w, R_v_t=R_v_t, t_v_t=t_v_t
        )


class PrintedEq44WithoutMinus(_Chain):
    """Eq 4.4 as printed: T_v^c = (R_c^v)^T T_c^v, with no minus sign."""

    def vehicle_in_camera(self, R_c_v: Any, t_c_v: Any) -> dict:
        return {"R_v_c": _m(R_c_v).T, "t_v_c": _m(R_c_v).T @ _m(t_c_v)}


class PrintedEq47Sum(_Chain):
    """Eqs 4.6-4.7 as printed: T_v^t = (R_t^c)^T (T_t^c + T_v^c)."""

    def vehicle_in_marker(self, R_t_c: Any, t_t_c: Any, R_v_c: Any, t_v_c: Any) -> dict:
        r = _m(R_t_c).T
        return {"R_v_t": r @ _m(R_v_c), "t_v_t": r @ (_m(t_t_c) + _m(t_v_c))}


class PrintedEq48Order(_Chain):
    """Eq 4.8 as printed: R_v^t = (R_c^v)^T (R_t^c)^T, the product in the wrong order."""

    def vehicle_in_marker(self, R_t_c: Any, t_t_c: Any, R_v_c: Any, t_v_c: Any) -> dict:
        good = self.reference(
            "vehicle_in_marker", R_t_c=R_t_c, t_t_c=t_t_c, R_v_c=R_v_c, t_v_c=t_v_c
        )
        return {"R_v_t": _m(R_v_c) @ _m(R_t_c).T, "t_v_t": good["t_v_t"]}


class ListingB1QuaternionMatrix(BrokenReference):
    """Listing B.1's quaternion_matrix_function: element [2, 1] = 2(yz - xw)."""

    claims = ("frames",)

    def quaternion_to_matrix(self, q: Any) -> dict:
        q = _m(q)
        return {"R": frames.listing_b1_quaternion_matrix(q / np.linalg.norm(q))}


class ListingB1QuaternionFromMatrix(BrokenReference):
    """Listing B.1's quaternion_from_matrix: w = sqrt(1 + trace) / 2, then divides by 4w."""

    claims = ("frames",)

    def matrix_to_quaternion(self, R: Any) -> dict:
        q = _m(R)
        with np.errstate(all="ignore"):
            w = math.sqrt(max(1 + q[0, 0] + q[1, 1] + q[2, 2], 0.0)) * 0.5
            x = (q[2, 1] - q[1, 2]) / (4 * w) if w else math.nan
            y = (q[0, 2] - q[2, 0]) / (4 * w) if w else math.nan
            z = (q[1, 0] - q[0, 1]) / (4 * w) if w else math.nan
        return {"q": [x, y, z, w]}


class TransposedRotationInCompose(BrokenReference):
    """A plain mistake: composes with the transpose of the outer rotation."""

    claims = ("frames",)

    def compose(self, R_b_c: Any, t_b_c: Any, R_a_b: Any, t_a_b: Any) -> dict:
        r, t = frames.compose(_m(R_b_c).T, _m(t_b_c), _m(R_a_b), _m(t_a_b))
        return {"R_a_c": r, "t_a_c": t}


class WxyzQuaternions(BrokenReference):
    """A plain mistake: quaternions read and written as (w, x, y, z)."""

    claims = ("frames",)

    def quaternion_to_matrix(self, q: Any) -> dict:
        w, x, y, z = _m(q)
        return {"R": frames.quaternion_to_matrix(np.array([x, y, z, w]))}

    def matrix_to_quaternion(self, R: Any) -> dict:
        x, y, z, w = frames.matrix_to_quaternion(_m(R))
        return {"q": [w, x, y, z]}


BROKEN = [
    Broken(
        "agvloc.conformance.broken.frames:PrintedEq44WithoutMinus",
        "frames",
        ("4.4-4.5", "4.4-4.10"),
        "eq 4.4 without the minus sign",
    ),
    Broken(
        "agvloc.conformance.broken.frames:PrintedEq47Sum",
        "frames",
        ("4.6-4.8", "4.6-4.7"),
        "eqs 4.6-4.7 adding the translations",
    ),
    Broken(
        "agvloc.conformance.broken.frames:PrintedEq48Order",
        "frames",
        ("4.6-4.8", "4.8"),
        "eq 4.8 multiplying in the wrong order",
    ),
    Broken(
        "agvloc.conformance.broken.frames:ListingB1QuaternionMatrix",
        "frames",
        ("Listing B.1",),
        "Listing B.1's quaternion matrix sign bug",
    ),
    Broken(
        "agvloc.conformance.broken.frames:ListingB1QuaternionFromMatrix",
        "frames",
        ("Listing B.1",),
        "Listing B.1's quaternion from matrix, failing near 180 deg",
    ),
    Broken(
        "agvloc.conformance.broken.frames:TransposedRotationInCompose",
        "frames",
        ("4.1.3",),
        "transposed rotation in composition",
    ),
    Broken(
        "agvloc.conformance.broken.frames:WxyzQuaternions",
        "frames",
        ("Listing B.1",),
        "(w, x, y, z) quaternions",
    ),
    Broken(
        "listing_b1_program.py",
        "frames",
        ("Listing B.1",),
        "a separate program with Listing B.1's quaternion functions",
        program=True,
    ),
]
