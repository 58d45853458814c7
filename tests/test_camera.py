"""Tests of agvloc.reference.camera against OpenCV, hand-worked numbers and the thesis.

Independent checks: ``cv2.projectPoints`` / ``cv2.undistortPoints`` (OpenCV's
own implementation of the same plumb_bob model), numbers worked by hand below,
and Table 7.3 with the Gazebo camera_info formula (errata, "Camera").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

from agvloc.reference import camera
from agvloc.reference.errors import (
    DegenerateGeometryError,
    InvalidArgumentError,
    LocalizationError,
    NonFiniteError,
    NotARotationError,
    ShapeError,
)

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CHECK = settings(max_examples=40, deadline=None)


# ---------------------------------------------------------------------------
# Random cases (seeded)
# ---------------------------------------------------------------------------


def random_intrinsics(rng: np.random.Generator) -> camera.Intrinsics:
    return camera.Intrinsics(
        fx=rng.uniform(200.0, 1500.0),
        fy=rng.uniform(200.0, 1500.0),
        cx=rng.uniform(100.0, 900.0),
        cy=rng.uniform(100.0, 700.0),
    )


def random_distortion(rng: np.random.Generator) -> np.ndarray:
    """Moderate plumb_bob coefficients, invertible over the test field of view."""
    return np.array(
        [
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.1, 0.1),
            rng.uniform(-0.005, 0.005),
            rng.uniform(-0.005, 0.005),
            rng.uniform(-0.02, 0.02),
        ]
    )


def random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    R = Rotation.random(random_state=rng).as_matrix()
    T = rng.uniform(-5.0, 5.0, 3)
    return R, T


def points_in_view(
    rng: np.random.Generator, R: np.ndarray, T: np.ndarray, n: int, half_angle: float = 0.6
) -> np.ndarray:
    """World points whose camera-frame direction is within ``half_angle`` of the axis."""
    z = rng.uniform(0.5, 30.0, n)
    xn = rng.uniform(-math.tan(half_angle), math.tan(half_angle), n)
    yn = rng.uniform(-math.tan(half_angle), math.tan(half_angle), n)
    cam = np.stack([xn * z, yn * z, z], axis=1)
    return (cam - T) @ R  # X = R^T (x - T)


def cv2_project(
    points: np.ndarray, K: np.ndarray, R: np.ndarray, T: np.ndarray, dist: np.ndarray | None
) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(R)
    coeffs = np.zeros(5) if dist is None else dist
    out, _ = cv2.projectPoints(points.reshape(-1, 1, 3), rvec, T.astype(np.float64), K, coeffs)
    return out.reshape(-1, 2)


CV_TIGHT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


# ---------------------------------------------------------------------------
# Intrinsics (eq 3.4, Table 7.3)
# ---------------------------------------------------------------------------


def test_thesis_camera_numbers_gazebo() -> None:
    # Hand check (errata): f = 800 / (2 tan(1.3962634 / 2)) = 476.7014 px, cx = cy = 400.5.
    cam = camera.thesis_camera("gazebo")
    assert cam.fx == pytest.approx(476.7014, abs=5e-5)
    assert cam.fy == cam.fx
    assert (cam.cx, cam.cy) == (400.5, 400.5)
    assert (cam.width, cam.height) == (800, 800)
    assert cam.skew == 0.0


def test_thesis_camera_pixel_center_convention() -> None:
    cam = camera.thesis_camera("pixel_center")
    assert (cam.cx, cam.cy) == (399.5, 399.5)
    assert cam.fx == pytest.approx(476.7014, abs=5e-5)


def test_thesis_camera_constants_match_the_table_7_3_fixture() -> None:
    # Two independent transcriptions of Table 7.3: this module's constants and the fixture.
    from agvloc.fixtures import thesis

    spec = thesis.camera_spec()
    assert camera.THESIS_IMAGE_SIZE == (spec.width_px, spec.height_px)
    assert camera.THESIS_HFOV == spec.horizontal_fov_rad
    np.testing.assert_allclose(
        camera.thesis_camera("gazebo").matrix, spec.camera_matrix("gazebo"), rtol=1e-15
    )
    np.testing.assert_allclose(
        camera.thesis_camera("pixel_center").matrix, spec.camera_matrix("geometric"), rtol=1e-15
    )


def test_fov_of_intrinsics_is_the_hfov() -> None:
    # The image edge (u = 0 and u = width, pixel edges) subtends hfov/2 each side.
    cam = camera.intrinsics_from_fov(640, 480, 1.2, "pixel_center")
    assert 2.0 * math.atan((640 / 2.0) / cam.fx) == pytest.approx(1.2, rel=1e-14)
    assert (cam.cx, cam.cy) == (319.5, 239.5)


def test_intrinsic_matrix_hand_worked_and_skew_corrected() -> None:
    K = camera.intrinsic_matrix(f=2.0, s_x=100.0, s_y=110.0, s_theta=0.5, o_x=320.0, o_y=240.0)
    expected = np.array([[200.0, 1.0, 320.0], [0.0, 220.0, 240.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(K, expected)
    # The print has f*S_y (= 220) at [0, 1]: the erratum. The skew goes there.
    assert K[0, 1] != 2.0 * 110.0


def test_intrinsics_matrix_round_trip_and_frozen() -> None:
    K = np.array([[500.0, 2.0, 300.0], [0.0, 520.0, 200.0], [0.0, 0.0, 1.0]])
    intr = camera.Intrinsics.from_matrix(K, width=640, height=480)
    np.testing.assert_array_equal(intr.matrix, K)
    assert intr.skew == 2.0
    with pytest.raises(AttributeError):
        intr.fx = 1.0  # type: ignore[misc]
    intr.matrix[0, 0] = -1.0  # a copy: the dataclass is unchanged
    assert intr.fx == 500.0


@pytest.mark.parametrize(
    ("kwargs", "argument", "error"),
    [
        ({"fx": 0.0}, "fx", InvalidArgumentError),
        ({"fx": -1.0}, "fx", InvalidArgumentError),
        ({"fy": float("nan")}, "fy", NonFiniteError),
        ({"cx": float("inf")}, "cx", NonFiniteError),
        ({"skew": float("nan")}, "skew", NonFiniteError),
        ({"width": 0}, "width", InvalidArgumentError),
        ({"width": 640.5}, "width", InvalidArgumentError),
        ({"height": -3}, "height", InvalidArgumentError),
        ({"height": True}, "height", InvalidArgumentError),
    ],
)
def test_intrinsics_bad_values(
    kwargs: dict[str, Any], argument: str, error: type[LocalizationError]
) -> None:
    base: dict[str, Any] = {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}
    base.update(kwargs)
    with pytest.raises(error) as info:
        camera.Intrinsics(**base)
    assert info.value.argument == argument


@pytest.mark.parametrize(
    ("K", "error"),
    [
        (np.eye(2), ShapeError),
        ([[500, 0, 320], [1, 500, 240], [0, 0, 1]], InvalidArgumentError),
        ([[500, 0, 320], [0, 500, 240], [0, 0, 2]], InvalidArgumentError),
        ([[-500, 0, 320], [0, 500, 240], [0, 0, 1]], InvalidArgumentError),
        ([[500, 0, np.nan], [0, 500, 240], [0, 0, 1]], NonFiniteError),
        ("K", InvalidArgumentError),
    ],
)
def test_from_matrix_rejects_non_intrinsic(K: Any, error: type[LocalizationError]) -> None:
    with pytest.raises(error) as info:
        camera.Intrinsics.from_matrix(K)
    assert info.value.argument == "K"


@pytest.mark.parametrize(
    ("args", "argument"),
    [
        ((0, 480, 1.0, "gazebo"), "width"),
        ((640, -1, 1.0, "gazebo"), "height"),
        ((640, 480, 0.0, "gazebo"), "hfov"),
        ((640, 480, math.pi, "gazebo"), "hfov"),
        ((640, 480, -0.5, "gazebo"), "hfov"),
        ((640, 480, 1.0, "centre"), "principal_point"),
    ],
)
def test_intrinsics_from_fov_bad_values(args: tuple[Any, ...], argument: str) -> None:
    with pytest.raises(InvalidArgumentError) as info:
        camera.intrinsics_from_fov(*args)
    assert info.value.argument == argument


@pytest.mark.parametrize("name", ["f", "s_x", "s_y"])
def test_intrinsic_matrix_non_positive(name: str) -> None:
    kwargs = {"f": 1.0, "s_x": 1.0, "s_y": 1.0, "s_theta": 0.0, "o_x": 0.0, "o_y": 0.0}
    kwargs[name] = 0.0
    with pytest.raises(InvalidArgumentError) as info:
        camera.intrinsic_matrix(**kwargs)
    assert info.value.argument == name


# ---------------------------------------------------------------------------
# Pinhole (eqs 3.1-3.3)
# ---------------------------------------------------------------------------


def test_pinhole_and_frontal_hand_worked() -> None:
    p = np.array([[0.2, -0.1, 2.0], [1.0, 2.0, 4.0]])
    # eq 3.2: y = f/x3 (x1, x2) with f = 0.01 -> (0.001, -0.0005), (0.0025, 0.005).
    np.testing.assert_allclose(
        camera.frontal_project(p, 0.01), [[0.001, -0.0005], [0.0025, 0.005]], rtol=1e-15
    )
    # eq 3.1: the physical image is rotated by pi.
    np.testing.assert_allclose(
        camera.pinhole_project(p, 0.01), -camera.frontal_project(p, 0.01), rtol=0
    )
    assert camera.frontal_project(p[0], 0.01).shape == (2,)


@pytest.mark.parametrize("fn", [camera.pinhole_project, camera.frontal_project])
@pytest.mark.parametrize("z", [0.0, -1.0])
def test_pinhole_rejects_points_not_in_front(fn: Callable[..., Any], z: float) -> None:
    pts = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, z]])
    with pytest.raises(DegenerateGeometryError) as info:
        fn(pts, 1.0)
    assert info.value.argument == "points_camera"
    assert "1 of 2" in str(info.value) and "index 1" in str(info.value)


# ---------------------------------------------------------------------------
# Projection (eqs 3.6-3.8)
# ---------------------------------------------------------------------------


def test_point_on_optical_axis_hits_principal_point() -> None:
    K = camera.thesis_camera("gazebo")
    rng = np.random.default_rng(3)
    R, T = random_pose(rng)
    # World points on the optical axis: X = R^T ((0, 0, z) - T).
    cam_pts = np.array([[0.0, 0.0, z] for z in (0.1, 1.0, 37.0)])
    world = (cam_pts - T) @ R
    np.testing.assert_allclose(
        camera.project_points(world, K, R, T), np.tile([400.5, 400.5], (3, 1)), atol=1e-9
    )


def test_project_points_hand_worked_offset() -> None:
    # Point 1 m right, 0.5 m down at 2 m depth: u = cx + f * 0.5, v = cy + f * 0.25.
    K = camera.thesis_camera("pixel_center")
    f = 800.0 / (2.0 * math.tan(1.3962634 / 2.0))
    uv = camera.project_points([1.0, 0.5, 2.0], K)
    np.testing.assert_allclose(uv, [399.5 + 0.5 * f, 399.5 + 0.25 * f], rtol=1e-15)


def test_project_points_with_skew_hand_worked() -> None:
    # OpenCV ignores skew; hand: u = fx x + s y + cx, v = fy y + cy with x = 0.5, y = 0.25.
    K = np.array([[400.0, 3.0, 300.0], [0.0, 420.0, 200.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(
        camera.project_points([1.0, 0.5, 2.0], K), [400 * 0.5 + 3 * 0.25 + 300, 420 * 0.25 + 200]
    )


def test_printed_eq_3_6_without_depth_division_is_wrong() -> None:
    # Erratum: [y1, y2, 1] = K Pi0 x holds only up to the scale lambda = x3.
    K = camera.thesis_camera("gazebo").matrix
    x = np.array([1.0, 0.5, 4.0])
    literal = (K @ camera.standard_projection_matrix() @ np.append(x, 1.0))[:2]
    correct = camera.project_points(x, K)
    assert np.max(np.abs(literal - correct)) > 100.0
    np.testing.assert_allclose(literal / x[2], correct, rtol=1e-14)


@CHECK
@given(seed=st.integers(0, 2**32 - 1), distorted=st.booleans())
def test_project_points_matches_opencv(seed: int, distorted: bool) -> None:
    rng = np.random.default_rng(seed)
    intr = random_intrinsics(rng)
    R, T = random_pose(rng)
    dist = random_distortion(rng) if distorted else None
    pts = points_in_view(rng, R, T, 50)
    ours = camera.project_points(pts, intr, R, T, dist)
    theirs = cv2_project(pts, intr.matrix, R, T, dist)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-7)


@CHECK
@given(seed=st.integers(0, 2**32 - 1))
def test_camera_matrix_agrees_with_projection(seed: int) -> None:
    # eq 3.7 with lambda: pixels = (P X)[:2] / (P X)[2]; P checked against cv2 too.
    rng = np.random.default_rng(seed)
    intr = random_intrinsics(rng)
    R, T = random_pose(rng)
    P = camera.camera_matrix(intr, R, T)
    np.testing.assert_allclose(P, intr.matrix @ np.hstack([R, T[:, None]]), rtol=1e-14)
    pts = points_in_view(rng, R, T, 20)
    h = np.hstack([pts, np.ones((20, 1))]) @ P.T
    np.testing.assert_allclose(
        h[:, :2] / h[:, 2:], cv2_project(pts, intr.matrix, R, T, None), atol=1e-7
    )
    np.testing.assert_allclose(h[:, 2], camera.point_depth(pts, R, T), rtol=1e-12)


def test_world_to_camera_and_depth_single_and_batch() -> None:
    R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    T = np.array([0.0, 0.0, 1.0])
    # Hand: R (1, 0, 0) = (0, 1, 0), + T = (0, 1, 1).
    np.testing.assert_allclose(camera.world_to_camera([1.0, 0.0, 0.0], R, T), [0, 1, 1], atol=1e-15)
    assert camera.point_depth([1.0, 0.0, 0.0], R, T) == pytest.approx(1.0)
    assert camera.world_to_camera(np.zeros((0, 3)), R, T).shape == (0, 3)
    assert camera.point_depth(np.zeros((4, 3)), R, T).shape == (4,)


def test_standard_projection_matrix() -> None:
    np.testing.assert_array_equal(
        camera.standard_projection_matrix(), [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]
    )


# ---------------------------------------------------------------------------
# Behind the camera
# ---------------------------------------------------------------------------


def test_project_points_rejects_points_behind_and_names_them() -> None:
    K = camera.thesis_camera("gazebo")
    pts = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -2.0], [1.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    with pytest.raises(DegenerateGeometryError) as info:
        camera.project_points(pts, K)
    assert info.value.argument == "points"
    assert "2 of 4" in info.value.problem and "first index 1" in info.value.problem


def test_min_depth_is_strict() -> None:
    K = camera.thesis_camera("gazebo")
    with pytest.raises(DegenerateGeometryError):
        camera.project_points([0.0, 0.0, 0.5], K, min_depth=0.5)
    assert camera.project_points([0.0, 0.0, 0.5000001], K, min_depth=0.5).shape == (2,)
    with pytest.raises(InvalidArgumentError) as info:
        camera.project_points([0.0, 0.0, 1.0], K, min_depth=-1.0)
    assert info.value.argument == "min_depth"


def test_projection_across_blocks() -> None:
    # More points than one processing block, with points behind in a later block.
    rng = np.random.default_rng(21)
    intr = random_intrinsics(rng)
    R, T = random_pose(rng)
    dist = random_distortion(rng)
    n = 2 * camera._BLOCK + 5
    pts = points_in_view(rng, R, T, n)
    np.testing.assert_allclose(
        camera.project_points(pts, intr, R, T, dist),
        cv2_project(pts, intr.matrix, R, T, dist),
        atol=1e-7,
    )
    behind = pts.copy()
    idx = [camera._BLOCK + 3, n - 1]
    behind[idx] = (np.array([[0.0, 0.0, -1.0]]) - T) @ R
    with pytest.raises(DegenerateGeometryError) as info:
        camera.project_points(behind, intr, R, T, dist)
    assert f"2 of {n}" in info.value.problem and f"first index {idx[0]}" in info.value.problem
    pix, _, ok = camera.project_points_masked(behind, intr, R, T, dist)
    assert np.flatnonzero(~ok).tolist() == idx
    assert np.isnan(pix[idx]).all() and np.isfinite(pix[ok]).all()


def test_project_points_masked_flags_and_nans_behind() -> None:
    rng = np.random.default_rng(11)
    K = random_intrinsics(rng)
    R, T = random_pose(rng)
    dist = random_distortion(rng)
    front = points_in_view(rng, R, T, 10)
    # The second point sits 1e-9 m behind the camera plane, not on it: through the random pose
    # and back its depth 0 comes out as +-4e-16 depending on the rounding (an FMA flips the
    # sign). 1e-9 m is far above that rounding (|T| <= 9 m) and physically nothing.
    behind_cam = np.array([[0.1, 0.2, -1.0], [0.0, 0.0, -1e-9]])
    behind = (behind_cam - T) @ R
    pts = np.vstack([front[:5], behind, front[5:]])
    pix, depth, ok = camera.project_points_masked(pts, K, R, T, dist)
    np.testing.assert_array_equal(ok, [True] * 5 + [False, False] + [True] * 5)
    assert np.all(np.isnan(pix[~ok])) and np.all(np.isfinite(pix[ok]))
    np.testing.assert_allclose(pix[ok], cv2_project(front, K.matrix, R, T, dist), atol=1e-7)
    np.testing.assert_allclose(depth, camera.point_depth(pts, R, T), atol=1e-12)
    single = camera.project_points_masked([0.0, 0.0, -1.0], K)
    assert single[0].shape == (2,) and not bool(single[2])


# ---------------------------------------------------------------------------
# Distortion
# ---------------------------------------------------------------------------


def test_distort_normalized_hand_worked() -> None:
    # x = 0.1, y = 0.2: r2 = 0.05; radial = 1 + 0.1*0.05 + 0.01*0.0025 + 0.001*0.000125
    c = np.array([0.1, 0.01, 0.002, 0.003, 0.001])
    x, y, r2 = 0.1, 0.2, 0.05
    radial = 1 + 0.1 * r2 + 0.01 * r2**2 + 0.001 * r2**3
    xd = x * radial + 2 * 0.002 * x * y + 0.003 * (r2 + 2 * x * x)
    yd = y * radial + 0.002 * (r2 + 2 * y * y) + 2 * 0.003 * x * y
    np.testing.assert_allclose(camera.distort_normalized([x, y], c), [xd, yd], rtol=1e-15)


@CHECK
@given(seed=st.integers(0, 2**32 - 1))
def test_undistort_matches_opencv_tight_criteria(seed: int) -> None:
    rng = np.random.default_rng(seed)
    intr = random_intrinsics(rng)
    dist = random_distortion(rng)
    xy = rng.uniform(-0.6, 0.6, (40, 2))
    observed = camera.distort_pixels(
        intr.fx * xy * [1, intr.fy / intr.fx] + [intr.cx, intr.cy], intr, dist
    )
    ours = camera.undistort_pixels(observed, intr, dist)
    theirs = cv2.undistortPoints(
        observed.reshape(-1, 1, 2), intr.matrix, dist, P=intr.matrix, criteria=CV_TIGHT
    ).reshape(-1, 2)
    np.testing.assert_allclose(ours, theirs, atol=1e-9)
    # And ours inverts OpenCV's own forward model (projectPoints with identity pose).
    rays = camera.back_project(observed, intr, dist)
    np.testing.assert_allclose(
        cv2_project(rays, intr.matrix, np.eye(3), np.zeros(3), dist), observed, atol=1e-7
    )


def test_undistort_beats_opencv_default_five_iterations() -> None:
    # Strong barrel distortion near the image corner: OpenCV's fixed 5 iterations
    # leave a visible error; iterating to convergence does not.
    K = np.array([[500.0, 0.0, 400.0], [0.0, 500.0, 300.0], [0.0, 0.0, 1.0]])
    dist = np.array([-0.35, 0.12, 0.0, 0.0, -0.02])
    truth = np.array([[400.0 + 500 * 0.75, 300.0 + 500 * 0.55]])
    observed = camera.distort_pixels(truth, K, dist)
    ours = camera.undistort_pixels(observed, K, dist)
    default = cv2.undistortPoints(observed.reshape(-1, 1, 2), K, dist, P=K).reshape(-1, 2)
    our_err = np.max(np.abs(ours - truth))
    cv_err = np.max(np.abs(default - truth))
    assert our_err < 1e-10
    assert cv_err > 1e-3


def test_undistort_non_convergence_is_a_typed_error() -> None:
    # k1 = -1: x_d = x (1 - r^2) peaks at x_d = 0.385 (r = 1/sqrt 3); x_d = 0.5 has no inverse.
    coeffs = [-1.0, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(DegenerateGeometryError) as info:
        camera.undistort_normalized([[0.1, 0.0], [0.5, 0.0]], coeffs)
    assert info.value.argument == "xy" and "index 1" in info.value.problem
    K = np.eye(3)
    with pytest.raises(DegenerateGeometryError) as info:
        camera.undistort_pixels([0.5, 0.0], K, coeffs)
    assert info.value.argument == "pixels"
    with pytest.raises(DegenerateGeometryError) as info:
        camera.back_project([0.5, 0.0], K, coeffs)
    assert info.value.argument == "pixels"
    # Across processing blocks the reported index is the global one.
    many = np.full((camera._BLOCK + 10, 2), 0.1)
    many[camera._BLOCK + 4] = [0.5, 0.0]
    with pytest.raises(DegenerateGeometryError) as info:
        camera.undistort_normalized(many, coeffs)
    assert f"1 of {many.shape[0]}" in info.value.problem
    assert f"first index {camera._BLOCK + 4}" in info.value.problem
    # Below the fold it converges to the true inverse (hand: x = 0.2 -> x_d = 0.192).
    np.testing.assert_allclose(
        camera.undistort_normalized([0.192, 0.0], coeffs), [0.2, 0.0], atol=1e-12
    )


def test_undistort_iteration_arguments() -> None:
    c = np.zeros(5)
    with pytest.raises(InvalidArgumentError) as info:
        camera.undistort_normalized([0.1, 0.1], c, max_iterations=0)
    assert info.value.argument == "max_iterations"
    with pytest.raises(InvalidArgumentError) as info:
        camera.undistort_normalized([0.1, 0.1], c, tolerance=0.0)
    assert info.value.argument == "tolerance"
    with pytest.raises(DegenerateGeometryError):
        camera.undistort_normalized(
            [0.3, 0.2], [-0.3, 0.1, 0.0, 0.0, 0.0], max_iterations=1, tolerance=1e-15
        )


# ---------------------------------------------------------------------------
# Back-projection round trips
# ---------------------------------------------------------------------------


@CHECK
@given(seed=st.integers(0, 2**32 - 1), distorted=st.booleans())
def test_back_projection_round_trips(seed: int, distorted: bool) -> None:
    rng = np.random.default_rng(seed)
    intr = random_intrinsics(rng)
    dist = random_distortion(rng) if distorted else None
    # Within 0.5 rad (r^2 <= 2 tan(0.5)^2 = 0.6) every random_distortion is invertible: the
    # radial map's slope 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6 stays >= 0.25. Out to the 0.6 rad
    # corners (r^2 = 0.94) it can fold (slope -0.08 for seed 1779421), and a round trip then
    # finds the other root 1.5 m away: the lens, not the code.
    cam_pts = points_in_view(rng, np.eye(3), np.zeros(3), 30, half_angle=0.5)
    pix = camera.project_points(cam_pts, intr, distortion=dist)
    back = camera.back_project_to_depth(pix, cam_pts[:, 2], intr, dist)
    np.testing.assert_allclose(back, cam_pts, rtol=1e-9, atol=1e-9)
    rays = camera.back_project(pix, intr, dist)
    np.testing.assert_allclose(rays[:, 2], 1.0)
    np.testing.assert_allclose(rays[:, :2], cam_pts[:, :2] / cam_pts[:, 2:], atol=1e-10)
    np.testing.assert_allclose(camera.project_points(back, intr, distortion=dist), pix, atol=1e-8)


def test_back_project_to_depth_scalar_and_bad_depth() -> None:
    K = camera.thesis_camera("gazebo")
    pts = camera.back_project_to_depth([[400.5, 400.5], [0.0, 0.0]], 2.0, K)
    np.testing.assert_allclose(pts[0], [0.0, 0.0, 2.0])
    assert pts.shape == (2, 3)
    for bad, error in (
        ([1.0, -1.0], InvalidArgumentError),
        ([1.0, 2.0, 3.0], InvalidArgumentError),
        (np.nan, NonFiniteError),
        (0.0, InvalidArgumentError),
    ):
        with pytest.raises(error) as info:
            camera.back_project_to_depth([[1.0, 2.0], [3.0, 4.0]], bad, K)
        assert info.value.argument == "depth"


# ---------------------------------------------------------------------------
# Bad input: every public function, the typed error and the argument
# ---------------------------------------------------------------------------

K_GOOD = camera.thesis_camera("gazebo")
D_GOOD = np.zeros(5)
NOT_ROT = np.diag([1.0, 1.0, -1.0])

BAD_CALLS: list[tuple[str, Callable[[], Any], type[LocalizationError], str]] = [
    (
        "project points shape",
        lambda: camera.project_points(np.ones((3, 2)), K_GOOD),
        ShapeError,
        "points",
    ),
    (
        "project points nan",
        lambda: camera.project_points([np.nan, 0, 1], K_GOOD),
        NonFiniteError,
        "points",
    ),
    (
        "project K",
        lambda: camera.project_points([0, 0, 1], np.ones((3, 3))),
        InvalidArgumentError,
        "K",
    ),
    (
        "project R",
        lambda: camera.project_points([0, 0, 1], K_GOOD, NOT_ROT),
        NotARotationError,
        "R",
    ),
    (
        "project R batch",
        lambda: camera.project_points([0, 0, 1], K_GOOD, np.eye(3)[None]),
        ShapeError,
        "R",
    ),
    (
        "project T",
        lambda: camera.project_points([0, 0, 1], K_GOOD, np.eye(3), [1, 2]),
        ShapeError,
        "T",
    ),
    (
        "project distortion",
        lambda: camera.project_points([0, 0, 1], K_GOOD, distortion=[0.1]),
        ShapeError,
        "distortion",
    ),
    (
        "masked points",
        lambda: camera.project_points_masked([[0, 0, np.inf]], K_GOOD),
        NonFiniteError,
        "points",
    ),
    (
        "world_to_camera R",
        lambda: camera.world_to_camera([0, 0, 1], 2 * np.eye(3), np.zeros(3)),
        NotARotationError,
        "R",
    ),
    (
        "point_depth T",
        lambda: camera.point_depth([0, 0, 1], np.eye(3), [0, np.nan, 0]),
        NonFiniteError,
        "T",
    ),
    (
        "camera_matrix R",
        lambda: camera.camera_matrix(K_GOOD, NOT_ROT, np.zeros(3)),
        NotARotationError,
        "R",
    ),
    ("pinhole f", lambda: camera.pinhole_project([0, 0, 1], 0.0), InvalidArgumentError, "f"),
    ("frontal f", lambda: camera.frontal_project([0, 0, 1], -2.0), InvalidArgumentError, "f"),
    ("distort xy", lambda: camera.distort_normalized(np.ones((2, 3)), D_GOOD), ShapeError, "xy"),
    (
        "distort coeffs",
        lambda: camera.distort_normalized([0, 0], np.zeros(4)),
        ShapeError,
        "coeffs",
    ),
    (
        "undistort coeffs",
        lambda: camera.undistort_normalized([0, 0], [np.nan] * 5),
        NonFiniteError,
        "coeffs",
    ),
    (
        "distort_pixels K",
        lambda: camera.distort_pixels([0, 0], np.zeros((3, 3)), D_GOOD),
        InvalidArgumentError,
        "K",
    ),
    (
        "undistort_pixels pixels",
        lambda: camera.undistort_pixels([[0, 0, 0]], K_GOOD, D_GOOD),
        ShapeError,
        "pixels",
    ),
    (
        "back_project pixels",
        lambda: camera.back_project("abc", K_GOOD),
        InvalidArgumentError,
        "pixels",
    ),
    (
        "back_project_to_depth K",
        lambda: camera.back_project_to_depth([0, 0], 1.0, np.eye(4)),
        ShapeError,
        "K",
    ),
    (
        "intrinsic s_theta",
        lambda: camera.intrinsic_matrix(1, 1, 1, np.nan, 0, 0),
        NonFiniteError,
        "s_theta",
    ),
]


@pytest.mark.parametrize(
    ("label", "call", "error", "argument"), BAD_CALLS, ids=[c[0] for c in BAD_CALLS]
)
def test_bad_input_raises_typed_error_naming_argument(
    label: str, call: Callable[[], Any], error: type[LocalizationError], argument: str
) -> None:
    with pytest.raises(error) as info:
        call()
    assert info.value.argument == argument, label


def test_overflow_is_reported_not_returned() -> None:
    with pytest.raises(InvalidArgumentError) as info:
        camera.project_points([1e308, 1e308, 1e-300], K_GOOD)
    assert info.value.argument == "points"


# ---------------------------------------------------------------------------
# Fuzzing: arbitrary input -> only agvloc.reference.errors; valid input -> no NaN
# ---------------------------------------------------------------------------

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
wild_arrays = st.one_of(
    hnp.arrays(
        np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=4), elements=any_float
    ),
    st.just("not a number"),
    st.none(),
    st.lists(st.integers(-5, 5), max_size=4),
)
wild_scalars = st.one_of(any_float, st.integers(-10, 10), st.none(), st.just("x"))

PUBLIC_ARRAY_FUNCTIONS: list[tuple[str, Callable[..., Any], int]] = [
    ("project_points", lambda a, b, c: camera.project_points(a, K_GOOD, b, c), 3),
    ("project_points_masked", lambda a, b, c: camera.project_points_masked(a, b, None, c), 3),
    ("world_to_camera", camera.world_to_camera, 3),
    ("point_depth", camera.point_depth, 3),
    ("camera_matrix", camera.camera_matrix, 3),
    ("pinhole_project", lambda a, b, c: camera.pinhole_project(a, b), 2),
    ("frontal_project", lambda a, b, c: camera.frontal_project(a, b), 2),
    ("distort_normalized", lambda a, b, c: camera.distort_normalized(a, b), 2),
    ("undistort_normalized", lambda a, b, c: camera.undistort_normalized(a, b), 2),
    ("distort_pixels", camera.distort_pixels, 3),
    ("undistort_pixels", camera.undistort_pixels, 3),
    ("back_project", camera.back_project, 3),
    ("back_project_to_depth", camera.back_project_to_depth, 3),
    ("intrinsic_matrix", lambda a, b, c: camera.intrinsic_matrix(a, b, c, 0.0, a, b), 3),
    ("Intrinsics.from_matrix", lambda a, b, c: camera.Intrinsics.from_matrix(a, b, c), 3),
    ("intrinsics_from_fov", lambda a, b, c: camera.intrinsics_from_fov(a, b, c, "gazebo"), 3),
    (
        "intrinsics_from_fov principal_point",
        lambda a, b, c: camera.intrinsics_from_fov(640, 480, 1.0, a).matrix,
        1,
    ),
    ("thesis_camera", lambda a, b, c: camera.thesis_camera(a).matrix, 1),
    ("Intrinsics", lambda a, b, c: camera.Intrinsics(a, b, c, c, a, None, None).matrix, 3),
    ("Intrinsics size", lambda a, b, c: camera.Intrinsics(1.0, 1.0, 0.0, 0.0, 0.0, a, b).matrix, 2),
]


@pytest.mark.parametrize(
    ("name", "fn", "nargs"), PUBLIC_ARRAY_FUNCTIONS, ids=[f[0] for f in PUBLIC_ARRAY_FUNCTIONS]
)
@FUZZ
@given(data=st.data())
def test_fuzz_only_typed_errors(
    name: str, fn: Callable[..., Any], nargs: int, data: st.DataObject
) -> None:
    args = [data.draw(st.one_of(wild_arrays, wild_scalars)) for _ in range(3)]
    try:
        result = fn(*args)
    except LocalizationError:
        return
    # Accepted input: no NaN may come out (project_points_masked's NaNs are flagged).
    outputs = result if isinstance(result, tuple) else (result,)
    if name == "project_points_masked":
        pix, depth, ok = result
        assert np.all(np.isfinite(pix[ok])) and np.all(np.isfinite(depth))
        return
    for out in outputs:
        if isinstance(out, np.ndarray):
            assert np.all(np.isfinite(out)), name


finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@FUZZ
@given(
    pts=hnp.arrays(np.float64, st.tuples(st.integers(0, 6), st.just(3)), elements=finite),
    coeffs=hnp.arrays(np.float64, (5,), elements=st.floats(-0.2, 0.2)),
    fx=st.floats(1.0, 5e3),
    fy=st.floats(1.0, 5e3),
    cx=finite,
    cy=finite,
)
def test_fuzz_valid_projection_is_finite_or_typed(
    pts: np.ndarray, coeffs: np.ndarray, fx: float, fy: float, cx: float, cy: float
) -> None:
    K = camera.Intrinsics(fx, fy, cx, cy)
    try:
        pix = camera.project_points(pts, K, distortion=coeffs)
    except DegenerateGeometryError:
        assert np.any(pts[:, 2] <= 0.0)
        return
    except InvalidArgumentError:
        return  # an overflow for extreme ratios, reported
    assert pix.shape == (pts.shape[0], 2) and np.all(np.isfinite(pix))
    try:
        back = camera.back_project(pix, K, coeffs)
    except DegenerateGeometryError:
        return  # beyond the fold of a strong random distortion: reported, not NaN
    assert np.all(np.isfinite(back))
