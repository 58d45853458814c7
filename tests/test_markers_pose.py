"""Marker pose (IPPE square) and the vehicle pose through the frame chain.

Independent references: exact projections of known poses through
agvloc.reference.camera's pinhole model (written separately); OpenCV's iterative
PnP (what ar_track_alvar ran) on the same corners; agvloc.reference.frames's chain
(eqs 4.4-4.10 corrected) against a direct 4x4 composition; the thesis's
marker map and camera rig (agvloc.fixtures.thesis, Tables A.5-A.6 and 7.4).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from agvloc.reference import frames
from agvloc.reference.camera import project_points, thesis_camera
from agvloc.reference.errors import DegenerateGeometryError, InvalidArgumentError, ShapeError
from agvloc.reference.markers.detector import Detection, detect_markers
from agvloc.reference.markers.pose import (
    estimate_marker_pose,
    marker_object_points,
    observations_from_detections,
    vehicle_poses_from_detections,
)
from agvloc.reference.markers.synthetic import add_pixel_noise, draw_marker, marker_corners_in_image

K = thesis_camera("pixel_center").matrix
#: A marker facing the camera squarely: marker x = camera x, marker y = -camera y
#: (up), marker z = -camera z (towards the camera).
FACING = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def rot_angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))


def pose(yaw: float, pitch: float, t: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    return frames.rpy_to_matrix([pitch, yaw, 0.0]) @ FACING, np.array(t, dtype=float)


def test_object_points_order() -> None:
    pts = marker_object_points(2.0)
    assert pts.tolist() == [[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]]


def test_corners_from_reference_camera_projection() -> None:
    r, t = pose(0.4, 0.1, (0.5, -0.3, 4.0))
    ours = marker_corners_in_image(K, r, t, 1.0)
    world = marker_object_points(1.0)
    ref = project_points(world, K, r, t)  # agvloc.reference.camera: eqs 3.6-3.8 with depth division
    assert np.allclose(ours, ref, atol=1e-9)


@pytest.mark.parametrize(
    ("yaw", "pitch", "t"),
    [
        (0.0, 0.0, (0.0, 0.0, 3.0)),
        (0.5, 0.0, (0.4, 0.2, 5.0)),
        (-0.9, 0.2, (-1.0, 0.5, 8.0)),
        (0.2, -0.4, (0.1, -0.2, 2.0)),
        (1.2, 0.0, (2.0, 0.0, 12.0)),
    ],
)
def test_exact_corners_give_the_exact_pose(
    yaw: float, pitch: float, t: tuple[float, float, float]
) -> None:
    r, tt = pose(yaw, pitch, t)
    corners = marker_corners_in_image(K, r, tt, 1.0)
    p = estimate_marker_pose(corners, 1.0, K)
    assert np.allclose(p.R_t_c, r, atol=1e-9) and np.allclose(p.t_t_c, tt, atol=1e-8)
    assert p.reprojection_error < 1e-8 and not p.ambiguous
    # ar_track_alvar's solver (iterative PnP) agrees on exact corners.
    ok, rvec, tvec = cv2.solvePnP(
        marker_object_points(1.0), corners, K, None, flags=cv2.SOLVEPNP_ITERATIVE
    )
    assert ok and np.allclose(tvec.reshape(3), tt, atol=1e-6)
    assert np.allclose(cv2.Rodrigues(rvec)[0], r, atol=1e-6)
    assert p.distance == pytest.approx(float(np.linalg.norm(tt)))
    q = p.quaternion
    assert np.allclose(frames.quaternion_to_matrix(q), r, atol=1e-8)


def test_small_frontal_marker_reports_the_ambiguity() -> None:
    r, t = pose(0.05, 0.0, (0.0, 0.0, 20.0))  # about 24 px, nearly square-on
    corners = marker_corners_in_image(K, r, t, 1.0)
    rng = np.random.default_rng(0)
    p = estimate_marker_pose(corners + rng.normal(0, 0.2, (4, 2)), 1.0, K)
    assert p.ambiguous and p.alternative is not None
    # Position is still good although orientation is not determined.
    assert np.linalg.norm(p.t_t_c - t) < 0.02 * np.linalg.norm(t)


def test_large_oblique_marker_is_not_ambiguous() -> None:
    r, t = pose(0.7, 0.0, (0.3, 0.0, 3.0))
    corners = marker_corners_in_image(K, r, t, 1.0)
    rng = np.random.default_rng(1)
    p = estimate_marker_pose(corners + rng.normal(0, 0.05, (4, 2)), 1.0, K)
    assert not p.ambiguous and rot_angle(p.R_t_c, r) < np.radians(0.5)


def test_marker_seen_from_behind_or_in_wrong_order_is_degenerate() -> None:
    r, t = pose(0.3, 0.0, (0.0, 0.0, 3.0))
    corners = marker_corners_in_image(K, r, t, 1.0)
    for bad in (corners[::-1], corners[[0, 2, 1, 3]]):
        with pytest.raises(DegenerateGeometryError) as err:
            estimate_marker_pose(bad, 1.0, K)
        assert err.value.argument == "corners"


def test_bad_pose_inputs() -> None:
    corners = marker_corners_in_image(K, FACING, np.array([0, 0, 3.0]), 1.0)
    with pytest.raises(ShapeError):
        estimate_marker_pose(corners[:3], 1.0, K)
    with pytest.raises(InvalidArgumentError) as err:
        estimate_marker_pose(corners, -1.0, K)
    assert err.value.argument == "marker_size"
    with pytest.raises(InvalidArgumentError) as err:
        estimate_marker_pose(corners, 1.0, np.eye(3) * -1)
    assert err.value.argument == "camera_matrix"
    with pytest.raises(InvalidArgumentError):
        estimate_marker_pose(np.full((4, 2), np.nan), 1.0, K)


@pytest.mark.parametrize(("yaw", "dist"), [(0.0, 3.0), (0.6, 6.0), (-0.9, 4.0), (0.3, 10.0)])
def test_detected_marker_position_within_one_percent(yaw: float, dist: float) -> None:
    r, t = pose(yaw, 0.0, (0.2, 0.3, dist))
    corners = marker_corners_in_image(K, r, t, 1.0)
    img = add_pixel_noise(draw_marker(np.full((800, 800), 128.0), 11, corners), rng=2)
    dets = detect_markers(img)
    assert [d.marker_id for d in dets] == [11]
    p = estimate_marker_pose(dets[0].corners, 1.0, K)
    assert np.linalg.norm(p.t_t_c - t) < 0.01 * dist
    if not p.ambiguous:
        assert rot_angle(p.R_t_c, r) < np.radians(2.0)


def test_vehicle_pose_through_the_chain_matches_direct_composition() -> None:
    from agvloc.fixtures.thesis import camera_rig, marker_map

    rig = camera_rig()
    markers = marker_map()
    mounts = {name: (m.R_c_v, m.t_c_v) for name, m in rig.items()}
    surveyed = {mid: (m.R_t_w, m.t_t_w) for mid, m in markers.items()}
    cam = sorted(rig)[0]
    mid = 4
    # Put the vehicle where the chosen camera sees marker 4 squarely from 5 m.
    r_t_c, t_t_c = pose(0.2, 0.0, (0.3, 0.1, 5.0))
    r_c_v, t_c_v = mounts[cam]
    r_t_w, t_t_w = surveyed[mid]
    m_t_c = frames.to_matrix(r_t_c, t_t_c)
    m_c_v = frames.to_matrix(r_c_v, t_c_v)
    m_t_w = frames.to_matrix(r_t_w, t_t_w)
    m_v_w = m_t_w @ np.linalg.inv(m_t_c) @ np.linalg.inv(m_c_v)
    corners = marker_corners_in_image(K, r_t_c, t_t_c, markers[mid].size)
    det = Detection(mid, corners, "alvar")
    results = vehicle_poses_from_detections(
        {cam: [det, Detection(99, corners, "alvar")]}, K, mounts, surveyed, markers[mid].size
    )
    assert len(results) == 1  # id 99 is not in the map
    est = results[0]
    assert isinstance(est, frames.VehiclePoseEstimate)
    assert np.allclose(est.t_v_w, m_v_w[:3, 3], atol=1e-6)
    assert np.allclose(est.R_v_w, m_v_w[:3, :3], atol=1e-9)
    obs = observations_from_detections([det], cam, {mid: 1.0}, K)
    assert obs[0].marker_id == mid and np.allclose(obs[0].t_t_c, t_t_c, atol=1e-8)
    with pytest.raises(InvalidArgumentError):
        observations_from_detections([det], cam, {mid + 1: 1.0}, K)


def test_chapter8_gates_reject_far_and_oblique_markers() -> None:
    mounts = {"front": (np.eye(3), np.zeros(3))}
    surveyed = {3: (np.eye(3), np.zeros(3))}
    far = Detection(3, marker_corners_in_image(K, *pose(0.0, 0.0, (0, 0, 21.0)), 1.0), "alvar")
    oblique = Detection(3, marker_corners_in_image(K, *pose(1.1, 0.0, (0, 0, 5.0)), 1.0), "alvar")
    res = vehicle_poses_from_detections({"front": [far, oblique]}, K, mounts, surveyed, 1.0)
    gates = sorted(r.gate for r in res if isinstance(r, frames.GateRejection))
    assert gates == ["distance", "planar_angle"]


def test_square_on_view_where_opencv_ippe_square_gives_nan() -> None:
    # A configuration from the golden sweeps (1 m, square-on) on which
    # cv2.SOLVEPNP_IPPE_SQUARE returns NaN in OpenCV 5.1: the fallback must
    # give the finite pose.
    corners = np.array(
        [
            [437.08214051267197, 64.59397708746157],
            [734.4060229125382, 437.0821405126718],
            [361.9178594873275, 734.4060229125382],
            [64.59397708746133, 361.917859487328],
        ]
    )
    p = estimate_marker_pose(corners, 1.0, K)
    assert np.all(np.isfinite(p.R_t_c)) and np.all(np.isfinite(p.t_t_c))
    assert p.t_t_c[2] == pytest.approx(1.0, abs=0.01)
    assert p.reprojection_error < 1e-3
