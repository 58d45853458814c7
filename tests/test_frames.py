"""Tests of agvloc.reference.frames against scipy, numpy 4x4 algebra and the thesis.

Independent checks: ``scipy.spatial.transform.Rotation`` (quaternions, Euler
angles, composition, inversion), ``numpy.linalg.inv`` of homogeneous matrices
for the frame chain, the thesis's own tables (7.4, A.5, A.6 via
``agvloc.fixtures.thesis``) and the chapter-8 stationary pose (eq 8.1), and
hand-worked rotations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

from agvloc.fixtures import thesis
from agvloc.reference import frames
from agvloc.reference.errors import (
    InvalidArgumentError,
    LocalizationError,
    NonFiniteError,
    NotARotationError,
    ShapeError,
)
from agvloc.reference.validation import as_rotation

CHECK = settings(max_examples=40, deadline=None)
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

seeds = st.integers(0, 2**32 - 1)


def random_rotations(seed: int, n: int) -> Rotation:
    return Rotation.random(n, random_state=np.random.default_rng(seed))


def homogeneous(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 matrix built by hand (independent of frames.to_matrix)."""
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------------
# Quaternions
# ---------------------------------------------------------------------------


@CHECK
@given(seed=seeds, scale=st.floats(1e-3, 1e3))
def test_quaternion_to_matrix_matches_scipy(seed: int, scale: float) -> None:
    rot = random_rotations(seed, 64)
    q = rot.as_quat() * scale  # not normalized: the function normalizes
    np.testing.assert_allclose(frames.quaternion_to_matrix(q), rot.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(frames.quaternion_to_matrix(-q), rot.as_matrix(), atol=1e-14)


@CHECK
@given(seed=seeds)
def test_matrix_to_quaternion_matches_scipy_canonical(seed: int) -> None:
    rot = random_rotations(seed, 64)
    q = frames.matrix_to_quaternion(rot.as_matrix())
    np.testing.assert_allclose(q, rot.as_quat(canonical=True), atol=1e-14)
    assert np.all(q[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)


def test_quaternion_hand_worked() -> None:
    # 90 degrees about z: q = (0, 0, sin 45, cos 45); R maps x to y.
    h = math.sqrt(0.5)
    np.testing.assert_allclose(
        frames.quaternion_to_matrix([0, 0, h, h]), rot_z(math.pi / 2), atol=1e-15
    )
    np.testing.assert_allclose(
        frames.matrix_to_quaternion(rot_z(math.pi / 2)), [0, 0, h, h], atol=1e-15
    )
    # Batch dimensions are kept.
    assert frames.quaternion_to_matrix(np.tile([0, 0, 0, 1.0], (2, 5, 1))).shape == (2, 5, 3, 3)


HALF_TURN_AXES = [
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [1, 1, 0],
    [1, 0, -1],
    [0, -1, 1],
    [1, 2, 3],
    [-3, 1, 2],
    # The largest component is not the first non-zero one, which must come out positive.
    [-1, 0, 3],
    [-1, 2, 3],
    [0, -1, 4],
]


def listing_b1_quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Listing B.1 lines 73-79 verbatim (numpy floats): w = sqrt(1 + tr)/2, divide by 4w."""
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.sqrt(np.float64(1.0 + R[0, 0] + R[1, 1] + R[2, 2])) * 0.5
        x = (R[2, 1] - R[1, 2]) / (4 * w)
        y = (R[0, 2] - R[2, 0]) / (4 * w)
        z = (R[1, 0] - R[0, 1]) / (4 * w)
    return np.array([x, y, z, w])


@pytest.mark.parametrize("axis", HALF_TURN_AXES)
def test_half_turns_are_exact_and_listing_b1_fails_there(axis: list[int]) -> None:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    # Hand: R = 2 a a^T - I for a half turn about unit axis a; q = (a, 0).
    R = 2.0 * np.outer(a, a) - np.eye(3)
    q = frames.matrix_to_quaternion(R)
    expected = a if a[np.flatnonzero(a)[0]] > 0 else -a
    np.testing.assert_allclose(q, [*expected, 0.0], atol=1e-15)
    np.testing.assert_allclose(q, Rotation.from_matrix(R).as_quat(canonical=True), atol=1e-15)
    np.testing.assert_allclose(frames.quaternion_to_matrix(q), R, atol=1e-15)
    # Listing B.1 divides by 4 w = 0: no usable quaternion comes out.
    listing = listing_b1_quaternion_from_matrix(R)
    assert not np.all(np.isfinite(listing)) or abs(np.linalg.norm(listing) - 1.0) > 0.1


def test_near_half_turn_is_accurate() -> None:
    # Within 1e-9 rad of a half turn the listing's formula loses ~all digits; Shepperd's does not.
    rot = Rotation.from_rotvec((math.pi - 1e-9) * np.array([0.0, 0.6, 0.8]))
    np.testing.assert_allclose(
        frames.matrix_to_quaternion(rot.as_matrix()), rot.as_quat(canonical=True), atol=1e-15
    )
    listing = listing_b1_quaternion_from_matrix(rot.as_matrix())
    assert np.max(np.abs(listing - rot.as_quat(canonical=True))) > 1e-3


def test_listing_b1_sign_bug_gives_a_non_rotation() -> None:
    # The erratum: element [2, 1] of Listing B.1's matrix is 2(yz - xw), must be 2(yz + xw).
    q = Rotation.from_euler("xyz", [0.4, -0.2, 1.1]).as_quat()  # x * w != 0
    buggy = frames.listing_b1_quaternion_matrix(q)
    gram_error = np.max(np.abs(buggy.T @ buggy - np.eye(3)))
    assert gram_error > 1e-2
    with pytest.raises(NotARotationError):
        as_rotation(buggy, "R")
    fixed = frames.quaternion_to_matrix(q)
    np.testing.assert_allclose(fixed, Rotation.from_quat(q).as_matrix(), atol=1e-15)
    assert buggy[2, 1] - fixed[2, 1] == pytest.approx(-4.0 * q[0] * q[3])
    # Everything but [2, 1] agrees; with x * w == 0 the listing is right.
    mask = np.ones((3, 3), bool)
    mask[2, 1] = False
    np.testing.assert_allclose(buggy[mask], fixed[mask], atol=1e-15)
    q_yaw = Rotation.from_euler("z", 0.7).as_quat()
    np.testing.assert_allclose(
        frames.listing_b1_quaternion_matrix(q_yaw), frames.quaternion_to_matrix(q_yaw), atol=1e-15
    )


@pytest.mark.parametrize("q", [[0, 0, 0, 0], [1e-13, 0, 0, 0], np.zeros((2, 4))])
def test_zero_quaternion_is_rejected(q: Any) -> None:
    with pytest.raises(InvalidArgumentError) as info:
        frames.quaternion_to_matrix(q)
    assert info.value.argument == "q"


# ---------------------------------------------------------------------------
# Roll, pitch, yaw
# ---------------------------------------------------------------------------


@CHECK
@given(rpy=hnp.arrays(np.float64, (16, 3), elements=st.floats(-10.0, 10.0)))
def test_rpy_to_matrix_matches_scipy_extrinsic_xyz(rpy: np.ndarray) -> None:
    ref = Rotation.from_euler("xyz", rpy)
    np.testing.assert_allclose(frames.rpy_to_matrix(rpy), ref.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(
        frames.rpy_to_quaternion(rpy), ref.as_quat(canonical=True), atol=1e-14
    )


@CHECK
@given(seed=seeds)
def test_matrix_to_rpy_matches_scipy_and_ranges(seed: int) -> None:
    rot = random_rotations(seed, 64)
    rpy = frames.matrix_to_rpy(rot.as_matrix())
    np.testing.assert_allclose(rpy, rot.as_euler("xyz"), atol=1e-12)
    assert np.all(rpy[:, [0, 2]] > -math.pi) and np.all(rpy[:, [0, 2]] <= math.pi)
    assert np.all(np.abs(rpy[:, 1]) <= math.pi / 2)
    np.testing.assert_allclose(frames.rpy_to_matrix(rpy), rot.as_matrix(), atol=1e-13)
    np.testing.assert_allclose(frames.quaternion_to_rpy(rot.as_quat()), rpy, atol=1e-12)


def test_rpy_hand_worked() -> None:
    # Yaw 90 deg maps the vehicle's x axis to world y (REP-103).
    np.testing.assert_allclose(
        frames.rpy_to_matrix([0, 0, math.pi / 2]) @ [1, 0, 0], [0, 1, 0], atol=1e-15
    )
    # Roll pi: both (-pi, pi] ends map to +pi.
    assert frames.matrix_to_rpy(np.diag([1.0, -1.0, -1.0]))[0] == math.pi
    assert frames.matrix_to_rpy(np.diag([-1.0, -1.0, 1.0]))[2] == math.pi


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
@pytest.mark.parametrize(("roll", "yaw"), [(0.3, -1.2), (2.5, 0.0), (-3.0, 3.0)])
def test_gimbal_lock_reconstructs_with_yaw_zero(pitch: float, roll: float, yaw: float) -> None:
    # cos(pi/2) rounds to 6e-17: R00, R10, R21, R22 are ~1e-16, below the 4 eps threshold.
    R = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()
    assert math.hypot(R[0, 0], R[1, 0]) < 4 * np.finfo(float).eps
    rpy = frames.matrix_to_rpy(R)
    assert rpy[2] == 0.0  # tf's choice: yaw = 0
    assert rpy[1] == pytest.approx(pitch)
    np.testing.assert_allclose(frames.rpy_to_matrix(rpy), R, atol=1e-15)
    # Only roll - yaw (pitch up) or roll + yaw (pitch down) is defined.
    combined = roll - yaw if pitch > 0 else roll + yaw
    assert math.cos(rpy[0] - combined) == pytest.approx(1.0)


def test_wrap_angle() -> None:
    a = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 7.0, -7.0, 1e-300, -1e-17])
    w = frames.wrap_angle(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    assert w[1] == w[2] == w[3] == w[4] == math.pi
    np.testing.assert_allclose(w[5], 7.0 - 2 * math.pi)
    np.testing.assert_allclose(w[6], -7.0 + 2 * math.pi)
    assert w[7] == 1e-300 and w[8] == -1e-17
    with pytest.raises(NonFiniteError) as info:
        frames.wrap_angle([0.0, np.inf])
    assert info.value.argument == "a"


@settings(max_examples=300, deadline=None)
@given(a=st.floats(-math.pi, math.pi, exclude_min=True) | st.sampled_from([math.pi, 0.1, -0.0]))
def test_wrap_angle_returns_angles_in_range_unchanged(a: float) -> None:
    """Exact, not close: an angle already in (-pi, pi] is returned bit for bit (the shift
    pi - mod(pi - a, 2 pi) would round it, e.g. 0.1 to 0.10000000000000009)."""
    assert float(frames.wrap_angle(a)) == a
    batch = np.array([a, a / 3, -a / 3])  # every entry in (-pi, pi]
    np.testing.assert_array_equal(frames.wrap_angle(batch), batch)


@pytest.mark.parametrize("bad", [math.nan, [0.0, math.nan], np.full((2, 3), math.nan)])
def test_wrap_angle_refuses_nan_naming_its_argument(bad: Any) -> None:
    with pytest.raises(NonFiniteError) as info:
        frames.wrap_angle(bad)
    assert info.value.argument == "a"


@settings(max_examples=200, deadline=None)
@given(a=st.floats(-1e6, 1e6))
def test_wrap_angle_matches_complex_argument(a: float) -> None:
    w = float(frames.wrap_angle(a))
    assert -math.pi < w <= math.pi
    # Independent: the argument of exp(i a), away from the branch cut.
    ref = float(np.angle(np.exp(1j * a)))
    assert math.cos(w - ref) == pytest.approx(1.0, abs=1e-9)


# ---------------------------------------------------------------------------
# Rigid transforms
# ---------------------------------------------------------------------------


@CHECK
@given(seed=seeds)
def test_compose_invert_apply_match_scipy_and_4x4(seed: int) -> None:
    rng = np.random.default_rng(seed)
    r_ab, r_bc = random_rotations(seed, 32), random_rotations(seed + 1, 32)
    t_ab, t_bc = rng.normal(size=(32, 3)), rng.normal(size=(32, 3))
    R_ac, t_ac = frames.compose(r_bc.as_matrix(), t_bc, r_ab.as_matrix(), t_ab)
    np.testing.assert_allclose(R_ac, (r_bc * r_ab).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(t_ac, r_bc.apply(t_ab) + t_bc, atol=1e-13)
    M_bc = np.stack([homogeneous(R, t) for R, t in zip(r_bc.as_matrix(), t_bc, strict=True)])
    M_ab = np.stack([homogeneous(R, t) for R, t in zip(r_ab.as_matrix(), t_ab, strict=True)])
    M = np.einsum("nij,njk->nik", M_bc, M_ab)
    np.testing.assert_allclose(frames.to_matrix(R_ac, t_ac), M, atol=1e-13)
    R_ba, t_ba = frames.invert(r_ab.as_matrix(), t_ab)
    np.testing.assert_allclose(R_ba, r_ab.inv().as_matrix(), atol=1e-15)
    inv4 = np.linalg.inv(frames.to_matrix(r_ab.as_matrix(), t_ab))
    np.testing.assert_allclose(t_ba, inv4[:, :3, 3], atol=1e-12)
    pts = rng.normal(size=(32, 3))
    np.testing.assert_allclose(
        frames.apply(r_ab.as_matrix(), t_ab, pts), r_ab.apply(pts) + t_ab, atol=1e-13
    )
    # One transform, many points: the BLAS path.
    R0, t0 = r_ab.as_matrix()[0], t_ab[0]
    np.testing.assert_allclose(frames.apply(R0, t0, pts), r_ab[0].apply(pts) + t0, atol=1e-13)


def test_compose_order_is_outer_first() -> None:
    # Hand: a -> b translates by (1, 0, 0); b -> c rotates 90 deg about z.
    _, t_ac = frames.compose(rot_z(math.pi / 2), np.zeros(3), np.eye(3), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(t_ac, [0.0, 1.0, 0.0], atol=1e-15)  # R_b_c (t_a_b) + 0
    _, t_wrong = frames.compose(np.eye(3), [1.0, 0.0, 0.0], rot_z(math.pi / 2), np.zeros(3))
    np.testing.assert_allclose(t_wrong, [1.0, 0.0, 0.0])  # the other order differs


def test_compose_broadcasts_and_reports_mismatch() -> None:
    R = random_rotations(1, 4).as_matrix()
    R_ac, t_ac = frames.compose(np.eye(3), np.zeros(3), R, np.zeros((4, 3)))
    assert R_ac.shape == (4, 3, 3) and t_ac.shape == (4, 3)
    with pytest.raises(ShapeError):
        frames.compose(R[:2], np.zeros((2, 3)), R, np.zeros((4, 3)))


def test_from_matrix_validates() -> None:
    M = frames.to_matrix(rot_z(0.3), [1.0, 2.0, 3.0])
    R, t = frames.from_matrix(M)
    np.testing.assert_allclose(R, rot_z(0.3))
    np.testing.assert_allclose(t, [1.0, 2.0, 3.0])
    bad = M.copy()
    bad[3, 0] = 0.5
    with pytest.raises(InvalidArgumentError) as info:
        frames.from_matrix(bad)
    assert info.value.argument == "M"
    bad = M.copy()
    bad[:3, :3] *= 1.1
    with pytest.raises(NotARotationError) as info2:
        frames.from_matrix(bad)
    assert info2.value.argument == "M"


def test_validate_rotation_agrees_with_as_rotation() -> None:
    rng = np.random.default_rng(5)
    good = random_rotations(5, 10).as_matrix()
    np.testing.assert_array_equal(frames.validate_rotation(good), good)
    for perturb in (1e-7, 1e-5):
        R = good + perturb * rng.normal(size=good.shape)
        try:
            as_rotation(R, "R")
            expected_ok = True
        except NotARotationError:
            expected_ok = False
        if expected_ok:
            frames.validate_rotation(R, "R")
        else:
            with pytest.raises(NotARotationError) as info:
                frames.validate_rotation(R, "R")
            assert info.value.argument == "R"
    with pytest.raises(NotARotationError):
        frames.validate_rotation(np.diag([1.0, 1.0, -1.0]))  # a reflection
    assert frames.validate_rotation(np.zeros((0, 3, 3))).shape == (0, 3, 3)


def test_transform_class() -> None:
    h = math.sqrt(0.5)
    T_ab = frames.Transform.from_quaternion([0, 0, h, h], [1.0, 0.0, 0.0])
    T_bc = frames.Transform(rot_z(-math.pi / 2), np.array([0.0, 0.0, 2.0]))
    np.testing.assert_allclose(T_ab.apply([1.0, 0.0, 0.0]), [1.0, 1.0, 0.0], atol=1e-15)
    T_ac = T_bc @ T_ab
    np.testing.assert_allclose(T_ac.as_matrix(), T_bc.as_matrix() @ T_ab.as_matrix(), atol=1e-15)
    np.testing.assert_allclose((T_ab @ T_ab.inv()).as_matrix(), np.eye(4), atol=1e-15)
    np.testing.assert_allclose(T_ab.as_quaternion(), [0, 0, h, h], atol=1e-15)
    np.testing.assert_allclose(frames.Transform.identity().as_matrix(), np.eye(4))
    np.testing.assert_allclose(
        frames.Transform.from_matrix(T_ac.as_matrix()).rotation, T_ac.rotation
    )
    np.testing.assert_allclose(
        frames.Transform.from_rpy([0, 0, 0.2], [0, 0, 0]).as_rpy(), [0, 0, 0.2], atol=1e-15
    )
    with pytest.raises(ValueError, match="read-only"):
        T_ab.rotation[0, 0] = 2.0
    with pytest.raises(AttributeError):
        T_ab.rotation = np.eye(3)  # type: ignore[misc]
    with pytest.raises(NotARotationError) as info:
        frames.Transform(2 * np.eye(3), np.zeros(3))
    assert info.value.argument == "rotation"
    assert "Transform(" in repr(T_ab)


# ---------------------------------------------------------------------------
# The thesis chain (4.1.3) and the chapter-8 stationary case
# ---------------------------------------------------------------------------

RIG = thesis.camera_rig()
MARKERS = thesis.marker_map()
MOUNTS = {name: (m.R_c_v, m.t_c_v) for name, m in RIG.items()}
MARKER_POSES = {i: (m.R_t_w, m.t_t_w) for i, m in MARKERS.items()}

# Eq 8.1: the stationary vehicle at (65, 13, 0.35), roll = pitch = yaw = 0.
R_V_W = np.eye(3)
T_V_W = np.array([65.0, 13.0, 0.35])


def observe(
    camera_name: str, marker_id: int, R_v_w: np.ndarray = R_V_W, t_v_w: np.ndarray = T_V_W
) -> tuple[np.ndarray, np.ndarray]:
    """The marker pose in the camera frame from the truth, by 4x4 inversion (independent)."""
    M_c_v = homogeneous(*MOUNTS[camera_name])
    M_v_w = homogeneous(R_v_w, t_v_w)
    M_t_w = homogeneous(*MARKER_POSES[marker_id])
    M_t_c = np.linalg.inv(M_v_w @ M_c_v) @ M_t_w
    return M_t_c[:3, :3], M_t_c[:3, 3]


def test_thesis_stationary_case_right_camera_marker_5() -> None:
    # Chapter 8.1.1: the bottom marker is "perpendicular to the right camera". The right
    # camera (Table 7.4) looks along -y from (65, 12.05, 3.15); tag 5 (Table A.5) hangs on
    # the y = 0.5 wall at (75, 0.5, 3.5) facing +y.
    R_t_c, t_t_c = observe("right", 5)
    # Hand: the camera sits at (65, 13 - 0.95, 0.35 + 2.8) = (65, 12.05, 3.15) with camera
    # x = -world x, y = -world z (down), z = -world y; the tag is 10 m along +x, 0.35 m up and
    # 11.55 m along -y: (-10, -0.35, 11.55) in the camera frame.
    np.testing.assert_allclose(t_t_c, [-10.0, -0.35, 11.55], atol=1e-12)
    R_v_w, t_v_w = frames.vehicle_pose_from_marker(R_t_c, t_t_c, *MOUNTS["right"], *MARKER_POSES[5])
    np.testing.assert_allclose(R_v_w, R_V_W, atol=1e-15)
    np.testing.assert_allclose(t_v_w, T_V_W, atol=1e-12)
    est = frames.estimate_vehicle_pose(
        frames.MarkerObservation(5, "right", R_t_c, t_t_c), MOUNTS, MARKER_POSES
    )
    assert isinstance(est, frames.VehiclePoseEstimate)
    assert est.planar_angle == pytest.approx(0.0, abs=1e-12)  # perpendicular
    assert est.distance == pytest.approx(math.sqrt(10**2 + 0.35**2 + 11.55**2))
    np.testing.assert_allclose(est.t_v_w, T_V_W, atol=1e-12)
    np.testing.assert_allclose(frames.matrix_to_rpy(est.R_v_w), [0, 0, 0], atol=1e-15)


def test_thesis_front_camera_far_wall_is_rejected_by_distance() -> None:
    # Tag 24 at (91, 25, 3.5) is 28 m from the front camera: beyond the 20 m gate.
    obs = frames.MarkerObservation(24, "front", *observe("front", 24))
    out = frames.estimate_vehicle_pose(obs, MOUNTS, MARKER_POSES)
    assert isinstance(out, frames.GateRejection)
    assert out.gate == "distance" and out.failed == ("distance",)
    assert out.distance == pytest.approx(math.dist((65.75, 13.0, 3.15), (91.0, 25.0, 3.5)))
    assert out.max_distance == 20.0
    # With the gate opened it recovers the truth.
    est = frames.estimate_vehicle_pose(obs, MOUNTS, MARKER_POSES, max_distance=30.0)
    assert isinstance(est, frames.VehiclePoseEstimate)
    np.testing.assert_allclose(est.t_v_w, T_V_W, atol=1e-12)


@CHECK
@given(seed=seeds, cam=st.sampled_from(sorted(MOUNTS)), tag=st.sampled_from(sorted(MARKERS)))
def test_chain_recovers_truth_and_matches_4x4(seed: int, cam: str, tag: int) -> None:
    rng = np.random.default_rng(seed)
    R_v_w = Rotation.from_euler(
        "xyz", [rng.normal(0, 0.05), rng.normal(0, 0.05), rng.uniform(-math.pi, math.pi)]
    ).as_matrix()
    t_v_w = np.array([rng.uniform(60, 110), rng.uniform(0, 110), 0.35])
    R_t_c, t_t_c = observe(cam, tag, R_v_w, t_v_w)
    # Step by step (eqs 4.4-4.10) against 4x4 algebra.
    R_v_c, t_v_c = frames.vehicle_in_camera(*MOUNTS[cam])
    np.testing.assert_allclose(
        homogeneous(R_v_c, t_v_c), np.linalg.inv(homogeneous(*MOUNTS[cam])), atol=1e-14
    )
    R_v_t, t_v_t = frames.vehicle_in_marker(R_t_c, t_t_c, R_v_c, t_v_c)
    np.testing.assert_allclose(
        homogeneous(R_v_t, t_v_t),
        np.linalg.inv(homogeneous(R_t_c, t_t_c)) @ homogeneous(R_v_c, t_v_c),
        atol=1e-11,
    )
    R_out, t_out = frames.vehicle_in_world(*MARKER_POSES[tag], R_v_t, t_v_t)
    np.testing.assert_allclose(R_out, R_v_w, atol=1e-12)
    np.testing.assert_allclose(t_out, t_v_w, atol=1e-10)


def test_printed_chain_is_wrong() -> None:
    # Eqs 4.4, 4.6-4.8 as printed (no minus, a sum, reversed product) miss the truth.
    R_t_c, t_t_c = observe("right", 5)
    R_c_v, t_c_v = MOUNTS["right"]
    R_t_w, t_t_w = MARKER_POSES[5]
    t_v_c_printed = R_c_v.T @ t_c_v  # eq 4.4
    t_v_t_printed = R_t_c.T @ (t_t_c + t_v_c_printed)  # eqs 4.6-4.7
    R_v_t_printed = R_c_v.T @ R_t_c.T  # eq 4.8
    t_v_w_printed = t_t_w + R_t_w @ t_v_t_printed  # eq 4.9
    assert np.linalg.norm(t_v_w_printed - T_V_W) > 1.0
    assert np.max(np.abs(R_t_w @ R_v_t_printed - R_V_W)) > 0.5


def test_planar_angle_is_the_horizontal_angle_to_the_marker_normal() -> None:
    # Turn the vehicle by theta about z (vertical): the right camera's line of sight turns by
    # theta relative to tag 5's normal, and the planar angle is |theta|.
    # The 1 rad gate is probed at 1 -/+ 1e-9 rad, not at 1.0: the chain (4x4 inversion, asin)
    # recovers the angle only to a few 1e-16 rad, so theta = 1.0 comes out on either side of the
    # gate depending on the processor's rounding (0.9999999999999998 on AVX2). 1e-9 rad is far
    # above that rounding and far below anything physical (1 nm at 1 m).
    margin = 1e-9
    for theta in (-1.3, -0.43, 0.0, 0.2, 0.99, 1.0 - margin, 1.0 + margin, -1.0 - margin, 1.2):
        R_t_c, t_t_c = observe("right", 5, rot_z(theta), T_V_W)
        angle = float(frames.camera_planar_angle(R_t_c))
        assert angle == pytest.approx(abs(theta), abs=1e-12)
        # Listing B.1's computation: |pitch| of the camera orientation in the tag frame
        # (scipy's extrinsic xyz, independent of frames.matrix_to_rpy).
        pitch = Rotation.from_matrix(R_t_c.T).as_euler("xyz")[1]
        assert angle == pytest.approx(abs(pitch), abs=1e-12)
        out = frames.estimate_vehicle_pose(
            frames.MarkerObservation(5, "right", R_t_c, t_t_c), MOUNTS, MARKER_POSES
        )
        if abs(theta) < 1.0:
            assert isinstance(out, frames.VehiclePoseEstimate)
        else:
            assert isinstance(out, frames.GateRejection) and out.gate == "planar_angle"


def test_planar_angle_ignores_in_plane_marker_rotation() -> None:
    # Tags 12 and 14 (Table A.6) hang on the y = 24 wall facing -y, tag 12 turned by 90
    # degrees in its plane (its y axis horizontal); seen by the left camera (optical axis +y)
    # of a vehicle turned by 0.3 rad they give the same planar angle, 0.3.
    for tag in (12, 14):
        R_t_c, _ = observe("left", tag, rot_z(0.3), T_V_W)
        assert float(frames.camera_planar_angle(R_t_c)) == pytest.approx(0.3, abs=1e-12)
    assert not np.allclose(MARKER_POSES[12][0], MARKER_POSES[14][0])


def test_gate_limits_are_strict_and_both_reported() -> None:
    R_t_c, t_t_c = observe("right", 5, rot_z(0.5), T_V_W)
    obs = frames.MarkerObservation(5, "right", R_t_c, t_t_c)
    # Strictness needs a limit exactly equal to the measured value: take the values the function
    # itself reports for this observation (the same computation on the same input is
    # deterministic), not a recomputation here that may round differently.
    open_gates = frames.estimate_vehicle_pose(obs, MOUNTS, MARKER_POSES)
    assert isinstance(open_gates, frames.VehiclePoseEstimate)
    dist, angle = open_gates.distance, open_gates.planar_angle
    assert dist == pytest.approx(float(np.linalg.norm(t_t_c)), rel=1e-15)
    assert angle == pytest.approx(0.5, abs=1e-12)
    at_limit = frames.estimate_vehicle_pose(obs, MOUNTS, MARKER_POSES, max_distance=dist)
    assert isinstance(at_limit, frames.GateRejection) and at_limit.gate == "distance"
    both = frames.estimate_vehicle_pose(
        obs, MOUNTS, MARKER_POSES, max_planar_angle=angle, max_distance=1.0
    )
    assert isinstance(both, frames.GateRejection)
    assert both.gate == "planar_angle" and both.failed == ("planar_angle", "distance")
    assert both.planar_angle == pytest.approx(0.5)
    ok = frames.estimate_vehicle_pose(obs, MOUNTS, MARKER_POSES, max_distance=dist * (1 + 1e-9))
    assert isinstance(ok, frames.VehiclePoseEstimate)


def test_estimate_vehicle_pose_bad_inputs() -> None:
    R_t_c, t_t_c = observe("left", 12)
    with pytest.raises(InvalidArgumentError) as info:
        frames.estimate_vehicle_pose(
            frames.MarkerObservation(12, "rear", R_t_c, t_t_c), MOUNTS, MARKER_POSES
        )
    assert info.value.argument == "observation" and "rear" in info.value.problem
    with pytest.raises(InvalidArgumentError) as info:
        frames.estimate_vehicle_pose(
            frames.MarkerObservation(19, "left", R_t_c, t_t_c), MOUNTS, MARKER_POSES
        )  # there is no tag 19 (errata)
    assert info.value.argument == "observation" and "19" in info.value.problem
    obs = frames.MarkerObservation(12, "left", R_t_c, t_t_c)
    with pytest.raises(InvalidArgumentError) as info:
        frames.estimate_vehicle_pose(obs, MOUNTS, MARKER_POSES, max_planar_angle=0.0)
    assert info.value.argument == "max_planar_angle"
    with pytest.raises(NotARotationError) as info:
        frames.estimate_vehicle_pose(obs, {"left": (2 * np.eye(3), np.zeros(3))}, MARKER_POSES)
    assert info.value.argument == "camera_mounts"
    with pytest.raises(InvalidArgumentError) as info:
        frames.estimate_vehicle_pose(obs, MOUNTS, {12: "nope"})  # type: ignore[dict-item]
    assert info.value.argument == "marker_poses"
    with pytest.raises(InvalidArgumentError) as info:
        frames.estimate_vehicle_pose("obs", MOUNTS, MARKER_POSES)  # type: ignore[arg-type]
    assert info.value.argument == "observation"
    with pytest.raises(NotARotationError) as info:
        frames.MarkerObservation(1, "left", np.ones((3, 3)), np.zeros(3))
    assert info.value.argument == "R_t_c"
    with pytest.raises(InvalidArgumentError) as info:
        frames.MarkerObservation(True, "left", np.eye(3), np.zeros(3))
    assert info.value.argument == "marker_id"


# ---------------------------------------------------------------------------
# Frame graph
# ---------------------------------------------------------------------------


def test_rig_frame_graph_matches_chain() -> None:
    graph = frames.rig_frame_graph(MOUNTS, MARKER_POSES, (R_V_W, T_V_W))
    assert {"world", "vehicle", "camera/right", "marker/5"} <= set(graph.frames)
    R_t_c, t_t_c = graph.get("marker/5", "camera/right")
    exp_R, exp_t = observe("right", 5)
    np.testing.assert_allclose(R_t_c, exp_R, atol=1e-14)
    np.testing.assert_allclose(t_t_c, exp_t, atol=1e-12)
    assert graph.path("marker/5", "camera/right") == [
        "marker/5",
        "world",
        "vehicle",
        "camera/right",
    ]
    R, t = graph.get("vehicle", "world")
    np.testing.assert_allclose(t, T_V_W)
    R, t = graph.get("world", "world")
    np.testing.assert_array_equal(R, np.eye(3))
    T = graph.transform("camera/left", "camera/front")
    M = np.linalg.inv(homogeneous(*MOUNTS["front"])) @ homogeneous(*MOUNTS["left"])
    np.testing.assert_allclose(T.as_matrix(), M, atol=1e-14)


def test_frame_graph_errors() -> None:
    graph = frames.rig_frame_graph(MOUNTS, MARKER_POSES)  # no vehicle pose: two trees
    with pytest.raises(InvalidArgumentError) as info:
        graph.get("camera/right", "marker/5")
    assert info.value.argument == "target" and "not connected" in info.value.problem
    with pytest.raises(InvalidArgumentError) as info:
        graph.get("camera/rear", "vehicle")
    assert info.value.argument == "source"
    with pytest.raises(InvalidArgumentError) as info:
        graph.get("vehicle", "moon")
    assert info.value.argument == "target"
    with pytest.raises(InvalidArgumentError) as info:
        graph.add("camera/right", "camera/left", np.eye(3), np.zeros(3))  # would close a cycle
    assert info.value.argument == "target"
    with pytest.raises(InvalidArgumentError):
        graph.add("a", "a", np.eye(3), np.zeros(3))
    with pytest.raises(InvalidArgumentError) as info:
        graph.add("", "b", np.eye(3), np.zeros(3))
    assert info.value.argument == "source"
    with pytest.raises(NotARotationError) as info:
        graph.add("a", "b", np.ones((3, 3)), np.zeros(3))
    assert info.value.argument == "R"
    # Replacing an existing edge, from either direction, is allowed.
    graph.add("vehicle", "camera/right", np.eye(3), [0.0, 1.0, 0.0])
    np.testing.assert_allclose(graph.get("camera/right", "vehicle")[1], [0.0, -1.0, 0.0])


# ---------------------------------------------------------------------------
# Bad input and fuzzing
# ---------------------------------------------------------------------------

NOT_ROT = np.diag([1.0, -1.0, 1.0])
BAD_CALLS: list[tuple[str, Callable[[], Any], type[LocalizationError], str]] = [
    ("q shape", lambda: frames.quaternion_to_matrix([1, 0, 0]), ShapeError, "q"),
    ("q nan", lambda: frames.quaternion_to_matrix([np.nan, 0, 0, 1]), NonFiniteError, "q"),
    ("m2q", lambda: frames.matrix_to_quaternion(NOT_ROT), NotARotationError, "R"),
    ("m2q shape", lambda: frames.matrix_to_quaternion(np.eye(4)), ShapeError, "R"),
    ("rpy shape", lambda: frames.rpy_to_matrix([0, 0]), ShapeError, "rpy"),
    ("rpy2q inf", lambda: frames.rpy_to_quaternion([0, np.inf, 0]), NonFiniteError, "rpy"),
    ("m2rpy", lambda: frames.matrix_to_rpy(np.zeros((3, 3))), NotARotationError, "R"),
    ("q2rpy", lambda: frames.quaternion_to_rpy([0, 0, 0, 0]), InvalidArgumentError, "q"),
    (
        "compose R_b_c",
        lambda: frames.compose(NOT_ROT, np.zeros(3), np.eye(3), np.zeros(3)),
        NotARotationError,
        "R_b_c",
    ),
    (
        "compose t_a_b",
        lambda: frames.compose(np.eye(3), np.zeros(3), np.eye(3), [0, 0]),
        ShapeError,
        "t_a_b",
    ),
    ("invert", lambda: frames.invert(np.eye(3), [np.nan, 0, 0]), NonFiniteError, "t_a_b"),
    (
        "apply points",
        lambda: frames.apply(np.eye(3), np.zeros(3), np.ones((2, 2))),
        ShapeError,
        "points_a",
    ),
    ("to_matrix", lambda: frames.to_matrix(NOT_ROT, np.zeros(3)), NotARotationError, "R"),
    ("from_matrix", lambda: frames.from_matrix(np.eye(3)), ShapeError, "M"),
    (
        "vehicle_in_camera",
        lambda: frames.vehicle_in_camera(NOT_ROT, np.zeros(3)),
        NotARotationError,
        "R_c_v",
    ),
    (
        "vehicle_in_marker",
        lambda: frames.vehicle_in_marker(np.eye(3), np.zeros(3), NOT_ROT, np.zeros(3)),
        NotARotationError,
        "R_v_c",
    ),
    (
        "vehicle_in_world",
        lambda: frames.vehicle_in_world(np.eye(3), [0, 0, np.inf], np.eye(3), np.zeros(3)),
        NonFiniteError,
        "t_t_w",
    ),
    (
        "pose_from_marker",
        lambda: frames.vehicle_pose_from_marker(
            np.eye(3), np.zeros(3), np.eye(3), np.zeros(3), NOT_ROT, np.zeros(3)
        ),
        NotARotationError,
        "R_t_w",
    ),
    ("planar angle", lambda: frames.camera_planar_angle(NOT_ROT), NotARotationError, "R_t_c"),
    ("wrap", lambda: frames.wrap_angle("x"), InvalidArgumentError, "a"),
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


any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
wild = st.one_of(
    hnp.arrays(
        np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=4), elements=any_float
    ),
    hnp.arrays(
        np.float64,
        st.sampled_from([(3, 3), (2, 3, 3), (4,), (3,), (4, 4)]),
        elements=st.floats(-2, 2),
    ),
    st.sampled_from([np.eye(3), np.zeros(3), np.array([0, 0, 0, 1.0]), np.eye(4)]),
    st.none(),
    st.just("text"),
)

FUNCTIONS: list[tuple[str, Callable[..., Any]]] = [
    ("quaternion_to_matrix", lambda a, b, c: frames.quaternion_to_matrix(a)),
    ("matrix_to_quaternion", lambda a, b, c: frames.matrix_to_quaternion(a)),
    ("rpy_to_matrix", lambda a, b, c: frames.rpy_to_matrix(a)),
    ("matrix_to_rpy", lambda a, b, c: frames.matrix_to_rpy(a)),
    ("quaternion_to_rpy", lambda a, b, c: frames.quaternion_to_rpy(a)),
    ("rpy_to_quaternion", lambda a, b, c: frames.rpy_to_quaternion(a)),
    ("wrap_angle", lambda a, b, c: frames.wrap_angle(a)),
    ("validate_rotation", lambda a, b, c: frames.validate_rotation(a)),
    ("compose", lambda a, b, c: frames.compose(a, b, c, b)),
    ("invert", lambda a, b, c: frames.invert(a, b)),
    ("apply", lambda a, b, c: frames.apply(a, b, c)),
    ("to_matrix", lambda a, b, c: frames.to_matrix(a, b)),
    ("from_matrix", lambda a, b, c: frames.from_matrix(a)),
    ("Transform", lambda a, b, c: frames.Transform(a, b).inv().as_matrix()),
    ("vehicle_in_camera", lambda a, b, c: frames.vehicle_in_camera(a, b)),
    ("vehicle_in_marker", lambda a, b, c: frames.vehicle_in_marker(a, b, a, c)),
    ("vehicle_in_world", lambda a, b, c: frames.vehicle_in_world(a, b, a, c)),
    ("vehicle_pose_from_marker", lambda a, b, c: frames.vehicle_pose_from_marker(a, b, a, c, a, b)),
    ("camera_planar_angle", lambda a, b, c: frames.camera_planar_angle(a)),
    (
        "estimate_vehicle_pose",
        lambda a, b, c: frames.estimate_vehicle_pose(
            frames.MarkerObservation(0, "c", a, b), {"c": (a, c)}, {0: (a, b)}
        ),
    ),
    ("FrameGraph", lambda a, b, c: _graph_get(a, b, c)),
    ("FrameGraph names", lambda a, b, c: _graph_names(a, b)),
    (
        "rig_frame_graph",
        lambda a, b, c: frames.rig_frame_graph({"c": (a, b)}, {1: (a, c)}, (a, b)).get(
            "camera/c", "marker/1"
        ),
    ),
    ("listing_b1_quaternion_matrix", lambda a, b, c: frames.listing_b1_quaternion_matrix(a)),
    ("Transform.from_quaternion", lambda a, b, c: frames.Transform.from_quaternion(a, b).apply(c)),
    ("Transform.from_rpy", lambda a, b, c: frames.Transform.from_rpy(a, b).as_quaternion()),
    ("Transform.from_matrix", lambda a, b, c: frames.Transform.from_matrix(a).as_rpy()),
    ("MarkerObservation", lambda a, b, c: frames.MarkerObservation(a, b, a, c).t_t_c),
]


def _graph_names(a: Any, b: Any) -> Any:
    g = frames.FrameGraph()
    g.add(a, b, np.eye(3), np.zeros(3))
    return g.get(b, a)


def _graph_get(a: Any, b: Any, c: Any) -> Any:
    g = frames.FrameGraph()
    g.add("x", "y", a, b)
    g.add("y", "z", a, c)
    return g.get("z", "x")


def _arrays_in(result: Any) -> list[np.ndarray]:
    if isinstance(result, np.ndarray):
        return [result]
    if isinstance(result, tuple):
        return [x for r in result for x in _arrays_in(r)]
    if isinstance(result, frames.VehiclePoseEstimate):
        return [result.R_v_w, result.t_v_w, np.array([result.planar_angle, result.distance])]
    return []


@pytest.mark.parametrize(("name", "fn"), FUNCTIONS, ids=[f[0] for f in FUNCTIONS])
@FUZZ
@given(data=st.data())
def test_fuzz_only_typed_errors(name: str, fn: Callable[..., Any], data: st.DataObject) -> None:
    args = [data.draw(wild) for _ in range(3)]
    try:
        result = fn(*args)
    except LocalizationError:
        return
    for arr in _arrays_in(result):
        assert np.all(np.isfinite(arr)), name
