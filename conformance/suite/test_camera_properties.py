"""Properties of the ``camera`` capability (thesis ch. 3), checked against OpenCV.

Each property draws inputs with :mod:`agvloc.conformance.strategies`, calls the
implementation under test, and compares with an independent computation
(OpenCV's ``projectPoints`` / ``undistortPointsIter``, or plain geometry).
"""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agvloc.conformance import strategies as sl
from agvloc.conformance.invoke import call_ok, invoke
from agvloc.conformance.marks import expect, property_case

CAP = "camera"


def _cv_project(points_w, K, R, T, dist):
    # scipy's rotation vector, not cv2.Rodrigues(R): OpenCV's matrix-to-vector
    # conversion loses ~1e-4 near 180 degrees; its vector-to-matrix one is exact.
    rvec = Rotation.from_matrix(R).as_rotvec()
    pix, _ = cv2.projectPoints(
        points_w.reshape(-1, 1, 3), rvec, T.reshape(3, 1), K, np.zeros(5) if dist is None else dist
    )
    return pix.reshape(-1, 2)


@property_case(CAP, "3.6-3.8", "projection_matches_opencv")
@given(
    K=sl.intrinsics(),
    pose=sl.poses(10.0),
    cam_points=sl.points_in_view(),
    dist=st.none() | sl.distortions(),
)
def test_projection_matches_opencv(impl, K, pose, cam_points, dist):
    R, T = pose
    points_w = (cam_points - T) @ R  # X = R^T (x - T), so that R X + T = x
    got = call_ok(
        impl, "project_points", {"points": points_w, "K": K, "R": R, "T": T, "distortion": dist}
    )
    want = _cv_project(points_w, K, R, T, dist)
    err = np.max(np.abs(np.asarray(got["pixels"]) - want))
    expect(
        err <= 1e-6 * max(1.0, float(np.max(np.abs(want)))),
        "3.6-3.8",
        f"pixels differ from cv2.projectPoints by {err:.3g} px",
    )
    expect(
        np.allclose(got["depth"], cam_points[:, 2], rtol=1e-9, atol=1e-9),
        "3.8",
        f"depth {got['depth']} is not x3 = {cam_points[:, 2]}",
    )


@property_case(CAP, "3.6-3.7", "scale_invariance")
@given(K=sl.intrinsics(skew=True), cam_points=sl.points_in_view(n=1), scale=st.floats(0.05, 20.0))
def test_projection_scale_invariance(impl, K, cam_points, scale):
    """lambda [u v 1] = K x: the pixel of x and of s x are the same (division by depth)."""
    a = call_ok(impl, "project_points", {"points": cam_points, "K": K})["pixels"]
    b = call_ok(impl, "project_points", {"points": cam_points * scale, "K": K})["pixels"]
    expect(
        np.allclose(a, b, rtol=1e-9, atol=1e-7),
        "3.6-3.7",
        f"pixel of x {a} differs from pixel of {scale:g} x {b}: no division by depth?",
    )


@property_case(CAP, "3.3", "back_projection_round_trip")
@given(
    K=sl.intrinsics(skew=True),
    cam_points=sl.points_in_view(half_angle=0.5),
    dist=st.none() | sl.distortions(),
)
def test_back_projection_round_trip(impl, K, cam_points, dist):
    pix = call_ok(impl, "project_points", {"points": cam_points, "K": K, "distortion": dist})[
        "pixels"
    ]
    back = call_ok(
        impl,
        "back_project_to_depth",
        {"pixels": pix, "depth": cam_points[:, 2], "K": K, "distortion": dist},
    )["points"]
    err = np.max(np.abs(np.asarray(back) - cam_points))
    expect(
        err <= 1e-6 * max(1.0, float(np.max(cam_points[:, 2]))),
        "3.3",
        f"back-projection at the true depth misses the point by {err:.3g} m",
    )
    rays = np.asarray(
        call_ok(impl, "back_project", {"pixels": pix, "K": K, "distortion": dist})["rays"]
    )
    expect(
        np.allclose(rays[:, 2], 1.0)
        and np.allclose(rays[:, :2], cam_points[:, :2] / cam_points[:, 2:], atol=1e-7),
        "3.3",
        "back_project must return rays (x/z, y/z, 1)",
    )


@property_case(CAP, "plumb_bob", "undistort_matches_opencv")
@given(
    K=sl.intrinsics(),
    dist=sl.distortions(),
    xy=st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)), min_size=1, max_size=6),
)
def test_undistort_matches_opencv(impl, K, dist, xy):
    ideal = np.array(xy) @ np.diag([K[0, 0], K[1, 1]]) + K[:2, 2]
    distorted = np.asarray(
        call_ok(impl, "distort_pixels", {"pixels": ideal, "K": K, "distortion": dist})["pixels"]
    )
    cv_distorted = _cv_project(
        np.c_[np.array(xy), np.ones(len(xy))], K, np.eye(3), np.zeros(3), dist
    )
    expect(
        np.allclose(distorted, cv_distorted, atol=1e-6),
        "plumb_bob",
        f"distortion differs from OpenCV's: {distorted} vs {cv_distorted}",
    )
    back = np.asarray(
        call_ok(impl, "undistort_pixels", {"pixels": distorted, "K": K, "distortion": dist})[
            "pixels"
        ]
    )
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    cv_back = cv2.undistortPoints(
        distorted.reshape(-1, 1, 2), K, dist, None, np.eye(3), K, crit
    ).reshape(-1, 2)
    expect(
        np.allclose(back, ideal, atol=1e-6),
        "plumb_bob",
        f"undistort(distort(p)) = {back} is not p = {ideal}",
    )
    expect(
        np.allclose(back, cv_back, atol=1e-5),
        "plumb_bob",
        f"undistortion differs from cv2.undistortPoints: {back} vs {cv_back}",
    )


@property_case(CAP, "3.6-3.8", "behind_camera_rejected")
@given(K=sl.intrinsics(), front=sl.points_in_view(), z=st.floats(-50.0, 0.0))
def test_points_behind_camera_rejected(impl, K, front, z):
    # z = 0 (on the camera plane) is drawn on purpose and is portable: without a pose the depth
    # is the input z itself, with no rounding.
    points = front.copy()
    points[0, 2] = z
    outcome = invoke(impl, "project_points", {"points": points, "K": K})
    expect(
        outcome.error is not None
        and outcome.error.kind == "degenerate_geometry"
        and outcome.error.argument == "points",
        "3.6-3.8",
        f"a point at depth {z:g} must be rejected as degenerate_geometry naming 'points', "
        f"got {outcome.describe()}",
    )


@property_case(CAP, "3.4", "fov_edges")
@given(
    width=st.integers(2, 4000),
    height=st.integers(2, 4000),
    hfov=st.floats(0.05, 3.0),
    convention=st.sampled_from(["pixel_center", "gazebo"]),
)
def test_intrinsics_from_fov_edges(impl, width, height, hfov, convention):
    """f = w / (2 tan(hfov / 2)): a ray at hfov/2 lands w/2 pixels from the principal point."""
    K = np.asarray(
        call_ok(
            impl,
            "intrinsics_from_fov",
            {"width": width, "height": height, "hfov": hfov, "principal_point": convention},
        )["K"]
    )
    f = width / (2 * np.tan(hfov / 2))
    cx = (width - 1) / 2 if convention == "pixel_center" else (width + 1) / 2
    cy = (height - 1) / 2 if convention == "pixel_center" else (height + 1) / 2
    want = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1]])
    expect(
        np.allclose(K, want, rtol=1e-12, atol=1e-9),
        "3.4",
        f"K for {width}x{height}, hfov {hfov:g}, {convention}: {K.tolist()} != {want.tolist()}",
    )


@property_case(CAP, "3.1-3.2", "frontal_is_unrotated_pinhole")
@given(cam_points=sl.points_in_view(), f=st.floats(0.001, 10.0))
def test_frontal_is_unrotated_pinhole(impl, cam_points, f):
    pin = np.asarray(
        call_ok(impl, "pinhole_project", {"points_camera": cam_points, "f": f})["image_points"]
    )
    fro = np.asarray(
        call_ok(impl, "frontal_project", {"points_camera": cam_points, "f": f})["image_points"]
    )
    want = f * cam_points[:, :2] / cam_points[:, 2:]
    expect(
        np.allclose(fro, want, rtol=1e-12, atol=1e-12),
        "3.2",
        f"frontal image {fro} != f x/x3 {want}",
    )
    expect(
        np.allclose(pin, -want, rtol=1e-12, atol=1e-12),
        "3.1",
        f"pinhole image {pin} != -f x/x3 {-want}",
    )


@property_case(CAP, "3.7", "camera_matrix")
@given(K=sl.intrinsics(skew=True), pose=sl.poses(10.0))
def test_camera_matrix_is_K_Pi0_G(impl, K, pose):
    R, T = pose
    P = np.asarray(call_ok(impl, "camera_matrix", {"K": K, "R": R, "T": T})["P"])
    want = K @ np.hstack([R, T.reshape(3, 1)])
    expect(
        np.allclose(P, want, rtol=1e-12, atol=1e-9),
        "3.7",
        f"P != K Pi0 G: {P.tolist()} vs {want.tolist()}",
    )
