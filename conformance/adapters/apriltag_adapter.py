"""pupil-apriltags (AprilTag 3): the ``detector`` capability, ``apriltag_36h11`` only.

The other dictionaries are answered ``invalid_argument`` naming ``dictionary``, the
protocol's way to say "not read here" (the suite then skips them). Conventions
converted (measured by the project, see ``simulation/peers.py``'s notes):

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

import cv2
import numpy as np
import pupil_apriltags

from conformance.adapters._base import LibraryAdapter
from conformance.reference_impl.detector import peer_inputs

__all__ = ["PupilAprilTag"]

ORDER = [1, 0, 3, 2]
TO_MARKER = np.diag([-1.0, 1.0, -1.0])


class PupilAprilTag(LibraryAdapter):
    """``detector`` through pupil_apriltags.Detector with its defaults."""

    name = "pupil-apriltags"
    library = "pupil-apriltags"
    capabilities = frozenset({"detector"})
    reference_checks = False  # the frame and arguments are checked below

    def __init__(self) -> None:
        super().__init__()
        self._detector = pupil_apriltags.Detector(families="tag36h11")

    def detect_markers(self, image_path: Any, dictionary: Any, expected_ids: Any,
                       camera_matrix: Any, marker_size: Any) -> dict:
        # reading the PNG and checking the arguments: the reference's file reader and checks
        img, ids, k, size = peer_inputs(self.name, ("apriltag_36h11",), image_path, dictionary,
                                        expected_ids, camera_matrix, marker_size)  # fmt: skip
        grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        params = None if k is None else (k[0, 0], k[1, 1], k[0, 2] + 0.5, k[1, 2] + 0.5)
        found = self._detector.detect(np.ascontiguousarray(grey),
                                      estimate_tag_pose=k is not None, camera_params=params,
                                      tag_size=size if k is not None else None)
        out: list[dict[str, Any]] = []
        for r in found:
            if ids is not None and int(r.tag_id) not in ids:
                continue
            item: dict[str, Any] = {
                "id": int(r.tag_id),
                "corners": np.asarray(r.corners, dtype=np.float64)[ORDER] - 0.5,
            }
            if k is not None and r.pose_R is not None:
                item["R_t_c"] = np.asarray(r.pose_R) @ TO_MARKER
                item["t_t_c"] = np.asarray(r.pose_t).reshape(3)
            out.append(item)
        out.sort(key=lambda d: (d["id"], float(d["corners"][0, 0]), float(d["corners"][0, 1])))
        return {"detections": out}

