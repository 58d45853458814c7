"""Marker pose from its four corners, and the vehicle pose through the frame chain.

Thesis 4.1.2 ("Markers pose with respect to the camera reference frame") and
Table 4.2's last three rows. The marker pose in the camera optical frame,
``R_t_c, t_t_c`` (``p_c = R_t_c p_t + t_t_c``; marker frame x right, y up, z
out of the marker towards the viewer; optical frame z forward, x right, y
down), comes from the four corners by IPPE for squares (Collins & Bartoli
2014, ``cv2.solvePnPGeneric(..., flags=cv2.SOLVEPNP_IPPE_SQUARE)``, named
constant: OpenCV 5 renumbered the flags). A planar square seen in perspective
has two poses that explain its corners, mirror images through the plane
perpendicular to the line of sight; IPPE returns both and the one with the
smaller reprojection error is kept. When the other explains the corners
nearly as well (small, far or square-on markers, the "pose flipping" AprilTag
users report), the result says so (``ambiguous``) and carries the
alternative, rather than silently picking one.

The node the thesis ran (``ar_track_alvar``) used iterative PnP on the same
four corners (OpenCV's ``cvFindExtrinsicCameraParams2``); on exact corners
both give the same pose (tested), IPPE has no local minimum to fall into.

The vehicle's world pose uses :func:`agvloc.reference.frames.estimate_vehicle_pose`
(eqs 4.4-4.10 corrected, chapter-8 gates: planar angle < 1 rad, distance < 20 m).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference import frames
from agvloc.reference.errors import DegenerateGeometryError, InvalidArgumentError, LocalizationError
from agvloc.reference.markers.detector import Detection
from agvloc.reference.validation import as_array, as_positive, finite_result

__all__ = [
    "MarkerPose",
    "estimate_marker_pose",
    "marker_object_points",
    "observations_from_detections",
    "vehicle_poses_from_detections",
]


def marker_object_points(marker_size: float) -> NDArray[np.float64]:
    """Corners TL, TR, BR, BL of a marker of side ``marker_size`` in its own frame, (4, 3).
    Thesis 4.1.2 (the marker frame of the pose).

    ``(-e/2, e/2, 0), (e/2, e/2, 0), (e/2, -e/2, 0), (-e/2, -e/2, 0)``: the
    order ``SOLVEPNP_IPPE_SQUARE`` requires and :class:`Detection` reports.
    """
    e = as_positive(marker_size, "marker_size")
    return 0.5 * e * np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class MarkerPose:
    """The pose of one marker in a camera's optical frame.
    Thesis 4.1.2, "Markers pose with respect to the camera reference frame".

    Attributes
    ----------
    R_t_c, t_t_c:
        Marker-to-camera rotation (3, 3) and translation (3,), metres: the
        marker centre is at ``t_t_c`` in the optical frame.
    reprojection_error:
        RMS distance, px, between the corners and the reprojected model.
    alternative:
        The other IPPE solution ``(R, t, reprojection_error)``, or None.
    ambiguous:
        True when the alternative is a different rotation and its error is
        below ``max(ambiguity_ratio * reprojection_error, ambiguity_px)``:
        both poses explain the corners to within the corner noise, so the
        orientation (not the position) is unreliable.
    """

    R_t_c: NDArray[np.float64]
    t_t_c: NDArray[np.float64]
    reprojection_error: float
    alternative: tuple[NDArray[np.float64], NDArray[np.float64], float] | None
    ambiguous: bool

    @property
    def distance(self) -> float:
        """Camera-to-marker-centre distance, m."""
        return float(np.linalg.norm(self.t_t_c))

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """``R_t_c`` as an (x, y, z, w) quaternion (ROS ``ar_track_alvar`` output)."""
        return frames.matrix_to_quaternion(self.R_t_c)


def _as_k(camera_matrix: ArrayLike) -> NDArray[np.float64]:
    k = as_array(camera_matrix, "camera_matrix", (3, 3))
    if (
        not (k[0, 0] > 0 and k[1, 1] > 0)
        or np.any(np.abs(k[2] - [0, 0, 1]) > 1e-12)
        or (k[1, 0] != 0)
    ):
        raise InvalidArgumentError(
            "camera_matrix", "not an intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
        )
    return k


def estimate_marker_pose(
    corners: ArrayLike,
    marker_size: float,
    camera_matrix: ArrayLike,
    dist_coeffs: ArrayLike | None = None,
    *,
    ambiguity_ratio: float = 3.0,
    ambiguity_px: float = 0.3,
) -> MarkerPose:
    """Marker pose in the camera optical frame from its four corners (IPPE square).

    Parameters
    ----------
    corners:
        ``(4, 2)`` pixels, TL, TR, BR, BL (a :class:`Detection`'s order), in
        the same pixel convention as ``camera_matrix`` (the pixel-centre
        convention with the project's K; use the Gazebo K only with corners
        measured in Gazebo's convention).
    marker_size:
        Side of the black square ``e`` (m, > 0).
    camera_matrix:
        3 x 3 K.
    dist_coeffs:
        OpenCV distortion coefficients, or None for an ideal camera (the
        thesis's Gazebo camera, Table 7.3).
    ambiguity_ratio, ambiguity_px:
        Flag ``ambiguous`` when the second solution's RMS error is below
        ``max(ambiguity_ratio * best, ambiguity_px)``. ``ambiguity_px`` 0.3
        is the conformance bar for corner error (RMS), so an alternative
        that fits within the corner noise of a conformant detector is
        reported.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidArgumentError
        For malformed corners, size or camera matrix.
    DegenerateGeometryError
        When the corners do not form a convex quadrilateral with positive
        area in the marker's TL, TR, BR, BL order (a marker seen from behind
        or a self-intersecting quad) or IPPE finds no solution.
    """
    img = as_array(corners, "corners", (4, 2))
    obj = marker_object_points(marker_size)
    k = _as_k(camera_matrix)
    dist = None if dist_coeffs is None else as_array(dist_coeffs, "dist_coeffs", (None,))
    ratio = as_positive(ambiguity_ratio, "ambiguity_ratio")
    floor = as_positive(ambiguity_px, "ambiguity_px", allow_zero=True)
    # Winding check: TL -> TR -> BR must turn clockwise on screen (y down) for
    # a marker seen from its front. IPPE would otherwise return a pose whose z
    # points away from the camera.
    x, y = img[:, 0], img[:, 1]
    cross = (np.roll(x, -1) - x) * (np.roll(y, -2) - np.roll(y, -1)) - (np.roll(y, -1) - y) * (
        np.roll(x, -2) - np.roll(x, -1)
    )
    if not np.all(cross > 0):
        raise DegenerateGeometryError(
            "corners", "not a convex quadrilateral in TL, TR, BR, BL order seen from the front"
        )
    n_sol, rvecs, tvecs, errs = cv2.solvePnPGeneric(
        obj, img, k, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    if n_sol < 1 or not all(np.all(np.isfinite(v)) for v in (*rvecs, *tvecs)):
        # OpenCV 5.1's IPPE_SQUARE returns NaN for some exactly square-on views
        # (a golden frame at 1 m does it); the general planar IPPE, same
        # algorithm without the square shortcut, does not.
        n_sol, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, k, dist, flags=cv2.SOLVEPNP_IPPE)
    if n_sol < 1 or not all(np.all(np.isfinite(v)) for v in (*rvecs, *tvecs)):
        raise DegenerateGeometryError("corners", "IPPE found no finite pose for these corners")
    sols = []
    for i in range(n_sol):
        r = np.asarray(cv2.Rodrigues(np.asarray(rvecs[i], dtype=np.float64))[0], dtype=np.float64)
        t = np.asarray(tvecs[i], dtype=np.float64).reshape(3)
        proj, _ = cv2.projectPoints(obj, rvecs[i], tvecs[i], k, dist)
        # finite inputs can still overflow here (a focal length near 1e300)
        projected = np.asarray(proj, dtype=np.float64).reshape(4, 2)
        finite_result(projected, "camera_matrix", "the reprojected corners")
        with np.errstate(over="ignore"):
            rms = float(np.sqrt(np.mean(np.sum((projected - img) ** 2, axis=1))))
        finite_result(np.array(rms), "camera_matrix", "the reprojection error")
        sols.append((r, t, rms))
    # solvePnPGeneric sorts by its own error; sort again on the RMS computed
    # here so that the choice does not depend on that detail.
    del errs
    sols.sort(key=lambda s: s[2])
    r_best, t_best, e_best = sols[0]
    if t_best[2] <= 0:
        raise DegenerateGeometryError("corners", "the best pose puts the marker behind the camera")
    alt = sols[1] if len(sols) > 1 else None
    # Two solutions that coincide (an exactly square-on view) are one pose.
    distinct = alt is not None and float(np.linalg.norm(alt[0] - r_best)) > 1e-6
    ambiguous = distinct and alt is not None and alt[2] < max(ratio * e_best, floor)
    return MarkerPose(r_best, t_best, e_best, alt, bool(ambiguous))


def observations_from_detections(
    detections: Sequence[Detection],
    camera: str,
    marker_sizes: Mapping[int, float] | float,
    camera_matrix: ArrayLike,
    dist_coeffs: ArrayLike | None = None,
) -> list[frames.MarkerObservation]:
    """Marker observations (pose in the optical frame of ``camera``) from detections.

    ``marker_sizes``: one size for all markers or a mapping id -> size (the
    thesis's markers are all 1 m, Tables A.5-A.6). Detections whose corners
    give no pose (:class:`DegenerateGeometryError`) are skipped.
    """
    if isinstance(detections, str | bytes) or not isinstance(detections, Iterable):
        raise InvalidArgumentError("detections", "expected a sequence of Detection")
    detections = list(detections)
    if not all(isinstance(d, Detection) for d in detections):
        raise InvalidArgumentError("detections", "expected a sequence of Detection")
    if not isinstance(camera, str):
        raise InvalidArgumentError("camera", f"expected a camera name, got {camera!r:.30}")
    if isinstance(marker_sizes, Mapping):
        for v in marker_sizes.values():
            as_positive(v, "marker_sizes")
    else:
        as_positive(marker_sizes, "marker_sizes")
    out = []
    for det in detections:
        if isinstance(marker_sizes, Mapping):
            if det.marker_id not in marker_sizes:
                raise InvalidArgumentError("marker_sizes", f"no size for marker id {det.marker_id}")
            size = marker_sizes[det.marker_id]
        else:
            size = marker_sizes
        try:
            pose = estimate_marker_pose(det.corners, size, camera_matrix, dist_coeffs)
        except DegenerateGeometryError:
            continue
        out.append(frames.MarkerObservation(det.marker_id, camera, pose.R_t_c, pose.t_t_c))
    return out


def vehicle_poses_from_detections(
    detections_by_camera: Mapping[str, Sequence[Detection]],
    camera_matrices: Mapping[str, ArrayLike] | ArrayLike,
    camera_mounts: Mapping[str, tuple[ArrayLike, ArrayLike]],
    marker_poses: Mapping[int, tuple[ArrayLike, ArrayLike]],
    marker_sizes: Mapping[int, float] | float,
    *,
    max_planar_angle: float = 1.0,
    max_distance: float = 20.0,
) -> list[frames.VehiclePoseEstimate | frames.GateRejection]:
    """Vehicle world poses from the detections of several cameras (Table 4.2, last rows).

    For every detection: IPPE pose in the camera (:func:`estimate_marker_pose`),
    then :func:`agvloc.reference.frames.estimate_vehicle_pose` with the camera mount
    (Table 7.4) and the marker's surveyed pose (Tables A.5-A.6) and the
    chapter-8 gates. Detections of ids not in ``marker_poses`` are dropped
    (an unknown marker cannot localize the vehicle).
    """
    for value, name in (
        (detections_by_camera, "detections_by_camera"),
        (camera_mounts, "camera_mounts"),
        (marker_poses, "marker_poses"),
    ):
        if not isinstance(value, Mapping):
            raise InvalidArgumentError(name, f"expected a mapping, got {type(value).__name__}")
    out: list[frames.VehiclePoseEstimate | frames.GateRejection] = []
    for cam, dets in detections_by_camera.items():
        k = camera_matrices[cam] if isinstance(camera_matrices, Mapping) else camera_matrices
        as_array(k, "camera_matrices", (3, 3))
        known = [d for d in dets if d.marker_id in marker_poses]
        try:
            observations = observations_from_detections(known, cam, marker_sizes, k)
        except LocalizationError as exc:
            if exc.argument != "camera_matrix":
                raise
            # the matrix is this function's camera_matrices: name the argument the caller passed
            raise type(exc)("camera_matrices", f"camera {cam!r}: {exc.problem}") from exc
        for obs in observations:
            out.append(
                frames.estimate_vehicle_pose(
                    obs,
                    camera_mounts,
                    marker_poses,
                    max_planar_angle=max_planar_angle,
                    max_distance=max_distance,
                )
            )
    return out
