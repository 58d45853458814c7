"""Reference adapter for the ``camera`` capability (thesis ch. 3)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.reference import camera
from agvloc.reference.errors import LocalizationError
from agvloc.reference.validation import as_array

CAPABILITY = "camera"


def _batch(value: Any, name: str, dim: int) -> np.ndarray:
    """The protocol passes points as (N, dim) arrays, never a bare point."""
    return as_array(value, name, (None, dim), finite=False)


def intrinsic_matrix(f: Any, s_x: Any, s_y: Any, s_theta: Any, o_x: Any, o_y: Any) -> dict:
    return {"K": camera.intrinsic_matrix(f, s_x, s_y, s_theta, o_x, o_y)}


def intrinsics_from_fov(width: Any, height: Any, hfov: Any, principal_point: Any) -> dict:
    return {"K": camera.intrinsics_from_fov(width, height, hfov, principal_point).matrix}


def camera_matrix(K: Any, R: Any, T: Any) -> dict:
    return {"P": camera.camera_matrix(K, R, T)}


def project_points(
    points: Any, K: Any, R: Any = None, T: Any = None, distortion: Any = None
) -> dict:
    points = _batch(points, "points", 3)
    pixels = camera.project_points(points, K, R, T, distortion)
    depth = camera.point_depth(points, _rotation(R), _translation(T))
    return {"pixels": pixels, "depth": depth}


def _rotation(R: Any) -> Any:
    return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] if R is None else R


def _translation(T: Any) -> Any:
    return [0.0, 0.0, 0.0] if T is None else T


def pinhole_project(points_camera: Any, f: Any) -> dict:
    return {"image_points": camera.pinhole_project(_batch(points_camera, "points_camera", 3), f)}


def frontal_project(points_camera: Any, f: Any) -> dict:
    return {"image_points": camera.frontal_project(_batch(points_camera, "points_camera", 3), f)}


def back_project(pixels: Any, K: Any, distortion: Any = None) -> dict:
    return {"rays": camera.back_project(_batch(pixels, "pixels", 2), K, distortion)}


def back_project_to_depth(pixels: Any, depth: Any, K: Any, distortion: Any = None) -> dict:
    return {
        "points": camera.back_project_to_depth(_batch(pixels, "pixels", 2), depth, K, distortion)
    }


def _protocol_names(exc: LocalizationError) -> LocalizationError:
    """agvloc.reference.camera calls the coefficients ``coeffs``; the protocol, ``distortion``."""
    if exc.argument == "coeffs":
        return type(exc)("distortion", exc.problem)
    return exc


def distort_pixels(pixels: Any, K: Any, distortion: Any) -> dict:
    try:
        return {"pixels": camera.distort_pixels(_batch(pixels, "pixels", 2), K, distortion)}
    except LocalizationError as exc:
        raise _protocol_names(exc) from exc


def undistort_pixels(pixels: Any, K: Any, distortion: Any) -> dict:
    try:
        return {"pixels": camera.undistort_pixels(_batch(pixels, "pixels", 2), K, distortion)}
    except LocalizationError as exc:
        raise _protocol_names(exc) from exc
