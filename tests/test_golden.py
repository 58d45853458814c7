"""Tests of the committed golden sets (fixtures/golden) and of agvloc.simulation.data.golden.

Re-render tolerance (web-platform-tests style fuzzy limits,
``maxDifference=0-2;totalPixels=0-320`` for the pixels beyond 2): every pixel of
a re-rendered frame may differ from the committed one by at most 2 grey levels
(texture filtering of mipmapped edges may round differently on another Mesa),
except at most 0.05 % of the pixels (320 of 800 x 800), which may differ by any
amount (rasterisation tie-breaks at edges flip whole pixels).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from agvloc.fixtures.golden_sets import (
    GOLDEN_ROOT,
    CorruptFrameError,
    FrameError,
    iter_images,
    load_image,
    load_set,
)
from agvloc.reference.errors import InvalidArgumentError
from agvloc.simulation.data import golden
from agvloc.simulation.data.golden import SET_NAMES, SIZE_BUDGET_BYTES, s_path
from agvloc.simulation.data.render import MarkerRenderer, thesis_camera_model

FUZZY_MAX_PIXELS = 320  # 0.05 % of 640 000
FUZZY_MAX_DIFFERENCE = 2  # grey levels allowed on any pixel


def _differing(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels whose largest channel difference exceeds FUZZY_MAX_DIFFERENCE."""
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=2)
    return int(np.count_nonzero(diff > FUZZY_MAX_DIFFERENCE))


@pytest.fixture(scope="module")
def sets():
    return {name: load_set(name) for name in SET_NAMES}


def test_every_set_is_present_with_schema_and_version(sets):
    for name, gs in sets.items():
        assert gs.doc["schema"] == "agvloc.golden.truth"
        assert gs.doc["version"] == 1
        assert gs.doc["set"] == name
        assert gs.doc["errors"] == [], name
        assert len(gs.frames) > 0
        np.testing.assert_allclose(gs.camera_matrix, thesis_camera_model().K)


def test_size_budget():
    size = sum(p.stat().st_size for p in GOLDEN_ROOT.rglob("*") if p.is_file())
    assert size < SIZE_BUDGET_BYTES


def test_frames_match_their_recorded_sha256(sets):
    import hashlib

    for gs in sets.values():
        for frame in gs.frames:
            data = (gs.folder / frame["image"]).read_bytes()
            assert hashlib.sha256(data).hexdigest() == frame["sha256"], frame["image"]


def test_truth_corners_are_the_projection_of_the_truth_pose(sets):
    """corners_px recomputed with OpenCV's projectPoints from R_marker_cam, t_marker_cam."""
    k = thesis_camera_model().K
    for gs in sets.values():
        for frame in gs.frames[::7]:
            for m in frame["markers"]:
                e = m["side_m"] / 2
                obj = np.array([[-e, e, 0], [e, e, 0], [e, -e, 0], [-e, -e, 0]], float)
                r = np.asarray(m["R_marker_cam"])
                uv, _ = cv2.projectPoints(
                    obj, cv2.Rodrigues(r)[0], np.asarray(m["t_marker_cam"]), k, None
                )
                np.testing.assert_allclose(uv.reshape(4, 2), m["corners_px"], atol=1e-4)
                # quaternion (x, y, z, w) is the same rotation (scipy, independent)
                from scipy.spatial.transform import Rotation

                q = Rotation.from_quat(m["q_marker_cam"]).as_matrix()
                np.testing.assert_allclose(q, r, atol=1e-7)


def test_truth_pose_chains_from_world_poses(sets):
    """t_marker_cam = R_cam_world^T (t_marker_world - t_cam_world) with the map of Table A.5/A.6."""
    from agvloc.fixtures.thesis import marker_map

    mmap = marker_map()
    for frame in sets["thesis_world"].frames[::5]:
        r_cw = np.asarray(frame["camera"]["R_cam_world"])
        t_cw = np.asarray(frame["camera"]["t_cam_world"])
        for m in frame["markers"]:
            mp = mmap[m["id"]]
            np.testing.assert_allclose(m["t_marker_cam"], r_cw.T @ (mp.t_t_w - t_cw), atol=1e-7)
            np.testing.assert_allclose(m["R_marker_cam"], r_cw.T @ mp.R_t_w, atol=1e-8)


def test_thesis_world_cameras_are_the_table_7_4_rig(sets):
    from agvloc.fixtures.thesis import camera_rig

    rig = camera_rig()
    frames = [f for f in sets["thesis_world"].frames if f["sweep"] == "stationary"]
    assert sorted(f["camera"]["name"] for f in frames) == ["front", "left", "right"]
    for f in frames:
        assert f["params"]["vehicle_x_m"] == 65.0 and f["params"]["vehicle_y_m"] == 13.0
        mount = rig[f["camera"]["name"]]
        # vehicle at yaw 0: camera pose = vehicle position + Table 7.4 mount
        np.testing.assert_allclose(f["camera"]["R_cam_world"], mount.R_c_v, atol=1e-12)
        np.testing.assert_allclose(
            f["camera"]["t_cam_world"], mount.t_c_v + np.array([65, 13, 0.35])
        )


def test_opencv_finds_the_truth_corners_in_the_committed_frames(sets):
    """Independent check of frames against truth: OpenCV's detector (SUBPIX) on aruco frames."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL), params
    )
    gs = sets["sweeps_aruco_original"]
    checked = 0
    for frame in gs.frames:
        if frame["sweep"] not in ("distance", "rotation") or not frame["markers"]:
            continue
        m = frame["markers"][0]
        # OpenCV's SUBPIX (3 px window) drifts by ~1 px on aliased corners of
        # markers larger than ~300 px; tests/test_render.py measures such
        # corners by edge fitting instead (0.1 px)
        if not m["in_image"] or not 40 <= m["min_side_px"] <= 300:
            continue
        img = gs.image(frame, noisy=False)
        corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
        assert ids is not None and m["id"] in np.ravel(ids)
        k = list(np.ravel(ids)).index(m["id"])
        err = np.linalg.norm(corners[k].reshape(4, 2) - np.asarray(m["corners_px"]), axis=1)
        assert err.max() < 1.0, (frame["index"], err)
        checked += 1
    assert checked >= 15


def test_sweeps_cover_the_issue_ranges(sets):
    for dct in ("alvar", "aruco_original", "apriltag_36h11"):
        frames = sets[f"sweeps_{dct}"].frames
        by: dict[str, list[dict]] = {}
        for f in frames:
            by.setdefault(f["sweep"], []).append(f)
        dist = [f["markers"][0]["distance_m"] for f in by["distance"]]
        assert min(dist) == pytest.approx(1.0) and max(dist) == pytest.approx(25.0)
        angles = [math.degrees(f["markers"][0]["view_angle_rad"]) for f in by["view_angle"]]
        assert min(angles) < 1 and max(angles) == pytest.approx(80, abs=0.01)
        assert min(f["markers"][0]["min_side_px"] for f in by["size_angle"]) < 8
        for kind in ("rotation", "lighting", "noise", "occlusion", "motion_blur"):
            assert len(by[kind]) >= 5, kind
        assert all(m["dictionary"] == dct for f in frames for m in f["markers"])


def test_negatives_have_no_marker_of_the_frame_dictionary(sets):
    frames = sets["negatives"].frames
    kinds = {f["sweep"] for f in frames}
    assert kinds == {"empty", "clutter", "distractor", "other_dictionary"}
    for f in frames:
        if f["sweep"] != "other_dictionary":
            assert f["markers"] == []
        else:
            assert len(f["markers"]) == 1
    distractors = {d["kind"] for f in frames for d in f["distractors"]}
    assert distractors == {"black frame, white inside", "all-black square", "mirrored marker"}


def test_mirrored_distractor_twins_agree_with_opencv(sets):
    """``reads_as`` of the mirrored ArUco marker (computed from cells) is what OpenCV reads."""
    params = cv2.aruco.DetectorParameters()
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL), params
    )
    gs = sets["negatives"]
    frames = [
        f
        for f in gs.frames
        if f["distractors"] and f["distractors"][0].get("dictionary") == "aruco_original"
    ]
    assert len(frames) == 3
    for f in frames:
        _, ids, _ = det.detectMarkers(cv2.cvtColor(gs.image(f), cv2.COLOR_RGB2GRAY))
        assert ids is not None and list(np.ravel(ids)) == [f["distractors"][0]["reads_as"]]


def test_library_sets_hold_every_id_once(sets):
    from agvloc.simulation.data.render import DICTIONARIES

    for dct, n in DICTIONARIES.items():
        ids = [m["id"] for f in sets[f"library_{dct}"].frames for m in f["markers"]]
        assert sorted(ids) == list(range(n))


# --------------------------------------------------------------------------- re-render


@pytest.mark.parametrize(
    ("set_name", "indices"),
    [
        ("sweeps_alvar", (0, 60, 120, 150)),
        ("negatives", (5, 30)),
        ("sweeps_apriltag_36h11", (40,)),
        ("thesis_world", (1, 40)),
    ],
)
def test_rerendered_sample_matches_committed_frames(sets, set_name, indices):
    _, make_specs = golden._SETS[set_name]
    specs = make_specs()
    gs = sets[set_name]
    by_index = {f["index"]: f for f in gs.frames}
    with MarkerRenderer(thesis_camera_model()) as r:
        for i in indices:
            fresh = golden._render_frame(r, specs[i])
            committed = gs.image(by_index[i], noisy=False)
            differing = _differing(fresh, committed)
            assert differing <= FUZZY_MAX_PIXELS, (set_name, i, differing)


def test_fuzzy_comparison_catches_a_one_pixel_shift(sets):
    """The re-render check can fail: the Gazebo principal point (1 px shift) exceeds it."""
    _, make_specs = golden._SETS["sweeps_alvar"]
    spec = make_specs()[60]
    committed = sets["sweeps_alvar"].image(sets["sweeps_alvar"].frames[60], noisy=False)
    with MarkerRenderer(thesis_camera_model("gazebo")) as r:
        shifted = golden._render_frame(r, spec)
    assert _differing(shifted, committed) > FUZZY_MAX_PIXELS


def test_pinned_noisy_frames_are_reproduced_bit_for_bit(sets):
    pinned = 0
    for gs in sets.values():
        for f in gs.frames:
            if f["noisy_image"]:
                committed = load_image(gs.folder / f["noisy_image"], noisy=False)
                np.testing.assert_array_equal(gs.image(f, noisy=True), committed)
                pinned += 1
    assert pinned >= 3


def test_noise_is_the_recorded_seed_and_level(sets):
    gs = sets["sweeps_alvar"]
    f = next(f for f in gs.frames if f["sweep"] == "noise" and f["noise"]["stddev"] == 0.1)
    clean = gs.image(f, noisy=False).astype(float)
    noisy = gs.image(f).astype(float)
    mid = (clean > 40) & (clean < 215)  # away from clipping
    assert np.std((noisy - clean)[mid]) == pytest.approx(0.1 * 255, rel=0.03)
    np.testing.assert_array_equal(gs.image(f), gs.image(f))
    assert np.any(gs.image(f, seed=1) != gs.image(f))


# --------------------------------------------------------------------------- robustness


def test_corrupt_frame_is_reported_and_iteration_goes_on(tmp_path):
    src = GOLDEN_ROOT / "library_alvar"
    shutil.copytree(src, tmp_path / "library_alvar")
    gs = load_set("library_alvar", tmp_path)
    victim = gs.folder / gs.frames[2]["image"]
    victim.write_bytes(victim.read_bytes()[:100])
    errors: list[FrameError] = []
    seen = [f["index"] for f, _ in iter_images(gs, noisy=False, errors=errors)]
    assert seen == [f["index"] for f in gs.frames if f is not gs.frames[2]]
    assert len(errors) == 1 and errors[0].index == gs.frames[2]["index"]
    with pytest.raises(CorruptFrameError):
        list(iter_images(gs, noisy=False))
    # a frame rewritten with other pixels is caught by its SHA-256
    img = np.zeros((8, 8), np.uint8)
    cv2.imwrite(str(victim), img)
    with pytest.raises(CorruptFrameError, match="SHA-256"):
        gs.image(gs.frames[2])


def test_failing_frame_in_a_run_is_reported_and_the_run_goes_on(tmp_path, monkeypatch):
    real = golden._render_frame
    calls = {"n": 0}

    def flaky(renderer, spec):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("simulated GL failure")
        return real(renderer, spec)

    monkeypatch.setattr(golden, "_render_frame", flaky)
    _, errors = golden.generate("library_alvar", tmp_path, progress=False)
    assert [e.index for e in errors] == [2]
    doc = json.loads((tmp_path / "library_alvar" / "truth.json").read_text())
    assert [f["index"] for f in doc["frames"]] == [0, 1, 3, 4, 5]
    assert doc["errors"][0]["problem"].startswith("RuntimeError")


def test_load_set_rejects_unknown_and_foreign(tmp_path):
    with pytest.raises(InvalidArgumentError) as exc:
        load_set("nope")
    assert exc.value.argument == "name"
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "truth.json").write_text(json.dumps({"schema": "other", "version": 1}))
    with pytest.raises(InvalidArgumentError):
        load_set("x", tmp_path)
    with pytest.raises(CorruptFrameError):
        load_image(tmp_path / "missing.png")
    with pytest.raises(InvalidArgumentError) as exc:
        golden.generate("nope", tmp_path)
    assert exc.value.argument == "set_name"


# --------------------------------------------------------------------------- the S path


def test_s_path_ends_and_continuity():
    poses = np.array(s_path(1.0))
    np.testing.assert_allclose(poses[0], [70.0, 13.0, 0.0])
    np.testing.assert_allclose(poses[-1], [103.0, 100.0, 0.0], atol=1e-9)
    steps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    assert steps.max() <= 1.0 + 1e-9 and steps[:-1].min() > 0.95  # chords of 1 m arcs
    # heading = direction of motion: a chord's direction is the mean of its end
    # headings exactly within a line or an arc; only the few chords that cross a
    # line/arc junction are off, by less than 1 / (4 r) rad for 1 m steps
    motion = np.arctan2(np.diff(poses[:, 1]), np.diff(poses[:, 0]))
    mid_heading = (poses[:-1, 2] + poses[1:, 2]) / 2
    err = np.abs(motion - mid_heading)
    assert np.sum(err > 1e-9) <= 4  # the four chords across segment junctions
    assert err.max() < 1 / (4 * 7.4)
    # stays between the corridor walls x = 91 and x = 100.2 (Table A.6) while in it
    in_corridor = (poses[:, 1] > 24) & (poses[:, 1] < 92)
    assert np.all((poses[in_corridor, 0] > 91) & (poses[in_corridor, 0] < 100.2))
    with pytest.raises(InvalidArgumentError):
        s_path(0.0)


def test_manifest_lists_the_golden_sets():
    manifest = GOLDEN_ROOT / "manifest.json"
    if not manifest.exists():
        pytest.skip("golden manifest not written yet (python -m agvloc.fixtures.manifest update)")
    files = json.loads(manifest.read_text())["files"]
    for name in SET_NAMES:
        assert f"{name}/truth.json" in files or f"golden/{name}/truth.json" in files


def test_generation_writes_only_under_the_output_folder(tmp_path):
    stats, errors = golden.generate("library_alvar", tmp_path / "out", progress=False)
    assert errors == [] and stats["frames"] == 6
    written = {p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()}
    assert all(Path(str(p)).parts[0] == "out" for p in written)
    fresh = load_set("library_alvar", tmp_path / "out")
    committed = load_set("library_alvar")
    assert [f["sha256"] for f in fresh.frames] == [f["sha256"] for f in committed.frames] or all(
        _differing(fresh.image(a, noisy=False), committed.image(b, noisy=False)) <= FUZZY_MAX_PIXELS
        for a, b in zip(fresh.frames, committed.frames, strict=True)
    )


def test_load_set_refuses_a_name_that_is_not_a_string():
    with pytest.raises(InvalidArgumentError) as exc:
        load_set(3)  # type: ignore[arg-type]
    assert exc.value.argument == "name"
