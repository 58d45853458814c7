"""OpenCV's ArUco module: ``cv2.aruco.ArucoDetector`` and ``cv2.solvePnP`` on a square marker.

OpenCV's corner order (TL, TR, BR, BL of the marker as ``generateImageMarker`` draws
it), its pixel-centre convention and its marker frame (x right, y up, z out) are this
project's, so nothing is converted. OpenCV 5 returns ids shaped ``(N,)``, 4.x
``(N, 1)``: both are flattened. ALVAR is not an OpenCV dictionary.

Corner refinement (``refine``): ``"none"`` (OpenCV's default, about 0.6-0.8 px on the
golden frames), ``"subpix"`` (``CORNER_REFINE_SUBPIX``, about 0.06-0.2 px: project
notes) or ``"contour"``. Pose (:func:`square_marker_pose`): ``cv2.solvePnP`` on the four
corners with ``SOLVEPNP_ITERATIVE`` (its default), ``SOLVEPNP_IPPE_SQUARE`` (the analytic
square solution, not refined) or ``SOLVEPNP_IPPE`` (the general planar one).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.peers.wrapper import PeerDetector, grey_image
from agvloc.reference.errors import InvalidArgumentError
from agvloc.reference.markers.detector import Detection
from agvloc.reference.validation import as_array, as_positive

__all__ = ["CORNER_REFINEMENTS", "PNP_FLAGS", "opencv_aruco", "square_marker_pose"]

#: ``refine`` names -> ``cv2.aruco`` corner refinement methods.
CORNER_REFINEMENTS: dict[str, int] = {
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
}
#: ``pnp`` names -> ``cv2.solvePnP`` flags.
PNP_FLAGS: dict[str, int] = {
    "iterative": cv2.SOLVEPNP_ITERATIVE,
    "ippe_square": cv2.SOLVEPNP_IPPE_SQUARE,
    "ippe": cv2.SOLVEPNP_IPPE,
}


def _cv_dictionary(dictionary: str) -> tuple[str, Any]:
    name = dictionary.lower().removeprefix("dict_")
    const = getattr(cv2.aruco, "DICT_" + name.upper(), None)
    if const is None:
        raise InvalidArgumentError("dictionary", f"not an OpenCV dictionary: {dictionary!r}")
    return name, cv2.aruco.getPredefinedDictionary(const)


def opencv_aruco(dictionary: str = "aruco_original", refine: str = "subpix") -> PeerDetector:
    """``cv2.aruco.ArucoDetector`` for an OpenCV dictionary with the corner refinement
    ``refine`` (module doc); every other parameter is ``DetectorParameters()``'s default."""
    name, cv_dict = _cv_dictionary(dictionary)
    if refine not in CORNER_REFINEMENTS:
        raise InvalidArgumentError(
            "refine", f"must be one of {sorted(CORNER_REFINEMENTS)}, got {refine!r}"
        )
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = CORNER_REFINEMENTS[refine]
    detector = cv2.aruco.ArucoDetector(cv_dict, params)

    def detect(image: NDArray[np.uint8]) -> list[Detection]:
        corners, ids, _ = detector.detectMarkers(grey_image(image))
        if ids is None:
            return []
        return [
            Detection(int(i), np.asarray(c, np.float64).reshape(4, 2), name, 0.0)
            for c, i in zip(corners, np.ravel(ids), strict=True)
        ]

    n_ids = int(cv_dict.bytesList.shape[0])
    return PeerDetector(f"opencv-aruco-{refine} ({name})", name, detect, n_ids)


def square_marker_pose(
    corners: ArrayLike, K: ArrayLike, marker_size: float, pnp: str = "ippe_square"
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """``(R_marker_cam, t_marker_cam)`` of a square marker from its corners TL, TR, BR, BL
    by ``cv2.solvePnP`` (no distortion), or None when OpenCV finds no solution.

    The marker's corners are ``(-s/2, s/2, 0)``, ``(s/2, s/2, 0)``, ``(s/2, -s/2, 0)``,
    ``(-s/2, -s/2, 0)`` (``SOLVEPNP_IPPE_SQUARE``'s required order); ``pnp`` names the
    flag (:data:`PNP_FLAGS`).
    """
    if pnp not in PNP_FLAGS:
        raise InvalidArgumentError("pnp", f"must be one of {sorted(PNP_FLAGS)}, got {pnp!r}")
    image_points = as_array(corners, "corners", (4, 2))
    k = as_array(K, "K", (3, 3))
    h = as_positive(marker_size, "marker_size") / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, image_points, k, None, flags=PNP_FLAGS[pnp])
    if not ok or not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
        return None  # no solution (degenerate corners or K): the caller counts a failure
    R = np.asarray(cv2.Rodrigues(rvec)[0], dtype=np.float64)
    return R, np.asarray(tvec, dtype=np.float64).reshape(3)
