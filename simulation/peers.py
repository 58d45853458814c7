"""Peer marker detectors, converted to this project's conventions.

Each factory returns a :class:`PeerDetector`: a callable ``image -> list[Detection]``
(``reference.markers.detector.Detection``: ``marker_id``, ``corners`` (4, 2) in the
pixel-centre convention, TL, TR, BR, BL of the marker frame, ``dictionary``,
``decode_error``) with a ``name`` and the ``dictionary`` it reads.

- :func:`opencv_aruco` -- ``cv2.aruco.ArucoDetector`` with ``CORNER_REFINE_SUBPIX``
  (OpenCV 5: ids come back shaped (N,), in 4.x (N, 1); both are handled). Its
  corner order (TL, TR, BR, BL of the marker as drawn by ``generateImageMarker``)
  and its pixel convention are already this project's.
- :func:`pupil_apriltag` -- AprilTag 3 through ``pupil_apriltags`` (tag36h11 only).
  Three conversions, each measured on rendered frames and pinned by
  ``tests/test_metrics.py``:

  1. *orientation*: OpenCV 5.1 draws ``DICT_APRILTAG_36h11`` turned 180 degrees
     from the AprilTag library's tags (project marker notes); the golden sets use
     OpenCV's drawing (rotation 0 of ``reference.markers.dictionaries``);
  2. *corner order*: AprilTag lists the corners counter-clockwise in the image
     starting at its tag's bottom-left; combined with 1 this is our
     (TR, TL, BL, BR), so ``ours = theirs[[1, 0, 3, 2]]``;
  3. *pixel convention*: AprilTag's corners carry a +0.5 px offset relative to
     OpenCV's pixel-centre convention (its pixel centres are at +0.5), so 0.5 px
     is subtracted.

  Its pose (``pose_R, pose_t``) is in the AprilTag tag frame (x right, y down,
  z *into* the tag, of the library's own orientation):
  :func:`apriltag_pose_to_marker` turns it into ``R_marker_cam, t_marker_cam`` of
  the project's marker frame (x right, y up, z out of the marker). Because of 3,
  its pose needs ``camera_params = (fx, fy, cx + 0.5, cy + 0.5)``
  (:func:`apriltag_camera_params`); with a pixel-centre K as is, ``pose_t`` is
  off by 0.5 px x depth / f (4 mm at 4 m, measured).
- :func:`reference_detector` -- the project's own detector
  (``reference.markers.detector.detect_markers``) in the same wrapper, so the
  three are measured side by side by :mod:`simulation.metrics`.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from reference.errors import InvalidArgumentError
from reference.markers.detector import Detection
from reference.validation import as_array, as_rotation

__all__ = [
    "APRILTAG_CORNER_ORDER",
    "APRILTAG_PIXEL_OFFSET",
    "APRILTAG_TO_MARKER",
    "PeerDetector",
    "apriltag_camera_params",
    "apriltag_pose_to_marker",
    "opencv_aruco",
    "pupil_apriltag",
    "reference_detector",
]

#: ``ours = theirs[APRILTAG_CORNER_ORDER]`` for pupil-apriltags tag36h11 corners
#: on markers drawn as OpenCV 5.1 draws ``DICT_APRILTAG_36h11``.
APRILTAG_CORNER_ORDER = (1, 0, 3, 2)
#: pupil-apriltags pixel coordinates minus this are pixel-centre coordinates.
APRILTAG_PIXEL_OFFSET = 0.5
#: ``R_marker_cam = R_apriltag_cam @ APRILTAG_TO_MARKER``: AprilTag's tag frame
#: (x right, y down, z into the tag) turned 180 degrees about its normal (the
#: OpenCV drawing), expressed in the project's marker frame (x right, y up, z out).
#: ``diag(1, -1, -1)`` flips y and z; the 180-degree turn flips x and y again.
APRILTAG_TO_MARKER: NDArray[np.float64] = np.diag([-1.0, 1.0, -1.0])


@dataclass(frozen=True)
class PeerDetector:
    """A detector callable ``image -> list[Detection]`` with a name and its dictionary."""

    name: str
    dictionary: str
    detect: Callable[[NDArray[np.uint8]], list[Detection]]
    library_size: int

    def __call__(self, image: NDArray[np.uint8]) -> list[Detection]:
        return self.detect(image)


def _gray(image: ArrayLike) -> NDArray[np.uint8]:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise InvalidArgumentError("image", f"must be uint8, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] in (3, 4):
        code = cv2.COLOR_RGB2GRAY if img.shape[2] == 3 else cv2.COLOR_RGBA2GRAY
        return np.ascontiguousarray(cv2.cvtColor(img, code))
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    raise InvalidArgumentError("image", f"expected (H, W) or (H, W, 3), got {img.shape}")


def _cv_dictionary(dictionary: str) -> tuple[str, Any]:
    name = dictionary.lower().removeprefix("dict_")
    const = getattr(cv2.aruco, "DICT_" + name.upper(), None)
    if const is None:
        raise InvalidArgumentError("dictionary", f"not an OpenCV dictionary: {dictionary!r}")
    return name, cv2.aruco.getPredefinedDictionary(const)


def opencv_aruco(dictionary: str = "aruco_original", refine: str = "subpix") -> PeerDetector:
    """``cv2.aruco.ArucoDetector`` for an OpenCV dictionary, corner refinement SUBPIX.

    ``refine`` is ``"subpix"`` (``CORNER_REFINE_SUBPIX``: ~0.06-0.2 px, the
    notes), ``"none"`` (OpenCV's default, ~0.6-0.8 px) or ``"contour"``.
    """
    name, cv_dict = _cv_dictionary(dictionary)
    methods = {
        "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
        "none": cv2.aruco.CORNER_REFINE_NONE,
        "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    }
    if refine not in methods:
        raise InvalidArgumentError("refine", f"must be one of {sorted(methods)}, got {refine!r}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = methods[refine]
    detector = cv2.aruco.ArucoDetector(cv_dict, params)
    n_ids = int(cv_dict.bytesList.shape[0])

    def detect(image: NDArray[np.uint8]) -> list[Detection]:
        corners, ids, _ = detector.detectMarkers(_gray(image))
        if ids is None:
            return []
        out = []
        for c, i in zip(corners, np.ravel(ids), strict=True):
            out.append(Detection(int(i), np.asarray(c, np.float64).reshape(4, 2), name, 0.0))
        return out

    return PeerDetector(f"opencv-aruco-{refine} ({name})", name, detect, n_ids)


def pupil_apriltag(
    family: str = "tag36h11", quad_decimate: float = 1.0, nthreads: int = 1
) -> PeerDetector:
    """AprilTag 3 (``pupil_apriltags.Detector``) with its output converted (module doc).

    ``quad_decimate = 1`` keeps full resolution (AprilTag's default 2.0 halves
    it for speed and loses small tags); ``refine_edges`` is on.
    """
    if family != "tag36h11":
        raise InvalidArgumentError("family", "only tag36h11 has an OpenCV twin here")
    import pupil_apriltags

    det = pupil_apriltags.Detector(
        families=family, nthreads=nthreads, quad_decimate=quad_decimate, refine_edges=1
    )
    order = list(APRILTAG_CORNER_ORDER)

    def detect(image: NDArray[np.uint8]) -> list[Detection]:
        out = []
        for r in det.detect(_gray(image)):
            corners = np.asarray(r.corners, np.float64)[order] - APRILTAG_PIXEL_OFFSET
            out.append(Detection(int(r.tag_id), corners, "apriltag_36h11", float(r.hamming) / 36.0))
        return out

    return PeerDetector(f"pupil-apriltags ({family})", "apriltag_36h11", detect, 587)


def apriltag_camera_params(K: ArrayLike) -> tuple[float, float, float, float]:
    """pupil-apriltags ``camera_params`` from a pixel-centre K: ``(fx, fy, cx + 0.5, cy + 0.5)``."""
    k = as_array(K, "K", (3, 3))
    return float(k[0, 0]), float(k[1, 1]), float(k[0, 2]) + 0.5, float(k[1, 2]) + 0.5


def apriltag_pose_to_marker(
    pose_R: ArrayLike, pose_t: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """pupil-apriltags ``(pose_R, pose_t)`` to ``(R_marker_cam, t_marker_cam)``.

    Same origin (the tag centre); ``R_marker_cam = pose_R @ APRILTAG_TO_MARKER``.
    """
    r = as_rotation(pose_R, "pose_R", tolerance=1e-4)
    t = as_array(pose_t, "pose_t").reshape(-1)
    if t.shape != (3,):
        raise InvalidArgumentError("pose_t", f"expected 3 values, got {t.shape}")
    return r @ APRILTAG_TO_MARKER, t


def reference_detector(
    dictionary: str = "alvar", expected_ids: Collection[int] | None = None, **params: Any
) -> PeerDetector:
    """The project's reference detector in the peer wrapper.

    ``params`` go to :class:`reference.markers.detector.DetectorParams`.
    """
    from reference.markers.detector import DetectorParams, detect_markers
    from reference.markers.dictionaries import get_dictionary

    dct = get_dictionary(dictionary)
    p = DetectorParams(**params) if params else None
    ids = None if expected_ids is None else frozenset(expected_ids)
    name = dct.name

    def detect(image: NDArray[np.uint8]) -> list[Detection]:
        return detect_markers(image, dictionary=name, params=p, expected_ids=ids)

    n_ids = int(dct.size)
    label = f"reference ({name}{', expected ids' if ids is not None else ''})"
    return PeerDetector(label, name, detect, n_ids)
