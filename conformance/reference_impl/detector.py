"""Reference adapter for the ``detector`` capability (Table 4.2), and peer adapters.

``detect_markers`` reads the frame from a PNG file (the protocol passes frames
as files), runs :func:`reference.markers.detector.detect_markers` and, with a
camera matrix and a marker size, :func:`reference.markers.pose.estimate_marker_pose`
(IPPE square).

Peers, in the same conventions (corners TL, TR, BR, BL of the marker frame,
pixel-centre coordinates; pose of the marker frame x right, y up, z out of the
marker, in the optical frame), usable as implementations under test:

- :class:`OpenCVAruco`: ``cv2.aruco.ArucoDetector`` with ``CORNER_REFINE_SUBPIX``
  (reads ``aruco_original`` and ``apriltag_36h11``, not ALVAR), pose by
  ``cv2.solvePnP(..., SOLVEPNP_IPPE_SQUARE)``:
  ``--impl conformance.reference_impl.detector:OpenCVAruco``;
- :class:`PupilAprilTag`: AprilTag 3 through pupil-apriltags (``apriltag_36h11``
  only), its corner order, +0.5 px offset and tag-frame axes converted by
  :mod:`simulation.peers`: ``--impl conformance.reference_impl.detector:PupilAprilTag``.

Both filter their detections by ``expected_ids`` after detecting (what a user
of the library would do).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from conformance.implementation import Adapter, Rejected
from reference.errors import DegenerateGeometryError, InvalidArgumentError, LocalizationError
from reference.markers.detector import Detection
from reference.markers.detector import detect_markers as reference_detect
from reference.markers.pose import estimate_marker_pose
from reference.validation import as_array, as_positive

CAPABILITY = "detector"


def read_frame(image_path: Any) -> NDArray[np.uint8]:
    """An 8-bit PNG (grey, RGB or RGBA) as grey or RGB uint8; errors name ``image_path``."""
    if not isinstance(image_path, str) or not image_path:
        raise InvalidArgumentError("image_path", "must be a non-empty path string")
    path = Path(image_path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InvalidArgumentError("image_path", f"cannot be read ({exc.strerror})") from None
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InvalidArgumentError("image_path", "is not a readable image")
    if img.dtype != np.uint8:
        raise InvalidArgumentError("image_path", f"must be an 8-bit image, got {img.dtype}")
    if img.size == 0:
        raise InvalidArgumentError("image_path", "is an empty image")
    if img.ndim == 3 and img.shape[2] == 3:
        return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    if img.ndim == 3 and img.shape[2] == 4:
        return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGRA2RGB))
    if img.ndim == 2:
        return np.asarray(img, dtype=np.uint8)
    raise InvalidArgumentError("image_path", f"unexpected image shape {img.shape}")


def _ids(value: Any) -> list[int] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in value
    ):
        raise InvalidArgumentError("expected_ids", "must be null or a list of integer ids")
    return value


def _pose_args(camera_matrix: Any, marker_size: Any) -> tuple[NDArray[np.float64] | None, float]:
    if camera_matrix is None:
        return None, 0.0
    k = as_array(camera_matrix, "camera_matrix", (3, 3))
    return k, as_positive(marker_size, "marker_size")


def _result(dets: list[Detection], k: NDArray[np.float64] | None, size: float) -> dict:
    out = []
    for d in sorted(dets, key=lambda d: (d.marker_id, float(d.corners[0, 0]),
                                         float(d.corners[0, 1]))):
        item: dict[str, Any] = {"id": int(d.marker_id), "corners": d.corners}
        if k is not None:
            try:
                pose = estimate_marker_pose(d.corners, size, k)
            except DegenerateGeometryError:
                pose = None
            if pose is not None:
                item["R_t_c"] = pose.R_t_c
                item["t_t_c"] = pose.t_t_c
        out.append(item)
    return {"detections": out}


def detect_markers(image_path: Any, dictionary: Any, expected_ids: Any, camera_matrix: Any,
                   marker_size: Any) -> dict:
    img = read_frame(image_path)
    ids = _ids(expected_ids)
    k, size = _pose_args(camera_matrix, marker_size)
    if not isinstance(dictionary, str):
        raise InvalidArgumentError("dictionary", "must be a dictionary name")
    dets = reference_detect(img, dictionary=dictionary, expected_ids=ids)
    return _result(dets, k, size)


def peer_inputs(
    name: str, readable: tuple[str, ...], image_path: Any, dictionary: Any, expected_ids: Any,
    camera_matrix: Any, marker_size: Any,
) -> tuple[NDArray[np.uint8], list[int] | None, NDArray[np.float64] | None, float]:
    """The checked inputs of a peer library's ``detect_markers`` (not from the thesis):
    the frame read with the reference's PNG reader, the installed ids, the pose arguments;
    a bad one, or a dictionary the peer ``name`` does not read, is a :class:`Rejected`
    naming it."""
    try:
        img = read_frame(image_path)
        ids = _ids(expected_ids)
        k, size = _pose_args(camera_matrix, marker_size)
    except LocalizationError as exc:
        raise Rejected(exc.kind, exc.argument, str(exc)) from exc
    if dictionary not in readable:
        raise Rejected("invalid_argument", "dictionary",
                       f"{name} reads {', '.join(readable)}, not {dictionary!r}")  # fmt: skip
    return img, ids, k, size


class _Peer(Adapter):
    """A peer library behind the ``detect_markers`` operation."""

    version = cv2.__version__
    capabilities = frozenset({"detector"})
    dictionaries: tuple[str, ...] = ()

    def _detect(self, image: NDArray[np.uint8], dictionary: str) -> list[Detection]:
        raise NotImplementedError

    def detect_markers(self, image_path: Any, dictionary: Any, expected_ids: Any,
                       camera_matrix: Any, marker_size: Any) -> dict:
        img, ids, k, size = peer_inputs(self.name, self.dictionaries, image_path, dictionary,
                                        expected_ids, camera_matrix, marker_size)  # fmt: skip
        dets = self._detect(img, dictionary)
        if ids is not None:
            dets = [d for d in dets if d.marker_id in set(ids)]
        return _result(dets, k, size)


class OpenCVAruco(_Peer):
    """``cv2.aruco.ArucoDetector`` with ``CORNER_REFINE_SUBPIX`` (OpenCV's corner order
    and pixel convention are this project's)."""

    name = "opencv-aruco-subpix"
    dictionaries = ("aruco_original", "apriltag_36h11")

    def __init__(self) -> None:
        self._detectors: dict[str, Any] = {}

    def _detect(self, image: NDArray[np.uint8], dictionary: str) -> list[Detection]:
        if dictionary not in self._detectors:
            params = cv2.aruco.DetectorParameters()
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            cv_dict = cv2.aruco.getPredefinedDictionary(
                getattr(cv2.aruco, "DICT_" + dictionary.upper()))
            self._detectors[dictionary] = cv2.aruco.ArucoDetector(cv_dict, params)
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detectors[dictionary].detectMarkers(grey)
        if ids is None:
            return []
        return [Detection(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2), dictionary)
                for i, c in zip(np.asarray(ids).reshape(-1), corners, strict=True)]


class PupilAprilTag(_Peer):
    """AprilTag 3 (pupil-apriltags), tag36h11, converted by :mod:`simulation.peers`."""

    name = "pupil-apriltags"
    version = "3"
    dictionaries = ("apriltag_36h11",)

    def __init__(self) -> None:
        from simulation.peers import pupil_apriltag

        self._peer = pupil_apriltag()

    def _detect(self, image: NDArray[np.uint8], dictionary: str) -> list[Detection]:
        return list(self._peer(image))
