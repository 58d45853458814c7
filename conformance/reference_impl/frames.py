"""Reference adapter for the ``frames`` capability (thesis 4.1.3, Listing B.1).

The protocol's frame operations take single rotations and translations (3x3,
3), not batches: batches are a feature of the Python API, not of the contract.
"""

from __future__ import annotations

from typing import Any

from agvloc.reference import frames
from agvloc.reference.validation import as_array

CAPABILITY = "frames"


def _mat3(value: Any, name: str) -> Any:
    return as_array(value, name, (3, 3), finite=False)


def _vec(value: Any, name: str, n: int = 3) -> Any:
    return as_array(value, name, (n,), finite=False)


def quaternion_to_matrix(q: Any) -> dict:
    return {"R": frames.quaternion_to_matrix(_vec(q, "q", 4))}


def matrix_to_quaternion(R: Any) -> dict:
    return {"q": frames.matrix_to_quaternion(_mat3(R, "R"))}


def rpy_to_matrix(rpy: Any) -> dict:
    return {"R": frames.rpy_to_matrix(_vec(rpy, "rpy"))}


def matrix_to_rpy(R: Any) -> dict:
    return {"rpy": frames.matrix_to_rpy(_mat3(R, "R"))}


def compose(R_b_c: Any, t_b_c: Any, R_a_b: Any, t_a_b: Any) -> dict:
    r, t = frames.compose(
        _mat3(R_b_c, "R_b_c"), _vec(t_b_c, "t_b_c"), _mat3(R_a_b, "R_a_b"), _vec(t_a_b, "t_a_b")
    )
    return {"R_a_c": r, "t_a_c": t}


def invert(R_a_b: Any, t_a_b: Any) -> dict:
    r, t = frames.invert(_mat3(R_a_b, "R_a_b"), _vec(t_a_b, "t_a_b"))
    return {"R_b_a": r, "t_b_a": t}


def apply_transform(R_a_b: Any, t_a_b: Any, points_a: Any) -> dict:
    points = as_array(points_a, "points_a", (None, 3), finite=False)
    return {"points_b": frames.apply(_mat3(R_a_b, "R_a_b"), _vec(t_a_b, "t_a_b"), points)}


def vehicle_in_camera(R_c_v: Any, t_c_v: Any) -> dict:
    r, t = frames.vehicle_in_camera(_mat3(R_c_v, "R_c_v"), _vec(t_c_v, "t_c_v"))
    return {"R_v_c": r, "t_v_c": t}


def vehicle_in_marker(R_t_c: Any, t_t_c: Any, R_v_c: Any, t_v_c: Any) -> dict:
    r, t = frames.vehicle_in_marker(
        _mat3(R_t_c, "R_t_c"), _vec(t_t_c, "t_t_c"), _mat3(R_v_c, "R_v_c"), _vec(t_v_c, "t_v_c")
    )
    return {"R_v_t": r, "t_v_t": t}


def vehicle_in_world(R_t_w: Any, t_t_w: Any, R_v_t: Any, t_v_t: Any) -> dict:
    r, t = frames.vehicle_in_world(
        _mat3(R_t_w, "R_t_w"), _vec(t_t_w, "t_t_w"), _mat3(R_v_t, "R_v_t"), _vec(t_v_t, "t_v_t")
    )
    return {"R_v_w": r, "t_v_w": t}


def vehicle_pose_from_marker(
    R_t_c: Any, t_t_c: Any, R_c_v: Any, t_c_v: Any, R_t_w: Any, t_t_w: Any
) -> dict:
    r, t = frames.vehicle_pose_from_marker(
        _mat3(R_t_c, "R_t_c"),
        _vec(t_t_c, "t_t_c"),
        _mat3(R_c_v, "R_c_v"),
        _vec(t_c_v, "t_c_v"),
        _mat3(R_t_w, "R_t_w"),
        _vec(t_t_w, "t_t_w"),
    )
    return {"R_v_w": r, "t_v_w": t}


def gated_vehicle_pose(
    R_t_c: Any,
    t_t_c: Any,
    R_c_v: Any,
    t_c_v: Any,
    R_t_w: Any,
    t_t_w: Any,
    max_planar_angle: Any,
    max_distance: Any,
) -> dict:
    observation = frames.MarkerObservation(
        marker_id=0, camera="camera", R_t_c=_mat3(R_t_c, "R_t_c"), t_t_c=_vec(t_t_c, "t_t_c")
    )
    estimate = frames.estimate_vehicle_pose(
        observation,
        {"camera": (_mat3(R_c_v, "R_c_v"), _vec(t_c_v, "t_c_v"))},
        {0: (_mat3(R_t_w, "R_t_w"), _vec(t_t_w, "t_t_w"))},
        max_planar_angle=max_planar_angle,
        max_distance=max_distance,
    )
    if isinstance(estimate, frames.VehiclePoseEstimate):
        return {
            "accepted": True,
            "gate": None,
            "planar_angle": estimate.planar_angle,
            "distance": estimate.distance,
            "R_v_w": estimate.R_v_w,
            "t_v_w": estimate.t_v_w,
        }
    return {
        "accepted": False,
        "gate": estimate.gate,
        "planar_angle": estimate.planar_angle,
        "distance": estimate.distance,
        "R_v_w": None,
        "t_v_w": None,
    }
