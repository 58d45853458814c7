"""cv2.aruco CORNER_REFINE_SUBPIX on the two ci examples that fail the suite's 0.3 px bar.

Calls OpenCV (and numpy) only. Each marker is drawn by ``generateImageMarker`` and
rendered by area sampling: warped sharp onto a canvas S times finer (nearest
neighbour), then reduced with ``INTER_AREA`` (a box filter), so the true corners are
known exactly. S = 4 is the suite's renderer (``draw_cells(supersample=4)``); S = 16
is close to the ideal area-sampled frame.

- aruco_original id 0, 72.65 px, turned 0.035 rad: 0.34 px at S = 4 but 0.16 px at
  S = 16 -- the excess is the 4 x 4 renderer's (an edge 2 degrees off a pixel row is
  quantized), a fault of the suite's frame, not of OpenCV;
- apriltag_36h11 id 19, 81.4 px, turned 2.83 rad, skewed: 0.32 px at S = 4 and still
  0.31 px at S = 16 -- OpenCV's own accuracy on this marker, just above the bar.

Exit status 1 while OpenCV's error on the near-ideal (S = 16) frames exceeds 0.3 px.
Run: ``python docs/ecosystem/reproducers/opencv_aruco_subpix_corners.py``
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

CASES = [  # dictionary, id, side [px], angle [rad], skew of the corners (x side)
    ("ARUCO_ORIGINAL", 0, 72.65484445014597, 0.035, [0.0] * 8),
    (
        "APRILTAG_36h11",
        19,
        81.40258656659189,
        2.8303167946952863,
        [
            -2.220446049250313e-16,
            0.037452540870901815,
            -0.02,
            -0.011559597694668446,
            -0.04645871334717904,
            -0.047991912132021766,
            -0.047223783460325235,
            -0.047318796426456804,
        ],
    ),
]


def corners(side: float, angle: float, skew: list[float]) -> np.ndarray:
    """TL, TR, BR, BL of the black square, pixel-centre coordinates, centre (200, 200)."""
    c, s = np.cos(angle), np.sin(angle)
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2
    return square @ np.array([[c, -s], [s, c]]).T + 200.0 + np.reshape(skew, (4, 2)) * side


def rms_error(dictionary: str, marker_id: int, truth: np.ndarray, S: int) -> float:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, "DICT_" + dictionary))
    n = (d.markerSize + 2) * 64
    marker = d.generateImageMarker(marker_id, n, borderBits=1)
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
    dst = ((truth + 0.5) * S - 0.5).astype(np.float32)
    fine = cv2.warpPerspective(
        marker,
        cv2.getPerspectiveTransform(src, dst),
        (400 * S, 400 * S),
        flags=cv2.INTER_NEAREST,
        borderValue=128,
    )
    frame = cv2.resize(fine, (400, 400), interpolation=cv2.INTER_AREA)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    found, _, _ = cv2.aruco.ArucoDetector(d, params).detectMarkers(frame)
    got = np.asarray(found[0], dtype=float).reshape(4, 2)
    nearest = [np.min(np.linalg.norm(truth - g, axis=1)) for g in got]
    return float(np.sqrt(np.mean(np.square(nearest))))


worst = 0.0
print(f"OpenCV {cv2.__version__}, CORNER_REFINE_SUBPIX, corner error RMS [px]")
for dictionary, marker_id, side, angle, skew in CASES:
    truth = corners(side, angle, skew)
    by_s = {S: rms_error(dictionary, marker_id, truth, S) for S in (4, 8, 16)}
    worst = max(worst, by_s[16])
    errors = ", ".join(f"S={S}: {e:.3f}" for S, e in by_s.items())
    print(f"  {dictionary} id {marker_id}: {errors}")
print("above the 0.3 px bar on near-ideal frames" if worst > 0.3 else "within 0.3 px")
sys.exit(1 if worst > 0.3 else 0)
