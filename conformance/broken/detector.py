"""Broken ``detector`` implementations (Table 4.2): the issue's four, plus ALVAR's phantoms."""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.conformance.reference_impl.detector import read_frame
from agvloc.reference.markers.detector import detect_markers


def _dets(result: dict) -> list[dict]:
    return [dict(d) for d in result["detections"]]


class AcceptsMirrorImages(BrokenReference):
    """Also decodes the left-right mirror of every quad (as detectors that try both
    chiralities do), so a mirrored marker 5 is reported as marker 5."""

    claims = ("detector",)

    def detect_markers(
        self,
        image_path: Any,
        dictionary: Any,
        expected_ids: Any,
        camera_matrix: Any,
        marker_size: Any,
    ) -> dict:
        out = self.reference(
            "detect_markers",
            image_path=image_path,
            dictionary=dictionary,
            expected_ids=expected_ids,
            camera_matrix=camera_matrix,
            marker_size=marker_size,
        )
        img = read_frame(image_path)
        w = img.shape[1]
        seen = {d["id"] for d in out["detections"]}
        for d in detect_markers(
            np.ascontiguousarray(img[:, ::-1]), dictionary=dictionary, expected_ids=expected_ids
        ):
            if d.marker_id in seen:
                continue
            c = d.corners.copy()
            c[:, 0] = (w - 1) - c[:, 0]
            out["detections"].append({"id": d.marker_id, "corners": c[[1, 0, 3, 2]]})
        out["detections"].sort(key=lambda d: d["id"])
        return out


class HalfPixelCorners(BrokenReference):
    """Corners in the pixel-edge convention (+0.5 px), as AprilTag reports them."""

    claims = ("detector",)

    def detect_markers(self, **args: Any) -> dict:
        dets = _dets(self.reference("detect_markers", **args))
        for d in dets:
            d["corners"] = np.asarray(d["corners"], dtype=float) + 0.5
        return {"detections": dets}


class CornersStartAtTopRight(BrokenReference):
    """Corners in the order TR, BR, BL, TL (rolled by one)."""

    claims = ("detector",)

    def detect_markers(self, **args: Any) -> dict:
        dets = _dets(self.reference("detect_markers", **args))
        for d in dets:
            d["corners"] = np.roll(np.asarray(d["corners"], dtype=float), -1, axis=0)
        return {"detections": dets}


class ConfusesIdsUnderRotation(BrokenReference):
    """Reports id + k for a marker turned by k quarter turns in the image (a decoder
    that keys its table on the raw, unrotated read)."""

    claims = ("detector",)

    def detect_markers(self, **args: Any) -> dict:
        dets = _dets(self.reference("detect_markers", **args))
        for d in dets:
            c = np.asarray(d["corners"], dtype=float)
            top = c[1] - c[0]
            k = int(np.round(np.arctan2(top[1], top[0]) / (np.pi / 2))) % 4
            d["id"] = int(d["id"]) + k
        return {"detections": sorted(dets, key=lambda d: d["id"])}


class AcceptsPhantoms(BrokenReference):
    """Weak fast rejection: accepts quads with too little contrast and any read within
    two cells (a blank or all-black square reads as ALVAR id 0 or 255)."""

    claims = ("detector",)

    def detect_markers(
        self,
        image_path: Any,
        dictionary: Any,
        expected_ids: Any,
        camera_matrix: Any,
        marker_size: Any,
    ) -> dict:
        out = self.reference(
            "detect_markers",
            image_path=image_path,
            dictionary=dictionary,
            expected_ids=expected_ids,
            camera_matrix=camera_matrix,
            marker_size=marker_size,
        )
        from agvloc.reference.markers.codec import decode_cells
        from agvloc.reference.markers.detector import (
            binarize,
            classify_cells,
            find_quads,
            order_corners,
            sample_cells,
            to_gray,
        )
        from agvloc.reference.markers.dictionaries import get_dictionary

        if dictionary != "alvar":
            return out
        gray = to_gray(read_frame(image_path))
        dct = get_dictionary("alvar")
        quads = find_quads(binarize(gray))
        if len(quads) == 0:
            return out
        means = sample_cells(gray, quads, dct.grid_size)
        read = classify_cells(means, dct.border_cells, min_contrast=1.0)
        seen = {d["id"] for d in out["detections"]}
        for q, content in zip(quads, read.content, strict=True):
            res = decode_cells(content, method="alvar")
            if res.marker_id is None or res.marker_id in seen:
                continue
            seen.add(res.marker_id)
            out["detections"].append(
                {"id": res.marker_id, "corners": order_corners(q, res.orientation)}
            )
        return out


BROKEN = [
    Broken(
        "agvloc.conformance.broken.detector:AcceptsMirrorImages",
        "detector",
        ("4.1.2 mirror",),
        "decodes mirror images as the marker they mirror",
    ),
    Broken(
        "agvloc.conformance.broken.detector:HalfPixelCorners",
        "detector",
        ("Table 4.2",),
        "corners off by half a pixel (pixel-edge convention)",
    ),
    Broken(
        "agvloc.conformance.broken.detector:CornersStartAtTopRight",
        "detector",
        ("Table 4.2",),
        "corners in the wrong order",
    ),
    Broken(
        "agvloc.conformance.broken.detector:ConfusesIdsUnderRotation",
        "detector",
        ("Table 4.2",),
        "ids depend on the marker's rotation in the image",
    ),
    Broken(
        "agvloc.conformance.broken.detector:AcceptsPhantoms",
        "detector",
        ("4.1.1 rejection",),
        "ALVAR's phantoms: white-inside frame as id 0, all-black square as id 255",
    ),
]
