"""The peer-detector wrapper, its grey conversion, and the reference detector in it.

A :class:`PeerDetector` is a callable ``image -> list[Detection]``
(:class:`agvloc.reference.markers.detector.Detection`) with a ``name``, the ``dictionary``
it reads and that dictionary's ``library_size``, so that the reference and the
libraries of :mod:`agvloc.peers.opencv_aruco` and :mod:`agvloc.peers.apriltag` are measured side
by side (:mod:`agvloc.simulation.detection.metrics`) and run by the conformance harness.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError
from agvloc.reference.markers.detector import Detection, DetectorParams, detect_markers
from agvloc.reference.markers.dictionaries import get_dictionary

__all__ = ["PeerDetector", "grey_image", "reference_detector"]


@dataclass(frozen=True)
class PeerDetector:
    """A detector callable ``image -> list[Detection]`` with a name and its dictionary."""

    name: str
    dictionary: str
    detect: Callable[[NDArray[np.uint8]], list[Detection]]
    library_size: int

    def __call__(self, image: NDArray[np.uint8]) -> list[Detection]:
        return self.detect(image)


def grey_image(image: ArrayLike) -> NDArray[np.uint8]:
    """A uint8 grey ``(H, W)``, RGB ``(H, W, 3)`` or RGBA image as a contiguous grey image,
    the input of every wrapped library. Not from the thesis.

    Raises :class:`~agvloc.reference.errors.InvalidArgumentError` naming ``image`` for another
    dtype or shape, or an empty image.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise InvalidArgumentError("image", f"must be uint8, got {img.dtype}")
    if img.size == 0:
        raise InvalidArgumentError("image", f"is empty, shape {img.shape}")
    if img.ndim == 3 and img.shape[2] in (3, 4):
        code = cv2.COLOR_RGB2GRAY if img.shape[2] == 3 else cv2.COLOR_RGBA2GRAY
        return np.ascontiguousarray(cv2.cvtColor(img, code))
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    raise InvalidArgumentError("image", f"expected (H, W) or (H, W, 3), got {img.shape}")


def reference_detector(
    dictionary: str = "alvar", expected_ids: Collection[int] | None = None, **params: Any
) -> PeerDetector:
    """The project's reference detector (Table 4.2) in the peer wrapper.

    ``params`` go to :class:`agvloc.reference.markers.detector.DetectorParams`.
    """
    dct = get_dictionary(dictionary)
    p = DetectorParams(**params) if params else None
    ids = None if expected_ids is None else frozenset(expected_ids)
    name = dct.name

    def detect(image: NDArray[np.uint8]) -> list[Detection]:
        return detect_markers(image, dictionary=name, params=p, expected_ids=ids)

    label = f"reference ({name}{', expected ids' if ids is not None else ''})"
    return PeerDetector(label, name, detect, int(dct.size))
