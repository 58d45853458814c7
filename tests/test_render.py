"""Tests of agvloc.simulation.data.render: the pyrender/OSMesa recipe, noise and lighting.

The central check measures the rendered black square's corners *from the image*
(rough quad from OpenCV's contour finder, then a least-squares line through
sub-pixel edge crossings on each side, corners as intersections of adjacent
lines) and compares them with the pinhole projection of the 3D corners
(thesis eqs 3.6-3.8). Stated tolerance: 0.1 px per corner. OSMesa renders
without anti-aliasing, so an edge's position is quantised to the pixel grid and
averages out only along slanted edges: the poses keep every edge >= 8 degrees
off the image axes.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from agvloc.reference.errors import InvalidArgumentError, NotARotationError, ShapeError
from agvloc.simulation.data.render import (
    MarkerQuad,
    MarkerRenderer,
    Panel,
    Scene,
    apply_illumination,
    black_square_cells,
    look_at,
    marker_pose_in_camera,
    project,
    sheet_cells,
    thesis_camera_model,
)

CORNER_TOLERANCE_PX = 0.1
R_FACING = np.diag([1.0, -1.0, -1.0])  # marker z towards a camera at the identity pose


def _rot(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]


def _measure_corners(gray: np.ndarray) -> np.ndarray:
    """Corners of the largest dark quadrilateral, by line fits to its edges (image only)."""
    mask = (gray < 128).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    contour = max(contours, key=cv2.contourArea)
    approx = cv2.approxPolyDP(contour, 0.02 * cv2.arcLength(contour, True), True).reshape(-1, 2)
    assert len(approx) == 4, "the black square was not found as a quadrilateral"
    rough = approx.astype(float)
    img = gray.astype(float)
    lines = []
    for i in range(4):
        a, b = rough[i], rough[(i + 1) % 4]
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        pts = []
        for s in np.linspace(0.2, 0.8, 60):
            p = a + s * (b - a)
            offs = np.linspace(-4.0, 4.0, 161)
            samples = p[None, :] + offs[:, None] * n[None, :]
            prof = map_coordinates(img, [samples[:, 1], samples[:, 0]], order=1, mode="nearest")
            # orient the profile dark -> bright
            if prof[0] > prof[-1]:
                prof, offs = prof[::-1], offs[::-1]
            k = np.nonzero((prof[:-1] < 127.5) & (prof[1:] >= 127.5))[0]
            if len(k) != 1:
                continue
            j = k[0]
            frac = (127.5 - prof[j]) / (prof[j + 1] - prof[j])
            pts.append(p + (offs[j] + frac * (offs[j + 1] - offs[j])) * n)
        pts_a = np.array(pts)
        centre = pts_a.mean(axis=0)
        _, _, vt = np.linalg.svd(pts_a - centre)
        lines.append((centre, vt[0]))
    corners = []
    for i in range(4):
        (c1, d1), (c2, d2) = lines[i - 1], lines[i]
        # c1 + s d1 = c2 + u d2
        s, _ = np.linalg.solve(np.column_stack([d1, -d2]), c2 - c1)
        corners.append(c1 + s * d1)
    return np.array(corners)


def _match(measured: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-corner distance after pairing each true corner with the nearest measured one."""
    d = np.linalg.norm(truth[:, None, :] - measured[None, :, :], axis=2)
    return d.min(axis=1)


@pytest.fixture(scope="module")
def renderer():
    with MarkerRenderer(thesis_camera_model()) as r:
        yield r


def _random_marker(rng: np.random.Generator, dictionary: str = "aruco_original") -> MarkerQuad:
    yaw = rng.uniform(-0.9, 0.9)
    pitch = rng.uniform(-0.5, 0.5)
    roll = (
        rng.choice([-1, 1]) * rng.uniform(np.radians(8), np.radians(37))
        + rng.integers(4) * np.pi / 2
    )
    r = R_FACING @ _rot((0, 1, 0), yaw) @ _rot((1, 0, 0), pitch) @ _rot((0, 0, 1), roll)
    t = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(2.0, 6.0)])
    return MarkerQuad(sheet_cells(dictionary, int(rng.integers(50))), 1.0, r, t)


@pytest.mark.parametrize("seed", range(6))
def test_rendered_corners_are_where_the_pinhole_model_puts_them(renderer, seed):
    rng = np.random.default_rng(seed)
    marker = _random_marker(rng)
    image = renderer.render(Scene([marker]), np.eye(3), np.zeros(3))
    truth = project(renderer.camera, marker.corners_world(), np.eye(3), np.zeros(3))
    measured = _measure_corners(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY))
    err = _match(measured, truth)
    assert err.max() < CORNER_TOLERANCE_PX, err


def test_gazebo_principal_point_shifts_the_image_by_one_pixel():
    rng = np.random.default_rng(42)
    marker = _random_marker(rng)
    measured = {}
    for convention in ("pixel_center", "gazebo"):
        cam = thesis_camera_model(convention)
        with MarkerRenderer(cam) as r:
            img = r.render(Scene([marker]), np.eye(3), np.zeros(3))
        measured[convention] = _measure_corners(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
        truth = project(cam, marker.corners_world(), np.eye(3), np.zeros(3))
        assert _match(measured[convention], truth).max() < CORNER_TOLERANCE_PX
    shift = measured["gazebo"] - measured["pixel_center"]
    np.testing.assert_allclose(shift, np.ones((4, 2)), atol=2 * CORNER_TOLERANCE_PX)


def test_thesis_camera_intrinsics_hand_worked():
    # f = 800 / (2 tan(1.3962634 / 2)) = 476.7014 px (errata, "Camera").
    cam = thesis_camera_model()
    assert cam.fx == pytest.approx(476.7014, abs=1e-4)
    assert (cam.cx, cam.cy) == (399.5, 399.5)
    assert thesis_camera_model("gazebo").cx == 400.5
    with pytest.raises(InvalidArgumentError) as exc:
        thesis_camera_model("centre")
    assert exc.value.argument == "principal_point"


@pytest.mark.parametrize("dictionary", ["aruco_original", "DICT_4X4_50"])
def test_opencv_reads_the_rendered_id_in_the_project_corner_order(renderer, dictionary):
    """Texture orientation (v = 1 on top, no mirror) checked by an independent decoder."""
    rng = np.random.default_rng(7)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(
            getattr(cv2.aruco, "DICT_" + dictionary.upper().removeprefix("DICT_"))
        ),
        params,
    )
    for marker_id in (0, 3, 17, 42):
        m = _random_marker(rng, dictionary)
        m = MarkerQuad(
            sheet_cells(dictionary, marker_id), m.side, m.R_marker_world, m.t_marker_world
        )
        img = renderer.render(Scene([m]), np.eye(3), np.zeros(3))
        corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
        assert ids is not None and list(np.ravel(ids)) == [marker_id]
        truth = project(renderer.camera, m.corners_world(), np.eye(3), np.zeros(3))
        # same order, not just the same set: TL, TR, BR, BL (a cell is >= 10 px here,
        # so a rotated order would be off by tens of pixels; 1 px allows for
        # OpenCV's own sub-pixel bias on aliased edges)
        assert np.linalg.norm(corners[0].reshape(4, 2) - truth, axis=1).max() < 1.0


def test_mirrored_marker_is_read_as_a_different_id(renderer):
    params = cv2.aruco.DetectorParameters()
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL), params
    )
    m = MarkerQuad(
        sheet_cells("aruco_original", 3, mirrored=True),
        1.0,
        R_FACING @ _rot((0, 0, 1), 0.2),
        np.array([0.0, 0.0, 3.0]),
    )
    _, ids, _ = det.detectMarkers(
        cv2.cvtColor(renderer.render(Scene([m]), np.eye(3), np.zeros(3)), cv2.COLOR_RGB2GRAY)
    )
    assert ids is None or 3 not in np.ravel(ids)


def test_alvar_texture_decodes_with_the_codec(renderer):
    """Sample the rendered ALVAR marker at the projected cell centres; decode with the codec."""
    from agvloc.reference.markers.codec import decode_cells

    for marker_id in (1, 5, 200):
        m = MarkerQuad(
            sheet_cells("alvar", marker_id),
            1.0,
            R_FACING @ _rot((0, 1, 0), 0.4) @ _rot((0, 0, 1), 0.25),
            np.array([0.2, -0.1, 3.5]),
        )
        gray = cv2.cvtColor(renderer.render(Scene([m]), np.eye(3), np.zeros(3)), cv2.COLOR_RGB2GRAY)
        e = m.side
        centres = [
            [-e / 2 + (i + 0.5) * e / 9, e / 2 - (j + 0.5) * e / 9, 0.0]
            for j in range(2, 7)
            for i in range(2, 7)
        ]
        world = np.array(centres) @ m.R_marker_world.T + m.t_marker_world
        uv = project(renderer.camera, world, np.eye(3), np.zeros(3))
        values = gray[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
        content = (values < 128).astype(np.uint8).reshape(5, 5)
        result = decode_cells(content)
        assert result.marker_id == marker_id
        assert result.orientation == 0


def test_panels_render_their_flat_colour_and_occlude(renderer):
    m = MarkerQuad(black_square_cells(9, "black"), 1.0, R_FACING, np.array([0.0, 0.0, 4.0]))
    occluder = Panel(0.5, 3.0, R_FACING, np.array([0.0, 0.0, 3.9]), color=(0.25, 0.25, 0.25))
    img = renderer.render(Scene([m], [occluder], background=0.75), np.eye(3), np.zeros(3))
    assert tuple(img[399, 399]) == (64, 64, 64)  # round(0.25 * 255)
    assert tuple(img[5, 5]) == (191, 191, 191)  # background 0.75
    # the marker is black where the occluder does not cover it
    u = round(399.5 + 0.4 / 4.0 * renderer.camera.fx)
    assert tuple(img[399, u]) == (0, 0, 0)


def test_motion_blur_of_a_still_camera_is_the_still_frame(renderer):
    m = MarkerQuad(
        sheet_cells("alvar", 9), 1.0, R_FACING @ _rot((0, 0, 1), 0.3), np.array([0, 0, 3.0])
    )
    scene = Scene([m], background=1.0)
    still = renderer.render(scene, np.eye(3), np.zeros(3))
    same = renderer.render_motion_blur(scene, [(np.eye(3), np.zeros(3))] * 3)
    np.testing.assert_array_equal(still, same)
    pan = [(_rot((0, 1, 0), a), np.zeros(3)) for a in np.linspace(-0.01, 0.01, 7)]
    blurred = renderer.render_motion_blur(scene, pan)

    # a +-4.8 px pan smears every edge over ~10 px: many more intermediate grey
    # levels than the still frame has (those come only from mipmapped edges)
    def levels(im: np.ndarray) -> int:
        return int(np.count_nonzero((im > 20) & (im < 235)))

    assert levels(blurred) > 3 * max(levels(still), 1)


# --------------------------------------------------------------------------- lighting (the camera
# noise is agvloc.reference.markers.synthetic.add_pixel_noise: tests/test_markers_synthetic.py)


def test_illumination_hand_worked():
    img = np.full((3, 5), 200, np.uint8)
    np.testing.assert_array_equal(apply_illumination(img, gain=0.5), np.full((3, 5), 100))
    np.testing.assert_array_equal(
        apply_illumination(img, gain=0.5, offset=0.2), np.full((3, 5), 151)
    )  # 0.2*255 + 100 = 151
    ramp = apply_illumination(img, gradient=(0.5, 0.0))
    np.testing.assert_array_equal(ramp[0], [100, 150, 200, 250, 255])  # clipped at 1
    # a hard shadow edge: columns u < 2 (n = (1, 0), c = 1.5) get gain 0.25
    shade = apply_illumination(img, shadow=(1.0, 0.0, 1.5, 0.25))
    np.testing.assert_array_equal(shade[1], [50, 50, 200, 200, 200])
    with pytest.raises(InvalidArgumentError) as exc:
        apply_illumination(img, gradient=(2.0, 0.0))
    assert exc.value.argument == "gradient"


# --------------------------------------------------------------------------- bad input


def test_bad_poses_and_shapes_are_named():
    cells = sheet_cells("alvar", 0)
    with pytest.raises(NotARotationError) as rot_exc:
        MarkerQuad(cells, 1.0, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    assert rot_exc.value.argument == "R_marker_world"
    with pytest.raises(InvalidArgumentError) as exc:
        MarkerQuad(cells, 0.0, np.eye(3), np.zeros(3))
    assert exc.value.argument == "side"
    with pytest.raises(ShapeError) as exc:
        MarkerQuad(cells, 1.0, np.eye(3), np.zeros(2))
    assert exc.value.argument == "t_marker_world"
    with pytest.raises(ShapeError) as exc:
        MarkerQuad(np.ones((3, 4), np.uint8), 1.0, np.eye(3), np.zeros(3))
    assert exc.value.argument == "cells"
    with pytest.raises(InvalidArgumentError) as exc:
        sheet_cells("aruco_original", 1024)
    assert exc.value.argument == "marker_id"
    with pytest.raises(InvalidArgumentError) as exc:
        sheet_cells("nope", 1)
    assert exc.value.argument == "dictionary"
    with pytest.raises(InvalidArgumentError) as exc:
        project(thesis_camera_model(), [[0.0, 0.0, -1.0]], np.eye(3), np.zeros(3))
    assert exc.value.argument == "points_world"
    with pytest.raises(InvalidArgumentError) as exc:
        look_at([0, 0, 0], [0, 0, 5], up=[0, 0, 1])
    assert exc.value.argument == "up"


def test_marker_pose_in_camera_against_projection():
    """The chained pose reproduces the world projection (frames chaining, errata 4.4-4.8)."""
    rng = np.random.default_rng(11)
    r_cam, t_cam = look_at([1.0, 2.0, 1.5], [4.0, 6.0, 2.0])
    m = MarkerQuad(
        sheet_cells("alvar", 3), 0.7, _rot((0.3, 0.5, 0.8), 1.1), np.array([4.0, 6.0, 2.0])
    )
    r_mc, t_mc = marker_pose_in_camera(m, r_cam, t_cam)
    p_marker = rng.uniform(-0.3, 0.3, (5, 3))
    uv_chain = (p_marker @ r_mc.T + t_mc) @ thesis_camera_model().K.T
    uv_chain = uv_chain[:, :2] / uv_chain[:, 2:]
    uv_world = project(
        thesis_camera_model(), p_marker @ m.R_marker_world.T + m.t_marker_world, r_cam, t_cam
    )
    np.testing.assert_allclose(uv_chain, uv_world, atol=1e-9)
    # independent check against OpenCV's projectPoints
    K = thesis_camera_model().K
    uv_cv, _ = cv2.projectPoints(p_marker, cv2.Rodrigues(r_mc)[0], t_mc, K, None)
    np.testing.assert_allclose(uv_cv.reshape(-1, 2), uv_world, atol=1e-6)


def test_sheet_cells_mirrored_must_be_a_bool():
    with pytest.raises(InvalidArgumentError) as exc:
        sheet_cells("alvar", 1, mirrored="yes")  # type: ignore[arg-type]
    assert exc.value.argument == "mirrored"
