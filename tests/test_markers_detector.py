"""The reference detector, stage by stage and end to end, on synthetic frames with known corners.

Ground truth comes from agvloc.reference.markers.synthetic, which draws markers by
inverse mapping with a box filter (no texture resampling), independently of
the detector; cv2.aruco's ArucoDetector (CORNER_REFINE_SUBPIX) runs on the
same frames as the peer for ids and corner accuracy.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.markers.codec import alvar_cells, mirror_id
from agvloc.reference.markers.detector import (
    Detection,
    DetectorParams,
    binarize,
    classify_cells,
    detect_markers,
    detect_markers_in_files,
    find_quads,
    order_corners,
    read_image_file,
    refine_corners_edges,
    sample_cells,
    square_to_quad,
    to_gray,
)
from agvloc.reference.markers.dictionaries import get_dictionary
from agvloc.reference.markers.synthetic import add_pixel_noise, draw_cells, draw_marker

SIZE = (800, 800)


def square(centre: tuple[float, float], side: float, angle: float = 0.0) -> np.ndarray:
    base = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * side / 2
    c, s = np.cos(angle), np.sin(angle)
    return base @ np.array([[c, -s], [s, c]]).T + np.asarray(centre)


def random_quad(
    rng: np.random.Generator, side_range: tuple[float, float] = (30, 250)
) -> np.ndarray:
    side = rng.uniform(*side_range)
    q = square(tuple(rng.uniform(side, 800 - side, 2)), side, rng.uniform(0, 2 * np.pi))
    return q + rng.normal(0, 0.07 * side, (4, 2))  # perspective-like distortion


def frame(
    markers: list[tuple[int, np.ndarray]],
    dictionary: str = "alvar",
    *,
    background: float = 128.0,
    noise: float = 0.007,
    seed: int = 0,
) -> np.ndarray:
    img = np.full(SIZE, background)
    for mid, corners in markers:
        img = draw_marker(img, mid, corners, dictionary=dictionary)
    return add_pixel_noise(img, noise, rng=seed)


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=1))))


def aruco(dictionary: int) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)


# --------------------------------------------------------------------------- stages


def test_to_gray_matches_luma_formula() -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    luma = rgb @ np.array([0.299, 0.587, 0.114])
    assert np.max(np.abs(to_gray(rgb).astype(float) - luma)) <= 0.51
    rgba = np.dstack([rgb, np.full((20, 30), 7, np.uint8)])
    assert np.array_equal(to_gray(rgba), to_gray(rgb))
    grey = rgb[..., 0]
    assert np.array_equal(to_gray(grey), grey) and np.array_equal(to_gray(grey[..., None]), grey)


@pytest.mark.parametrize(
    ("image", "error"),
    [
        (np.zeros((10, 10), np.float32), InvalidArgumentError),
        (np.zeros((10, 10), np.uint16), InvalidArgumentError),
        (np.zeros((10, 10, 2), np.uint8), ShapeError),
        (np.zeros((2, 10, 10, 3), np.uint8), ShapeError),
        (np.zeros((0, 10), np.uint8), InvalidArgumentError),
    ],
)
def test_bad_images_are_named(image: np.ndarray, error: type[InvalidArgumentError]) -> None:
    with pytest.raises(error) as err:
        detect_markers(image)
    assert err.value.argument == "image"


def test_otsu_threshold_matches_between_class_variance() -> None:
    rng = np.random.default_rng(1)
    img = (
        np.clip(np.concatenate([rng.normal(60, 12, 3000), rng.normal(180, 20, 5000)]), 0, 255)
        .astype(np.uint8)
        .reshape(80, 100)
    )
    hist = np.bincount(img.reshape(-1), minlength=256).astype(float)
    p = hist / hist.sum()
    levels = np.arange(256)
    best, t_best = -1.0, 0
    for t in range(256):  # a pixel is dark when <= t (OpenCV's convention)
        w0, w1 = p[: t + 1].sum(), p[t + 1 :].sum()
        if w0 == 0 or w1 == 0:
            continue
        m0 = (p[: t + 1] * levels[: t + 1]).sum() / w0
        m1 = (p[t + 1 :] * levels[t + 1 :]).sum() / w1
        var = w0 * w1 * (m0 - m1) ** 2
        if var > best:
            best, t_best = var, t
    assert np.array_equal(binarize(img, "otsu") == 255, img <= t_best)


def test_adaptive_binarize_marks_dark_pixels() -> None:
    img = np.full((50, 50), 200, np.uint8)
    img[20:30, 20:30] = 40
    out = binarize(img, "adaptive", block=23, offset=7)
    assert out[25, 21] == 255 and out[5, 5] == 0
    with pytest.raises(InvalidArgumentError):
        binarize(img, "adaptive", block=4)


def test_square_to_quad_equals_get_perspective_transform() -> None:
    rng = np.random.default_rng(2)
    quads = np.stack([random_quad(rng) for _ in range(20)])
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float32)
    ours = square_to_quad(quads)
    for q, h in zip(quads, ours, strict=True):
        ref = cv2.getPerspectiveTransform(unit, q.astype(np.float32))
        assert np.allclose(h / h[2, 2], ref / ref[2, 2], atol=1e-6 * np.abs(ref).max())


def test_find_quads_returns_clockwise_corners_of_a_dark_quad() -> None:
    quad = np.array([[300.0, 210.0], [520.0, 260.0], [480.0, 500.0], [280.0, 430.0]])
    img = add_pixel_noise(
        draw_cells(np.full(SIZE, 220.0), np.ones((1, 1), np.uint8), quad, quiet_zone_cells=0), rng=0
    )
    found = find_quads(binarize(img, "otsu"))
    assert found.shape[0] >= 1
    q = found[np.argmax([abs(cv2.contourArea(f.astype(np.float32))) for f in found])]
    start = int(np.argmin(np.linalg.norm(q - quad[0], axis=1)))
    assert np.max(np.linalg.norm(np.roll(q, -start, axis=0) - quad, axis=1)) < 1.5


def test_sample_and_classify_read_the_cells() -> None:
    quad = square((400, 400), 180, 0.3)
    dct = get_dictionary("alvar")
    img = frame([(77, quad)])
    means = sample_cells(img, quad, dct.grid_size)
    assert means.shape == (11, 11)
    content, _unc, verdict, _lev = classify_cells(means, dct.border_cells)
    assert str(verdict) == "ok"
    assert np.array_equal(content, alvar_cells(77)[2:7, 2:7])
    batch = sample_cells(img, np.stack([quad, quad]), dct.grid_size)
    assert batch.shape == (2, 11, 11) and np.allclose(batch[1], means)


def test_classify_rejects_blank_and_black_squares() -> None:
    quad = square((400, 400), 180)
    dct = get_dictionary("alvar")
    grey = np.full(SIZE, 128, np.uint8)
    assert str(classify_cells(sample_cells(grey, quad, 9), 2).verdict) == "contrast"
    black = add_pixel_noise(
        draw_cells(np.full(SIZE, 128.0), np.ones((9, 9), np.uint8), quad), rng=0
    )
    assert str(classify_cells(sample_cells(black, quad, dct.grid_size), 2).verdict) == "changes"
    ring = np.ones((9, 9), np.uint8)
    ring[1:8, 0] = ring[1:8, 8] = 0  # 14 of the 32 border cells white
    broken = add_pixel_noise(draw_cells(np.full(SIZE, 128.0), ring, quad), rng=0)
    assert str(classify_cells(sample_cells(broken, quad, 9), 2).verdict) == "border"


def test_order_corners_follows_the_orientation() -> None:
    quad = np.arange(8, dtype=float).reshape(4, 2)
    assert np.array_equal(order_corners(quad, 0), quad)
    assert np.array_equal(order_corners(quad, 1), quad[[3, 0, 1, 2]])
    assert np.array_equal(order_corners(quad, 2), quad[[2, 3, 0, 1]])


def test_edge_refinement_from_perturbed_corners() -> None:
    rng = np.random.default_rng(3)
    quad = random_quad(rng, (120, 200))
    img = frame([(5, quad)])
    start = quad + rng.uniform(-0.7, 0.7, (4, 2))
    refined = refine_corners_edges(img, start, float(np.linalg.norm(quad[1] - quad[0]) / 9))
    assert rms(refined, quad) < 0.1 < rms(start, quad)


def test_detection_validates_corners() -> None:
    with pytest.raises(ShapeError):
        Detection(1, np.zeros((3, 2)), "alvar")
    with pytest.raises(InvalidArgumentError):
        Detection(1, np.full((4, 2), np.nan), "alvar")
    d = Detection(1, np.zeros((4, 2)), "alvar")
    assert d.corners.dtype == np.float64 and not d.corners.flags.writeable


# --------------------------------------------------------------------------- end to end


def test_every_alvar_id_is_detected_with_its_corners_in_order() -> None:
    rng = np.random.default_rng(4)
    for start in range(0, 256, 16):
        markers = []
        for k, mid in enumerate(range(start, start + 16)):
            centre = (100 + 200 * (k % 4), 100 + 200 * (k // 4))
            q = square(centre, rng.uniform(90, 130), rng.uniform(0, 2 * np.pi))
            markers.append((mid, q + rng.normal(0, 3, (4, 2))))
        dets = detect_markers(frame(markers, seed=start))
        assert sorted(d.marker_id for d in dets) == list(range(start, start + 16))
        truth = dict(markers)
        for d in dets:
            assert rms(d.corners, truth[d.marker_id]) < 0.15
            assert d.dictionary == "alvar" and d.decode_error == 0.0


@pytest.mark.parametrize("name", ["alvar", "aruco_original", "apriltag_36h11"])
def test_corner_accuracy_beats_opencv_subpix(name: str) -> None:
    rng = np.random.default_rng(5)
    peer = aruco(
        getattr(cv2.aruco, "DICT_" + name.upper())
        if name != "alvar"
        else cv2.aruco.DICT_ARUCO_ORIGINAL
    )
    ours, theirs = [], []
    for trial in range(25):
        quad = random_quad(rng)
        mid = int(rng.integers(0, 250))
        img = frame([(mid, quad)], name, seed=trial)
        dets = detect_markers(img, dictionary=name)
        assert [d.marker_id for d in dets] == [mid]
        ours.append(rms(dets[0].corners, quad))
        if name != "alvar":
            corners, ids, _ = peer.detectMarkers(img)
            if ids is not None and mid in np.asarray(ids).reshape(-1).tolist():
                i = np.asarray(ids).reshape(-1).tolist().index(mid)
                theirs.append(rms(np.asarray(corners[i]).reshape(4, 2), quad))
    # Conformance bar: 0.3 px RMS on noise-free frames; here with the thesis's noise.
    assert max(ours) < 0.15 and float(np.mean(ours)) < 0.05
    if theirs:
        assert float(np.mean(ours)) < float(np.mean(theirs))


@pytest.mark.parametrize("name", ["aruco_original", "apriltag_36h11"])
def test_ids_and_corner_order_agree_with_opencv(name: str) -> None:
    rng = np.random.default_rng(6)
    markers = [
        (
            int(m),
            square((150 + 250 * (k % 3), 150 + 250 * (k // 3)), 140, rng.uniform(0, 2 * np.pi)),
        )
        for k, m in enumerate(rng.choice(500, 9, replace=False))
    ]
    img = frame(markers, name)
    ours = {d.marker_id: d.corners for d in detect_markers(img, dictionary=name)}
    corners, ids, _ = aruco(getattr(cv2.aruco, "DICT_" + name.upper())).detectMarkers(img)
    theirs = {
        int(i): np.asarray(c).reshape(4, 2)
        for i, c in zip(np.asarray(ids).reshape(-1), corners, strict=True)
    }
    assert sorted(ours) == sorted(theirs) == sorted(m for m, _ in markers)
    for mid in ours:
        assert np.max(np.linalg.norm(ours[mid] - theirs[mid], axis=1)) < 1.0  # same order


def test_rgb_and_grey_give_the_same_detections() -> None:
    img = frame([(3, square((400, 400), 200, 0.4))])
    rgb = np.dstack([img] * 3)
    a, b = detect_markers(img), detect_markers(rgb)
    assert [d.marker_id for d in a] == [d.marker_id for d in b] == [3]
    assert np.allclose(a[0].corners, b[0].corners)


def test_single_cell_occlusion_is_corrected() -> None:
    quad = square((400, 400), 270)
    img = frame([(44, quad)]).copy()
    # Paint over content cell (3, 3) of the marker (cell 30 px): a dark blob on a white cell.
    cells = alvar_cells(44)
    target = next((r, c) for r in range(2, 7) for c in range(2, 7) if cells[r, c] == 0)
    x0, y0 = quad[0]
    cell = 30.0
    cv2.rectangle(
        img,
        (int(x0 + cell * target[1] + 5), int(y0 + cell * target[0] + 5)),
        (int(x0 + cell * (target[1] + 1) - 5), int(y0 + cell * (target[0] + 1) - 5)),
        10,
        -1,
    )
    dets = detect_markers(img)
    assert [d.marker_id for d in dets] == [44]
    assert dets[0].decode_error == pytest.approx(1 / 25)


def test_uneven_illumination() -> None:
    markers = [(7, square((200, 400), 150, 0.2)), (8, square((600, 400), 150, -0.3))]
    img = np.full(SIZE, 200.0)
    for mid, q in markers:
        img = draw_marker(img, mid, q)
    ramp = np.linspace(0.15, 1.0, SIZE[1])[None, :]  # 15 % to 100 % light, left to right
    dark = add_pixel_noise(img * ramp, rng=1)
    dets = detect_markers(dark)
    assert sorted(d.marker_id for d in dets) == [7, 8]
    for d in dets:
        assert rms(d.corners, dict(markers)[d.marker_id]) < 0.2


# --------------------------------------------------------------------------- negatives


def test_no_marker_in_blank_or_textured_frames() -> None:
    rng = np.random.default_rng(7)
    assert detect_markers(add_pixel_noise(np.full(SIZE, 128.0), rng=0)) == []
    texture = cv2.GaussianBlur(rng.uniform(0, 255, SIZE), (0, 0), 3)
    assert detect_markers(add_pixel_noise(texture * 3 - 255, rng=1)) == []


def test_alvar_phantoms_are_rejected() -> None:
    quad_a, quad_b = square((250, 400), 200), square((550, 400), 200)
    white_inside = np.ones((9, 9), np.uint8)
    white_inside[2:7, 2:7] = 0  # ALVAR reads this as id 0
    black = np.ones((9, 9), np.uint8)  # ALVAR reads this as id 255
    img = draw_cells(draw_cells(np.full(SIZE, 128.0), white_inside, quad_a), black, quad_b)
    assert detect_markers(add_pixel_noise(img, rng=0)) == []


def test_mirror_image_reads_as_partner_unless_the_map_is_given() -> None:
    quad = square((400, 400), 220, 0.1)
    img = add_pixel_noise(draw_cells(np.full(SIZE, 128.0), alvar_cells(5)[:, ::-1], quad), rng=0)
    assert [d.marker_id for d in detect_markers(img)] == [mirror_id(5)] == [14]
    # With the installed ids known (5 installed, 14 not) the mirror is rejected.
    assert detect_markers(img, expected_ids={5, 20}) == []


def test_other_dictionaries_are_not_read_as_alvar() -> None:
    rng = np.random.default_rng(8)
    markers = [
        (int(m), square((150 + 250 * (k % 3), 150 + 250 * (k // 3)), 150, rng.uniform(0, 6)))
        for k, m in enumerate(rng.choice(587, 9, replace=False))
    ]
    for name in ("aruco_original", "apriltag_36h11"):
        assert detect_markers(frame(markers, name), dictionary="alvar") == []


def test_expected_ids_validation_and_unknown_dictionary() -> None:
    img = frame([(3, square((400, 400), 200))])
    with pytest.raises(InvalidArgumentError) as err:
        detect_markers(img, expected_ids={300})
    assert err.value.argument == "expected_ids"
    with pytest.raises(InvalidArgumentError) as err:
        detect_markers(img, dictionary="artag")
    assert err.value.argument == "dictionary"


@pytest.mark.parametrize("threshold", ["otsu", "both"])
def test_other_threshold_modes_detect(threshold: str) -> None:
    img = frame([(9, square((400, 400), 200, 0.5))])
    dets = detect_markers(img, params=DetectorParams(threshold=threshold))  # type: ignore[arg-type]
    assert [d.marker_id for d in dets] == [9]


@pytest.mark.parametrize("refine", ["subpix", "none"])
def test_other_refinements_are_less_accurate(refine: str) -> None:
    rng = np.random.default_rng(9)
    errs: dict[str, list[float]] = {"edges": [], refine: []}
    for trial in range(10):
        quad = random_quad(rng, (80, 250))
        img = frame([(1, quad)], seed=trial)
        for mode in errs:
            d = detect_markers(img, params=DetectorParams(refine=mode))  # type: ignore[arg-type]
            errs[mode].append(rms(d[0].corners, quad))
    assert np.mean(errs["edges"]) < np.mean(errs[refine])


def test_long_run_reports_a_corrupt_frame_and_goes_on(tmp_path: Path) -> None:
    good = frame([(12, square((400, 400), 200, 0.3))])
    paths = []
    for name in ("a.png", "b.png", "c.png"):
        p = tmp_path / name
        cv2.imwrite(str(p), good)
        paths.append(p)
    paths[1].write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    cv2.imwrite(str(tmp_path / "deep.png"), np.zeros((20, 20), np.uint16))
    paths += [tmp_path / "deep.png", tmp_path / "missing.png"]
    results = list(detect_markers_in_files(paths))
    assert [r.ok for r in results] == [True, False, True, False, False]
    assert [d.marker_id for d in results[2].detections] == [12]
    assert "not a readable image" in (results[1].error or "")
    assert "8-bit" in (results[3].error or "") and "cannot be read" in (results[4].error or "")
    with pytest.raises(InvalidArgumentError):
        list(detect_markers_in_files(paths, dictionary="artag"))
    with pytest.raises(InvalidArgumentError):
        read_image_file(tmp_path / "missing.png")


def test_edge_refinement_accepts_either_winding() -> None:
    rng = np.random.default_rng(10)
    quad = random_quad(rng, (120, 200))
    img = frame([(6, quad)])
    start = quad + rng.uniform(-0.5, 0.5, (4, 2))
    cell = float(np.linalg.norm(quad[1] - quad[0]) / 9)
    cw = refine_corners_edges(img, start, cell)
    ccw = refine_corners_edges(img, start[::-1], cell)
    assert rms(cw, quad) < 0.1 and rms(ccw[::-1], quad) < 0.1
