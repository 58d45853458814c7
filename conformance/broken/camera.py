"""Broken ``camera`` implementations (thesis ch. 3)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.reference import camera


def _camera_points(points: Any, R: Any, T: Any) -> np.ndarray:
    """x = R X + T (eq 3.8), done right: these broken classes break what comes after."""
    x = np.asarray(points, float)
    if R is not None:
        x = x @ np.asarray(R, float).T + np.asarray(T, float)
    return x


class PrintedEq37WithoutDepthDivision(BrokenReference):
    """Eq 3.7 read literally: [y1, y2, 1] = K Pi0 G X, no division by lambda = x3."""

    claims = ("camera",)

    def project_points(
        self, points: Any, K: Any, R: Any = None, T: Any = None, distortion: Any = None
    ) -> dict:
        x = _camera_points(points, R, T)
        homogeneous = x @ np.asarray(K, float).T
        return {"pixels": homogeneous[:, :2], "depth": x[:, 2]}


class PrintedEq34SkewAsSy(BrokenReference):
    """Eq 3.4 as printed: S_y in row 1, column 2 of K_s, where the skew belongs."""

    claims = ("camera",)

    def intrinsic_matrix(
        self, f: Any, s_x: Any, s_y: Any, s_theta: Any, o_x: Any, o_y: Any
    ) -> dict:
        return {"K": camera.intrinsic_matrix(f, s_x, s_y, s_y, o_x, o_y)}


class ProjectsPointsBehindTheCamera(BrokenReference):
    """Divides by depth but never checks its sign: garbage pixels for points behind."""

    claims = ("camera",)

    def project_points(
        self, points: Any, K: Any, R: Any = None, T: Any = None, distortion: Any = None
    ) -> dict:
        x = _camera_points(points, R, T)
        uv = (x / x[:, 2:]) @ np.asarray(K, float).T
        return {"pixels": uv[:, :2], "depth": x[:, 2]}


class SwappedTangentialCoefficients(BrokenReference):
    """Reads (k1, k2, p2, p1, k3): a plain mix-up of the tangential terms."""

    claims = ("camera",)

    @staticmethod
    def _swap(d: Any) -> Any:
        return None if d is None else [d[0], d[1], d[3], d[2], d[4]]

    def distort_pixels(self, pixels: Any, K: Any, distortion: Any) -> dict:
        return self.reference(
            "distort_pixels", pixels=pixels, K=K, distortion=self._swap(distortion)
        )

    def undistort_pixels(self, pixels: Any, K: Any, distortion: Any) -> dict:
        return self.reference(
            "undistort_pixels", pixels=pixels, K=K, distortion=self._swap(distortion)
        )


class PrincipalPointAlwaysImageCentre(BrokenReference):
    """Ignores the convention switch: cx = w/2, the edge-based centre of neither convention."""

    claims = ("camera",)

    def intrinsics_from_fov(self, width: Any, height: Any, hfov: Any, principal_point: Any) -> dict:
        K = np.array(
            self.reference(
                "intrinsics_from_fov",
                width=width,
                height=height,
                hfov=hfov,
                principal_point=principal_point,
            )["K"]
        )
        K[0, 2], K[1, 2] = width / 2, height / 2
        return {"K": K}


BROKEN = [
    Broken(
        "agvloc.conformance.broken.camera:PrintedEq37WithoutDepthDivision",
        "camera",
        ("3.6-3.8", "3.6-3.7"),
        "eq 3.7 without the division by depth",
    ),
    Broken(
        "agvloc.conformance.broken.camera:PrintedEq34SkewAsSy",
        "camera",
        ("3.4",),
        "eq 3.4 with S_y where the skew S_theta belongs",
    ),
    Broken(
        "agvloc.conformance.broken.camera:ProjectsPointsBehindTheCamera",
        "camera",
        ("3.6-3.8",),
        "pixels returned for points behind the camera",
    ),
    Broken(
        "agvloc.conformance.broken.camera:SwappedTangentialCoefficients",
        "camera",
        ("plumb_bob",),
        "p1 and p2 swapped",
    ),
    Broken(
        "agvloc.conformance.broken.camera:PrincipalPointAlwaysImageCentre",
        "camera",
        ("3.4",),
        "principal point at w/2 whatever the convention",
    ),
]
