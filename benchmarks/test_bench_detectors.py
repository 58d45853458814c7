"""Marker detection speed per 800 x 800 frame: the reference beside cv2.aruco and AprilTag 3.

Groups (compare within a group; ratios, never absolute times):

- ``detect-thesis-world``: frames of the thesis world (``fixtures/golden/thesis_world``:
  the three cameras of Table 7.4 along the chapter-8 S path, ALVAR markers of
  Tables A.5-A.6 on the potroom walls), with the thesis's pixel noise. The
  reference reads ALVAR; the peers cannot read ALVAR, so they run their own
  dictionary on the same frames (they do the whole candidate search and find
  nothing): a speed comparison on identical pixels.
- ``detect-sweeps-<dictionary>`` for ``aruco_original`` and ``apriltag_36h11``:
  the golden sweep frames (distance, view angle, rotation, size, lighting,
  noise, occlusion, blur), where each detector reads the dictionary drawn.
  The reference (same dictionary) vs ``cv2.aruco.ArucoDetector`` with
  ``CORNER_REFINE_SUBPIX`` vs pupil-apriltags (36h11 only).

Every benchmark cycles through its frames, one frame per call, so a round's
time is a per-frame time. OpenCV is set to one thread
(``cv2.setNumThreads(1)``) and AprilTag to ``nthreads=1``: the thesis's budget
is per core. The budget: three cameras at 15 frames per second (Table 7.3) =
22.2 ms per frame on one core; each benchmark records ``budget_ms`` and, in
``extra_info``, ``frames`` and ``detections`` (a fast detector that finds
nothing is not fast). ``margin = budget_ms / mean`` is printed at the end of
the run by :func:`test_report_margins`.

Run (one command):
``.venv/bin/pytest benchmarks/test_bench_detectors.py --benchmark-group-by=group
--benchmark-columns=min,median,mean,rounds -s``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import numpy as np
import pytest

from agvloc.fixtures import golden_sets as golden
from agvloc.peers.opencv_aruco import opencv_aruco
from agvloc.reference.markers.detector import detect_markers

BUDGET_MS = 1000.0 / (3 * 15)  # three cameras at 15 fps on one core
FRAMES_PER_SET = 24
_RESULTS: dict[str, dict[str, float]] = {}


@pytest.fixture(scope="module", autouse=True)
def _single_thread() -> Iterator[None]:
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(before)


def _frames(set_name: str) -> list[np.ndarray]:
    try:
        gset = golden.load_set(set_name)
    except ValueError:
        pytest.skip(f"golden set {set_name} not available")
    frames = gset.frames
    step = max(1, len(frames) // FRAMES_PER_SET)
    chosen = frames[::step][:FRAMES_PER_SET]
    return [np.ascontiguousarray(cv2.cvtColor(gset.image(f), cv2.COLOR_RGB2GRAY)) for f in chosen]


@pytest.fixture(scope="module")
def frame_sets() -> dict[str, list[np.ndarray]]:
    return {
        name: _frames(name)
        for name in ("thesis_world", "sweeps_aruco_original", "sweeps_apriltag_36h11")
    }


def _reference(dictionary: str) -> Callable[[np.ndarray], int]:
    def run(img: np.ndarray) -> int:
        return len(detect_markers(img, dictionary=dictionary))

    return run


def _aruco(dictionary: str) -> Callable[[np.ndarray], int]:
    peer = opencv_aruco(dictionary, "subpix")  # the wrapper the metrics and the suite use

    def run(img: np.ndarray) -> int:
        return len(peer(img))

    return run


def _apriltag() -> Callable[[np.ndarray], int]:
    pytest.importorskip("pupil_apriltags")
    from agvloc.peers.apriltag import apriltag_detector, detect_apriltags

    det = apriltag_detector("tag36h11", quad_decimate=2.0, nthreads=1)  # the library's defaults

    def run(img: np.ndarray) -> int:
        return len(detect_apriltags(det, img))

    return run


CASES: list[tuple[str, str, str, Callable[[], Callable[[np.ndarray], int]]]] = [
    ("detect-thesis-world", "thesis_world", "reference-alvar", lambda: _reference("alvar")),
    (
        "detect-thesis-world",
        "thesis_world",
        "opencv-aruco-original",
        lambda: _aruco("aruco_original"),
    ),
    ("detect-thesis-world", "thesis_world", "apriltag-36h11", _apriltag),
    (
        "detect-sweeps-aruco_original",
        "sweeps_aruco_original",
        "reference-aruco-original",
        lambda: _reference("aruco_original"),
    ),
    (
        "detect-sweeps-aruco_original",
        "sweeps_aruco_original",
        "opencv-aruco-original",
        lambda: _aruco("aruco_original"),
    ),
    (
        "detect-sweeps-apriltag_36h11",
        "sweeps_apriltag_36h11",
        "reference-apriltag-36h11",
        lambda: _reference("apriltag_36h11"),
    ),
    (
        "detect-sweeps-apriltag_36h11",
        "sweeps_apriltag_36h11",
        "opencv-apriltag-36h11",
        lambda: _aruco("apriltag_36h11"),
    ),
    ("detect-sweeps-apriltag_36h11", "sweeps_apriltag_36h11", "apriltag-36h11", _apriltag),
]


@pytest.mark.parametrize(
    ("group", "set_name", "name", "factory"), CASES, ids=[f"{c[0]}:{c[2]}" for c in CASES]
)
def test_detect_per_frame(
    benchmark: Any,
    frame_sets: dict[str, list[np.ndarray]],
    group: str,
    set_name: str,
    name: str,
    factory: Callable[[], Callable[[np.ndarray], int]],
) -> None:
    frames = frame_sets[set_name]
    detect = factory()
    total = sum(detect(f) for f in frames)  # warm-up; also the detections per pass
    cycle = itertools.cycle(frames)
    benchmark.group = group
    benchmark.extra_info.update(budget_ms=BUDGET_MS, frames=len(frames), detections=total)
    benchmark.pedantic(
        lambda: detect(next(cycle)), rounds=3 * len(frames), iterations=1, warmup_rounds=2
    )
    if set_name != "thesis_world" or name.startswith("reference"):
        assert total > 0, f"{name} found no marker in {set_name}"
    stats = getattr(benchmark, "stats", None)
    if stats is not None and getattr(stats, "stats", None) is not None:
        mean_ms = float(stats.stats.mean) * 1e3
        _RESULTS[f"{group}:{name}"] = {
            "mean_ms": mean_ms,
            "margin": BUDGET_MS / mean_ms,
            "detections": float(total),
        }


def test_report_margins() -> None:
    """Print each detector's margin to the 22.2 ms budget and its ratio to OpenCV."""
    if not _RESULTS:
        pytest.skip("benchmarks disabled or not run")
    print(f"\nbudget {BUDGET_MS:.1f} ms per 800x800 frame on one core (3 cameras x 15 fps)")
    for key, r in sorted(_RESULTS.items()):
        group = key.split(":")[0]
        peer = next((v for k, v in _RESULTS.items() if k.startswith(group + ":opencv-")), None)
        ratio = "" if peer is None else f"  time / opencv {r['mean_ms'] / peer['mean_ms']:.2f}"
        print(
            f"{key:60s} {r['mean_ms']:7.2f} ms  margin x{r['margin']:5.1f}"
            f"  detections/pass {int(r['detections'])}{ratio}"
        )
