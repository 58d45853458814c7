"""Reference adapter for the ``detector`` capability (Table 4.2), and the inputs of peers.

``detect_markers`` reads the frame from a PNG file (the protocol passes frames
as files), runs :func:`agvloc.reference.markers.detector.detect_markers` and, with a
camera matrix and a marker size, :func:`agvloc.reference.markers.pose.estimate_marker_pose`
(IPPE square).

Peer libraries (OpenCV's ArUco detector, AprilTag 3 through pupil-apriltags) answer the
same operation through the ecosystem adapters, in the same conventions (corners TL, TR, BR,
BL of the marker frame, pixel-centre coordinates; pose of the marker frame x right, y up, z
out of the marker, in the optical frame): ``--impl opencv-aruco``, ``opencv-aruco-tuned``,
``opencv-aruco-ippe-square`` or ``pupil-apriltags`` (:mod:`agvloc.conformance.adapters`).
:func:`peer_inputs` reads and checks their inputs as this adapter does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from agvloc.conformance.implementation import Rejected
from agvloc.reference.errors import DegenerateGeometryError, InvalidArgumentError, LocalizationError
from agvloc.reference.markers.detector import Detection, read_image_file
from agvloc.reference.markers.detector import detect_markers as reference_detect
from agvloc.reference.markers.pose import estimate_marker_pose
from agvloc.reference.validation import as_array, as_positive

CAPABILITY = "detector"


def read_frame(image_path: Any) -> NDArray[np.uint8]:
    """The protocol's frame file as grey or RGB uint8, read by the reference's reader
    (:func:`agvloc.reference.markers.detector.read_image_file`); its errors name ``image_path``."""
    try:
        return read_image_file(image_path)
    except InvalidArgumentError as exc:
        raise InvalidArgumentError("image_path", exc.problem) from None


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
    for d in sorted(
        dets, key=lambda d: (d.marker_id, float(d.corners[0, 0]), float(d.corners[0, 1]))
    ):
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


def detect_markers(
    image_path: Any, dictionary: Any, expected_ids: Any, camera_matrix: Any, marker_size: Any
) -> dict:
    img = read_frame(image_path)
    ids = _ids(expected_ids)
    k, size = _pose_args(camera_matrix, marker_size)
    if not isinstance(dictionary, str):
        raise InvalidArgumentError("dictionary", "must be a dictionary name")
    dets = reference_detect(img, dictionary=dictionary, expected_ids=ids)
    return _result(dets, k, size)


def peer_inputs(
    name: str,
    readable: tuple[str, ...],
    image_path: Any,
    dictionary: Any,
    expected_ids: Any,
    camera_matrix: Any,
    marker_size: Any,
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
        raise Rejected(
            "invalid_argument",
            "dictionary",
            f"{name} reads {', '.join(readable)}, not {dictionary!r}",
        )
    return img, ids, k, size
