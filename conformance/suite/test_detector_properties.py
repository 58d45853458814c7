"""Properties and pass bars of the ``detector`` capability (Table 4.2, chapter 4's metrics).

Frames reach the implementation as PNG files (``detect_markers`` takes an
``image_path``), so a separate program is tested exactly like a Python one.

Synthetic frames (hypothesis) are drawn here with known corners: ALVAR cells
by the independent encoder of ``agvloc.conformance.vectors.oracles``, ArUco and
AprilTag cells by ``cv2.aruco.generateImageMarker``, composited by inverse
mapping with a box filter (``agvloc.reference.markers.synthetic.draw_cells``, a
renderer of known geometry, checked pixel for pixel against the texture by
the project's tests). The golden sets (``fixtures/golden``, rendered with
pyrender on OSMesa, ground truth from the scene) give the pass bars.

Pass bars of a conformant detector, per dictionary it reads (an
implementation that answers ``invalid_argument`` naming ``dictionary`` is
skipped for that dictionary), and why:

- no false positive on the negatives and no inter-marker confusion anywhere:
  a wrong id puts the vehicle at another marker's surveyed pose, metres away,
  which no filter downstream can undo (thesis ch. 4 metrics 1 and 3);
- every marker whose shortest projected edge is at least 30 px, seen within
  60 degrees, in the frame with its quiet zone and unoccluded, detected, on
  the geometric sweeps (distance, view angle, rotation, size) with the
  thesis's noise (the domain of ``agvloc.simulation.detection.metrics``'s bars): at 30 px a
  1 m marker is 16 m away (Table 7.3 camera), the range the thesis relies
  on (8.1: accuracy is lost beyond 10 m, gate 20 m), and 60 degrees reaches
  just past the chapter-8 planar-angle gate of 1 rad (57.3 degrees);
  lighting, occlusion and blur are immunity metrics, not bars;
- corner error at most 0.3 px RMS on the noise-free golden sweeps (rendered by
  pyrender), and at most 0.4 px RMS on the synthetic frames drawn here: on the
  synthetic frames cv2.aruco with sub-pixel refinement, a correct detector at
  its best setting, was measured at 0.16-0.34 px (docs/ecosystem: the 4 x 4
  box filter of ``draw_cells`` leaves a staircase on edges a few degrees off
  a pixel row that costs up to about 0.2 px, and OpenCV 5.1's refinement of
  skewed AprilTag corners stays near 0.32 px however finely they are drawn),
  so the bar sits above that, and a detector that skips refinement
  (0.6-0.9 px) or gets the pixel convention wrong (0.71 px RMS for half a
  pixel on both axes) still fails;
- marker position error under 1 % of the distance: 1 cm at 1 m and 16 cm at
  16 m, below the thesis's reported localization errors (Tables 8.x).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agvloc.conformance.invoke import invoke
from agvloc.conformance.marks import expect, property_case
from agvloc.conformance.vectors.oracles import alvar_cells as _oracle_cells
from agvloc.fixtures.golden_sets import load_set

CAP = "detector"
EQ_DETECT = "Table 4.2"
EQ_MIRROR = "4.1.2 mirror"
EQ_REJECT = "4.1.1 rejection"
EQ_BARS = "ch. 4 pass bars"
DICTIONARIES = ("alvar", "aruco_original", "apriltag_36h11")
#: ids drawn in the synthetic properties (ARUCO_ORIGINAL's id 1023 is the same in
#: every rotation, its corner order undefined, and is left out).
ID_RANGE = {"alvar": 255, "aruco_original": 1022, "apriltag_36h11": 586}
FRAME = (400, 400)


#: In-plane angles at least 2 degrees from the image axes: the box-filter
#: renderer (4 x 4 samples per pixel) quantizes the coverage of an edge that is
#: within a fraction of a degree of a pixel row, which would bias the ground
#: truth by up to 0.1 px (a bias of the frame, not of the detector).
_ANGLES = st.tuples(st.integers(0, 3), st.floats(0.035, np.pi / 2 - 0.035)).map(
    lambda ka: ka[0] * np.pi / 2 + ka[1]
)


@functools.cache
def _cv_dictionary(name: str) -> Any:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, "DICT_" + name.upper()))


def _cells(dictionary: str, marker_id: int) -> np.ndarray:
    """Black-is-1 cell grid of the whole black square, independent of the reference."""
    if dictionary == "alvar":
        return _oracle_cells(marker_id)
    d = _cv_dictionary(dictionary)
    n = d.markerSize + 2
    img = d.generateImageMarker(marker_id, n * 8, borderBits=1)
    return (img[4::8, 4::8] < 128).astype(np.uint8)


def _frame(
    draws: list[tuple[np.ndarray, np.ndarray]], noise: float = 0.0, seed: int = 0
) -> np.ndarray:
    from agvloc.reference.markers.synthetic import add_pixel_noise, draw_cells

    img = np.full(FRAME, 128.0)
    for cells, corners in draws:
        img = draw_cells(img, cells, corners, supersample=4)
    return add_pixel_noise(img, noise, rng=seed)


@pytest.fixture(scope="module")
def frame_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("detector_frames")


_COUNTER = iter(range(10**9))
#: Corner error bar (px RMS) on the frames drawn by ``_frame`` (module docstring: why 0.4).
SYNTHETIC_CORNER_BAR = 0.4


def _png(folder: Path, img: np.ndarray) -> str:
    path = folder / f"f{next(_COUNTER):06d}.png"
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return str(path)


def _detect(
    impl: Any,
    path: str,
    dictionary: str,
    *,
    expected_ids: Any = None,
    camera_matrix: Any = None,
    marker_size: Any = None,
) -> list[dict]:
    out = invoke(
        impl,
        "detect_markers",
        {
            "image_path": path,
            "dictionary": dictionary,
            "expected_ids": expected_ids,
            "camera_matrix": camera_matrix,
            "marker_size": marker_size,
        },
    )
    if not out.ok:
        if out.error is not None and out.error.argument == "dictionary":
            pytest.skip(f"{impl.name} does not read {dictionary}")
        expect(False, EQ_DETECT, f"detect_markers failed on a valid frame: {out.describe()}")
    return list(out.result["detections"])


def _square(centre: np.ndarray, side: float, angle: float) -> np.ndarray:
    base = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * side / 2
    c, s = np.cos(angle), np.sin(angle)
    return base @ np.array([[c, -s], [s, c]]).T + centre


def _rms(a: Any, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((np.asarray(a, dtype=float) - b) ** 2, axis=1))))


# --------------------------------------------------------------------------- synthetic


@property_case(CAP, EQ_DETECT, "synthetic_marker_id_and_corners")
@pytest.mark.parametrize("dictionary", DICTIONARIES)
@settings(deadline=None)
@given(
    data=st.data(),
    side=st.floats(60, 220),
    angle=_ANGLES,
    skew=st.lists(st.floats(-0.05, 0.05), min_size=8, max_size=8),
)
def test_synthetic_marker(
    impl: Any,
    frame_dir: Path,
    dictionary: str,
    data: Any,
    side: float,
    angle: float,
    skew: list[float],
) -> None:
    marker_id = data.draw(st.integers(0, ID_RANGE[dictionary]), label="marker_id")
    corners = _square(np.array([200.0, 200.0]), side, angle) + np.reshape(skew, (4, 2)) * side
    path = _png(frame_dir, _frame([(_cells(dictionary, marker_id), corners)]))
    dets = _detect(impl, path, dictionary)
    expect(
        [d["id"] for d in dets] == [marker_id],
        EQ_DETECT,
        f"{dictionary} id {marker_id} ({side:.0f} px, turned {np.degrees(angle):.0f} deg) "
        f"read as {[d['id'] for d in dets]}",
    )
    got = np.asarray(dets[0]["corners"], dtype=float)
    order = [int(np.argmin(np.linalg.norm(corners - p, axis=1))) for p in got]
    expect(
        order == [0, 1, 2, 3],
        EQ_DETECT,
        f"corners come in the order {order} of TL, TR, BR, BL, not 0, 1, 2, 3",
    )
    err = _rms(got, corners)
    expect(
        err <= SYNTHETIC_CORNER_BAR,
        EQ_DETECT,
        f"corner error {err:.3f} px RMS on a noise-free frame > {SYNTHETIC_CORNER_BAR}",
    )


@property_case(CAP, EQ_DETECT, "quarter_turns_keep_the_id")
@settings(deadline=None, max_examples=8)
@given(marker_id=st.integers(0, 255), base=_ANGLES)
def test_quarter_turns(impl: Any, frame_dir: Path, marker_id: int, base: float) -> None:
    cells = _oracle_cells(marker_id)
    draws = [
        (
            cells,
            _square(
                np.array([100.0 + 200 * (k % 2), 100.0 + 200 * (k // 2)]), 120, base + k * np.pi / 2
            ),
        )
        for k in range(4)
    ]
    dets = _detect(impl, _png(frame_dir, _frame(draws)), "alvar")
    expect(
        [d["id"] for d in dets] == [marker_id] * 4,
        EQ_DETECT,
        f"id {marker_id} turned by 0, 90, 180, 270 deg read as {[d['id'] for d in dets]}",
    )
    for d in dets:
        tl = np.asarray(d["corners"], dtype=float)[0]
        nearest = min(_rms(np.asarray(d["corners"], dtype=float), c) for _, c in draws)
        expect(
            nearest <= SYNTHETIC_CORNER_BAR,
            EQ_DETECT,
            f"corners starting at {tl.tolist()} are not TL first",
        )


@property_case(CAP, EQ_MIRROR, "mirror_image_rejected")
@settings(deadline=None, max_examples=10)
@given(
    marker_id=st.sampled_from(
        [i for i in range(256) if not np.array_equal(_oracle_cells(i)[:, ::-1], _oracle_cells(i))]
    ),
    angle=_ANGLES,
)
def test_mirror_rejected(impl: Any, frame_dir: Path, marker_id: int, angle: float) -> None:
    mirrored = _oracle_cells(marker_id)[:, ::-1]
    path = _png(frame_dir, _frame([(mirrored, _square(np.array([200.0, 200.0]), 160, angle))]))
    dets = _detect(impl, path, "alvar", expected_ids=[marker_id])
    expect(
        dets == [],
        EQ_MIRROR,
        f"the mirror image of marker {marker_id} (only {marker_id} installed) was reported "
        f"as {[d['id'] for d in dets]}",
    )


@property_case(CAP, EQ_REJECT, "alvar_phantoms_rejected")
def test_phantoms_rejected(impl: Any, frame_dir: Path) -> None:
    white_inside = np.ones((9, 9), dtype=np.uint8)
    white_inside[2:7, 2:7] = 0
    black = np.ones((9, 9), dtype=np.uint8)
    draws = [
        (white_inside, _square(np.array([105.0, 200.0]), 150, 0.2)),
        (black, _square(np.array([295.0, 200.0]), 150, -0.1)),
    ]
    dets = _detect(impl, _png(frame_dir, _frame(draws, 0.007, 1)), "alvar")
    expect(
        dets == [],
        EQ_REJECT,
        "a black frame with a white inside and an all-black square were reported as "
        f"{[d['id'] for d in dets]} (ALVAR's phantoms 0 and 255)",
    )


@property_case(CAP, EQ_DETECT, "invalid_inputs_named")
def test_invalid_inputs(impl: Any, frame_dir: Path) -> None:
    good = _png(frame_dir, _frame([(_oracle_cells(3), _square(np.array([200.0, 200.0]), 150, 0))]))
    readable = None
    for name in DICTIONARIES:  # the first dictionary the implementation reads
        out = invoke(
            impl,
            "detect_markers",
            {
                "image_path": good,
                "dictionary": name,
                "expected_ids": None,
                "camera_matrix": None,
                "marker_size": None,
            },
        )
        if out.ok:
            readable = name
            break
    if readable is None:
        pytest.skip(f"{impl.name} reads none of {DICTIONARIES}")
    k = [[400.0, 0.0, 199.5], [0.0, 400.0, 199.5], [0.0, 0.0, 1.0]]
    deep = frame_dir / "deep.png"
    cv2.imwrite(str(deep), np.zeros((20, 20), dtype=np.uint16))
    text = frame_dir / "text.png"
    text.write_text("not a png")
    cases: list[tuple[dict[str, Any], str]] = [
        ({"image_path": str(frame_dir / "missing.png")}, "image_path"),
        ({"image_path": str(text)}, "image_path"),
        ({"image_path": str(deep)}, "image_path"),
        ({"dictionary": "artag"}, "dictionary"),
        ({"camera_matrix": k, "marker_size": -1.0}, "marker_size"),
    ]
    base = {
        "image_path": good,
        "dictionary": readable,
        "expected_ids": None,
        "camera_matrix": None,
        "marker_size": None,
    }
    for change, argument in cases:
        out = invoke(impl, "detect_markers", {**base, **change})
        expect(
            not out.ok
            and out.error is not None
            and out.error.kind == "invalid_argument"
            and out.error.argument == argument,
            EQ_DETECT,
            f"{change} must be invalid_argument naming {argument}, got {out.describe()}",
        )


# --------------------------------------------------------------------------- golden bars


def _golden(name: str) -> Any:
    # the sets are data (fixtures/golden), read by the fixtures' loader: no simulation code
    try:
        return load_set(name)
    except ValueError:
        pytest.skip(f"golden set {name} not available")


_NOISY: dict[tuple[str, int], str] = {}


def _noisy_png(folder: Path, gset: Any, frame: dict) -> str:
    """The frame with its seeded thesis noise as a PNG, written once per run."""
    key = (gset.name, int(frame["index"]))
    if key not in _NOISY:
        # Grey (the detectors' input anyway) and uncompressed: a fifth of the
        # time of an RGB PNG.
        grey = cv2.cvtColor(gset.image(frame), cv2.COLOR_RGB2GRAY)
        path = folder / f"noisy_{gset.name}_{int(frame['index']):04d}.png"
        cv2.imwrite(str(path), grey, [cv2.IMWRITE_PNG_COMPRESSION, 0])
        _NOISY[key] = str(path)
    return _NOISY[key]


#: Ids per dictionary (cv2.aruco's dictionaries, ALVAR resolution 5).
N_IDS = {"alvar": 256, "aruco_original": 1024, "apriltag_36h11": 587}


#: The sweeps whose frames make the "must detect" domain (normal lighting, no
#: blur, no occlusion, the thesis's noise), as in ``agvloc.simulation.detection.metrics``.
GEOMETRIC_SWEEPS = ("distance", "view_angle", "rotation", "size_angle")


def _bar_marker(m: dict, frame: dict, dictionary: str) -> bool:
    """The bar's domain, the same as ``agvloc.simulation.detection.metrics``'s: a marker of a
    geometric
    sweep, in the frame with its quiet zone, unoccluded, shortest projected edge
    >= 30 px, view angle <= 60 degrees."""
    return bool(
        m["dictionary"] == dictionary
        and frame.get("sweep") in GEOMETRIC_SWEEPS
        and m["in_image"]
        and m.get("quiet_zone_in_image", True)
        and m["occluded_fraction"] == 0
        and m["min_side_px"] >= 30
        and m["view_angle_rad"] <= np.radians(60)
    )


@property_case(CAP, EQ_BARS, "golden_sweeps_pass_bars")
@pytest.mark.parametrize("dictionary", DICTIONARIES)
def test_golden_sweeps(impl: Any, frame_dir: Path, dictionary: str) -> None:
    gset = _golden(f"sweeps_{dictionary}")
    k = gset.camera_matrix.tolist()
    missed, confused, corner_sq, pos_bad = [], [], [], []
    n_bar = 0
    for frame in gset.frames:
        clean = str(gset.folder / frame["image"])  # committed frames are noise-free PNGs
        truth = {m["id"]: m for m in frame["markers"] if m["dictionary"] == dictionary}
        bar = [m for m in truth.values() if _bar_marker(m, frame, dictionary)]
        dets = _detect(
            impl,
            clean,
            dictionary,
            camera_matrix=k,
            marker_size=next(iter(truth.values()))["side_m"] if truth else 1.0,
        )
        confused += [(frame["index"], d["id"]) for d in dets if d["id"] not in truth]
        if not bar:
            continue
        n_bar += 1
        found = {d["id"]: d for d in dets}
        # Detection and position with the thesis's noise on every other bar
        # frame (adding the seeded noise costs more than detecting).
        noisy_found = found
        if n_bar % 2 == 1:
            noisy = _noisy_png(frame_dir, gset, frame)
            noisy_found = {
                d["id"]: d
                for d in _detect(
                    impl, noisy, dictionary, camera_matrix=k, marker_size=bar[0]["side_m"]
                )
            }
        for m in bar:
            if m["id"] not in found or m["id"] not in noisy_found:
                missed.append(
                    (
                        frame["index"],
                        round(m["side_px"]),
                        round(float(np.degrees(m["view_angle_rad"]))),
                    )
                )
                continue
            c = np.asarray(found[m["id"]]["corners"], dtype=float)
            corner_sq.append(float(np.mean(np.sum((c - np.asarray(m["corners_px"])) ** 2, axis=1))))
            t = noisy_found[m["id"]].get("t_t_c")
            err = (
                np.inf
                if t is None
                else float(
                    np.linalg.norm(np.asarray(t, dtype=float) - np.asarray(m["t_marker_cam"]))
                )
            )
            if err > 0.01 * m["distance_m"]:
                pos_bad.append((frame["index"], round(100 * err / m["distance_m"], 2)))
    expect(n_bar > 0, EQ_BARS, f"no bar frame in sweeps_{dictionary}")
    expect(not confused, EQ_BARS, f"wrong ids (frame, id) on sweeps_{dictionary}: {confused}")
    expect(
        not missed,
        EQ_BARS,
        f"markers >= 30 px within 60 deg missed (frame, px, deg) on "
        f"sweeps_{dictionary}: {missed[:10]}",
    )
    rms = float(np.sqrt(np.mean(corner_sq)))
    expect(
        rms <= 0.3,
        EQ_BARS,
        f"corner error {rms:.3f} px RMS on noise-free sweeps_{dictionary} > 0.3",
    )
    expect(
        not pos_bad,
        EQ_BARS,
        f"position error >= 1 % of the distance (frame, %) on sweeps_{dictionary}: {pos_bad[:10]}",
    )


@property_case(CAP, EQ_REJECT, "golden_negatives_no_false_positive")
@pytest.mark.parametrize("dictionary", DICTIONARIES)
def test_golden_negatives(impl: Any, frame_dir: Path, dictionary: str) -> None:
    gset = _golden("negatives")
    false = []
    for frame in gset.frames:
        noisy = _noisy_png(frame_dir, gset, frame)
        truth = {m["id"] for m in frame["markers"] if m["dictionary"] == dictionary}
        # A mirrored marker reads, cell for cell, as another valid id (ALVAR
        # 5 -> 14): it is a negative only for a detector told which ids are
        # installed, here every id but the one it would read as.
        mirrored = [
            x
            for x in frame["distractors"]
            if x.get("kind") == "mirrored marker"
            and x.get("dictionary") == dictionary
            and x.get("reads_as") is not None
        ]
        expected = None
        if mirrored:
            expected = [
                i
                for i in range(N_IDS[dictionary])
                if i not in {x["reads_as"] for x in mirrored} or i in truth
            ]
        false += [
            (frame["index"], d["id"])
            for d in _detect(impl, noisy, dictionary, expected_ids=expected)
            if d["id"] not in truth
        ]
    expect(
        not false, EQ_REJECT, f"false positives (frame, id) on the negatives, {dictionary}: {false}"
    )


@property_case(CAP, EQ_BARS, "golden_library_no_confusion")
@pytest.mark.parametrize("dictionary", DICTIONARIES)
def test_golden_library(impl: Any, dictionary: str) -> None:
    gset = _golden(f"library_{dictionary}")
    confused, seen = [], 0
    for frame in gset.frames:
        truth = {m["id"] for m in frame["markers"]}
        dets = _detect(impl, str(gset.folder / frame["image"]), dictionary)
        seen += len(dets)
        confused += [(frame["index"], d["id"]) for d in dets if d["id"] not in truth]
    expect(
        not confused, EQ_BARS, f"inter-marker confusion (frame, id), {dictionary}: {confused[:20]}"
    )
    expect(seen > 0, EQ_BARS, f"nothing detected in library_{dictionary}")
