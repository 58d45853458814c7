"""pupil-apriltags (AprilTag 3): the ``detector`` capability, ``apriltag_36h11`` only.

The other dictionaries are answered ``invalid_argument`` naming ``dictionary``, the
protocol's way to say "not read here" (the suite then skips them). Conventions
converted by :mod:`agvloc.peers.apriltag` (measured by the project, see its notes):

- corner order: AprilTag lists them counter-clockwise from its tag's bottom-left, and
  OpenCV (whose drawing the suite's frames use) draws tag36h11 turned 180 degrees:
  the protocol's TL, TR, BR, BL are AprilTag's corners 1, 0, 3, 2;
- pixels: AprilTag's pixel centres are at +0.5, the protocol's at 0: 0.5 px is
  subtracted from corners, and added to the principal point given as
  ``camera_params`` for its pose;
- pose: ``pose_R, pose_t`` (``estimate_tag_pose=True``) are of AprilTag's tag frame
  (x right, y down, z into the tag, of its own orientation); the protocol's marker
  frame (x right, y up, z out, OpenCV's orientation) is ``pose_R diag(-1, 1, -1)``.

One variant, its defaults: ``Detector(families="tag36h11")`` (``quad_decimate=2.0``,
half resolution for speed) already meets the suite's bars, so ``quad_decimate=1.0``
(full resolution, AprilTag's setting for small tags) is not needed.
"""

from __future__ import annotations

from typing import Any

from agvloc.conformance.adapters._base import LibraryAdapter
from agvloc.conformance.reference_impl.detector import peer_inputs
from agvloc.peers.apriltag import apriltag_detector, detect_apriltags

__all__ = ["PupilAprilTag"]


class PupilAprilTag(LibraryAdapter):
    """``detector`` through pupil_apriltags.Detector with its defaults (the library calls
    and conversions are :mod:`agvloc.peers.apriltag`'s; this class shapes the answer)."""

    name = "pupil-apriltags"
    library = "pupil-apriltags"
    capabilities = frozenset({"detector"})
    reference_checks = False  # the frame and arguments are checked below

    def __init__(self) -> None:
        super().__init__()
        # the library's defaults: quad_decimate 2.0, one thread, refine_edges on
        self._detector = apriltag_detector("tag36h11")

    def detect_markers(
        self,
        image_path: Any,
        dictionary: Any,
        expected_ids: Any,
        camera_matrix: Any,
        marker_size: Any,
    ) -> dict:
        # reading the PNG and checking the arguments: the reference's file reader and checks
        img, ids, k, size = peer_inputs(
            self.name,
            ("apriltag_36h11",),
            image_path,
            dictionary,
            expected_ids,
            camera_matrix,
            marker_size,
        )
        out: list[dict[str, Any]] = []
        for s in detect_apriltags(self._detector, img, k, size if k is not None else None):
            if ids is not None and s.detection.marker_id not in ids:
                continue
            item: dict[str, Any] = {"id": s.detection.marker_id, "corners": s.detection.corners}
            if s.R_marker_cam is not None:
                item["R_t_c"], item["t_t_c"] = s.R_marker_cam, s.t_marker_cam
            out.append(item)
        out.sort(key=lambda d: (d["id"], float(d["corners"][0, 0]), float(d["corners"][0, 1])))
        return {"detections": out}
