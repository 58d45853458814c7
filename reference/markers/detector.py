"""The reference square-marker detector: the pipeline of thesis Table 4.2 on OpenCV primitives.

Stages (each a public function that can be tested alone):

1. :func:`to_gray` -- "RGB2gray": uint8 RGB (H, W, 3) or grey (H, W) -> grey.
2. :func:`binarize` -- "Otsu algorithm" + "Gray2Binary": global Otsu as the
   thesis prints it, or a local mean (``cv2.adaptiveThreshold``) that survives
   uneven illumination (the default), its offset kept above three times the
   noise measured by :func:`estimate_noise`. Dark pixels become 255.
3. :func:`find_quads` -- "Edge detection" + "Quadrilateral detection":
   ``cv2.findContours`` boundaries, ``cv2.approxPolyDP`` to four vertices,
   convexity, and the fast rejection of 4.1.1 ("FAST ACCEPTANCE AND REJECTION
   CRITERIA": quads with too few perimeter pixels, too short sides).
4. :func:`sample_cells` -- "Internal area sampling": each cell of the quad's
   grid (and a one-cell quiet-zone ring around it) is read at 3 x 3 bilinear
   samples over its central part, through the quad's homography
   (:func:`square_to_quad`, one ``cv2.remap`` for all quads of a frame).
5. :func:`classify_cells` -- the cell threshold (halfway between planes fitted
   to the white ring and the black border), the rejection of low-contrast and
   all-black quads (4.1.1 "reject quadrilaterals which have all pixels
   black") and of quads without intensity changes in two perpendicular
   directions (4.1.1, last criterion); the black border check; cells too near
   the threshold are marked uncertain.
6. :func:`decode_quads` -- "Forward error correction" + "ID extraction":
   errors-and-erasures matching against every id and rotation of the
   dictionary, with a soft-distance margin
   (:meth:`agvloc.reference.markers.dictionaries.MarkerDictionary.match_batch`), so
   that no read is pulled to a wrong id (no inter-marker confusion on the
   golden sets). The CRC step of Table 4.2 belongs to ARTag, which did not run
   (errata); see :mod:`agvloc.reference.markers.coding` for it.
7. :func:`order_corners` -- corners rotated so that corner 0 is the marker's
   top-left (TL, TR, BR, BL of the marker frame: (-e/2, e/2), (e/2, e/2),
   (e/2, -e/2), (-e/2, -e/2)).
8. :func:`refine_corners_edges` -- "Corners extraction": lines fitted to
   sub-pixel edge points of the four sides, intersected (default; about ten
   times more accurate than ``cv2.cornerSubPix``, which :func:`refine_corners`
   offers as ``refine="subpix"``). A marker whose edges cannot be measured is
   dropped.

The pose (Table 4.2's last rows) is in :mod:`agvloc.reference.markers.pose`; long
runs over files in :func:`detect_markers_in_files`.

Pixel coordinates use the pixel-centre convention: the centre of the top-left
pixel is (0, 0) (OpenCV's).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Literal, NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, LocalizationError, ShapeError
from agvloc.reference.markers.dictionaries import DICTIONARY_NAMES, MarkerDictionary, get_dictionary
from agvloc.reference.validation import (
    MAX_SIZE,
    as_array,
    as_choice,
    as_int,
    as_positive,
    as_scalar,
)

__all__ = [
    "Candidate",
    "CellRead",
    "Detection",
    "DetectorParams",
    "FrameResult",
    "binarize",
    "classify_cells",
    "decode_candidate",
    "decode_image",
    "decode_quads",
    "detect_markers",
    "detect_markers_in_files",
    "estimate_noise",
    "find_quads",
    "order_corners",
    "read_image_file",
    "refine_corners",
    "refine_corners_edges",
    "sample_cells",
    "square_to_quad",
    "to_gray",
]


@dataclass(frozen=True, eq=False)
class Detection:
    """One detected marker.

    Attributes
    ----------
    marker_id:
        Id in ``dictionary``.
    corners:
        ``(4, 2)`` float64 pixel coordinates (pixel-centre convention) of the
        outer black square's corners in the order TL, TR, BR, BL of the marker
        frame, i.e. of (-e/2, e/2), (e/2, e/2), (e/2, -e/2), (-e/2, -e/2).
    dictionary:
        Dictionary name (``"alvar"``, ``"aruco_original"``, ``"apriltag_36h11"``...).
    decode_error:
        Fraction of content cells that had to be corrected (ALVAR's measure
        for ALVAR: cells in error / 25).

    ``eq=False``: two detections compare by identity, since comparing numpy
    corner arrays elementwise has no single truth value.
    """

    marker_id: int
    corners: NDArray[np.float64]
    dictionary: str
    decode_error: float = 0.0

    def __post_init__(self) -> None:
        c = as_array(self.corners, "corners", (4, 2)).copy()
        c.setflags(write=False)
        object.__setattr__(self, "corners", c)
        object.__setattr__(
            self, "marker_id", as_int(self.marker_id, "marker_id", minimum=0, maximum=2**63 - 1)
        )
        if not isinstance(self.dictionary, str) or self.dictionary not in DICTIONARY_NAMES:
            raise InvalidArgumentError("dictionary", f"not a name: {self.dictionary!r:.30}")
        object.__setattr__(
            self, "decode_error", as_positive(self.decode_error, "decode_error", allow_zero=True)
        )


@dataclass(frozen=True)
class DetectorParams:
    """Tuning of :func:`detect_markers`; every default is justified in its comment.

    Attributes
    ----------
    threshold:
        ``"adaptive"`` (local mean, default), ``"otsu"`` (global, as the thesis
        prints in Table 4.2) or ``"both"`` (candidates of both, deduplicated).
    adaptive_block:
        Odd window side of the local mean, px. 23 is the largest of
        ``cv2.aruco``'s default windows (3, 13, 23); with a single window the
        largest keeps small cells whole and still tracks illumination
        gradients over a few tens of pixels.
    adaptive_offset:
        Grey levels a pixel must lie below the local mean to count as dark (7,
        ``cv2.aruco``'s ``adaptiveThreshConstant``); 4 times the thesis's
        pixel noise (0.007 x 255 = 1.8 grey levels).
    noise_offset_factor:
        The adaptive offset is at least this many times the image noise
        estimated by :func:`estimate_noise` (0 disables); 3 sigma leaves a
        flat noisy area about 0.1 % dark pixels.
    min_side_px:
        Shortest accepted quad side. 9 cells need about 1.5 px each to be
        sampled at all.
    approx_rate:
        ``approxPolyDP`` tolerance as a fraction of the contour length (0.03,
        as ``cv2.aruco``'s ``polygonalApproxAccuracyRate``).
    min_contrast:
        Smallest accepted difference, grey levels, between the fitted white
        and black levels of a quad (rejects blank, grey and all-black
        quads). 8 levels is 4.5 times the thesis's pixel noise (1.8 levels)
        and admits a marker lit at 6 % of full scale.
    min_cell_margin:
        Cells read within this fraction of the contrast from the threshold
        are erasures for the decoder (see :func:`classify_cells`).
    min_soft_gap:
        The read's soft distance to the accepted code word must beat every
        other code word's by this many cells
        (:meth:`MarkerDictionary.match_batch`; None = a quarter of the
        dictionary's minimum distance, at least half a cell).
    max_border_error_rate:
        Largest fraction of border cells read white (partial occlusion of the
        border; ``cv2.aruco`` allows 0.35, 0.2 is stricter).
    max_errors:
        Content cells the decoder may correct; ``None`` = the dictionary's
        unique-decoding radius ``(d_min - 1) // 2``.
    refine:
        Corner refinement: ``"edges"`` (default, :func:`refine_corners_edges`:
        sub-pixel edge points along the four sides, a line fitted to each,
        corners at the intersections), ``"subpix"`` (``cv2.cornerSubPix``,
        what ``cv2.aruco`` does with ``CORNER_REFINE_SUBPIX``) or ``"none"``
        (contour vertices, about half a pixel inside the true square).
    refine_window_cells:
        Half-window of ``"subpix"`` as a fraction of a cell, clipped to 2..5
        px (0.3 and 5 px: ``cv2.aruco``'s ``relativeCornerRefinmentWinSize``
        and ``cornerRefinementWinSize``, so that ``"subpix"`` reproduces
        ``CORNER_REFINE_SUBPIX``).
    refine_passes:
        Fine passes of ``"edges"`` (after a coarse pass for cells over 12 px).
        One pass, started half a pixel outside the contour vertices, gives
        0.045-0.069 px RMS on the noise-free golden sweeps (cv2.aruco with
        sub-pixel refinement: 0.22-0.24); two give 0.034-0.058 px for about
        0.2 ms more per frame with markers.
    samples_per_axis:
        Bilinear samples per cell and axis (3 x 3 over the central 40 %).
    expected_ids:
        Installed ids; reads of other ids are dropped (see
        :func:`detect_markers`).
    """

    threshold: Literal["adaptive", "otsu", "both"] = "adaptive"
    adaptive_block: int = 23
    adaptive_offset: float = 7.0
    noise_offset_factor: float = 3.0
    min_side_px: float = 12.0
    approx_rate: float = 0.03
    min_contrast: float = 8.0
    min_cell_margin: float = 0.15
    min_soft_gap: float | None = None
    max_border_error_rate: float = 0.2
    max_errors: int | None = None
    refine: Literal["edges", "subpix", "none"] = "edges"
    refine_window_cells: float = 0.3
    refine_passes: int = 1
    samples_per_axis: int = 3
    expected_ids: frozenset[int] | None = field(default=None)

    def __post_init__(self) -> None:
        # Every field checked here, once: a NaN or negative size would silently detect
        # nothing and an unknown mode silently skip a stage.
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        put("threshold", as_choice(self.threshold, "threshold", ("adaptive", "otsu", "both")))
        block = as_int(self.adaptive_block, "adaptive_block", minimum=3, maximum=MAX_SIZE)
        if block % 2 == 0:
            raise InvalidArgumentError("adaptive_block", f"must be odd, got {block}")
        put("adaptive_block", block)
        put("adaptive_offset", as_scalar(self.adaptive_offset, "adaptive_offset"))
        for name in (
            "noise_offset_factor",
            "min_side_px",
            "approx_rate",
            "min_contrast",
            "min_cell_margin",
            "max_border_error_rate",
            "refine_window_cells",
        ):
            put(name, as_positive(getattr(self, name), name, allow_zero=True))
        if self.min_soft_gap is not None:
            put("min_soft_gap", as_positive(self.min_soft_gap, "min_soft_gap", allow_zero=True))
        if self.max_errors is not None:
            put("max_errors", as_int(self.max_errors, "max_errors", minimum=0, maximum=MAX_SIZE))
        put("refine", as_choice(self.refine, "refine", ("edges", "subpix", "none")))
        put("refine_passes", as_int(self.refine_passes, "refine_passes", minimum=0, maximum=100))
        put(
            "samples_per_axis",
            as_int(self.samples_per_axis, "samples_per_axis", minimum=1, maximum=100),
        )
        if self.expected_ids is not None:
            put("expected_ids", _as_ids(self.expected_ids, "expected_ids"))


def _as_ids(value: Collection[int], name: str) -> frozenset[int]:
    """A collection of non-negative integer marker ids as a frozenset."""
    if isinstance(value, str | bytes) or not isinstance(value, Collection):
        raise InvalidArgumentError(name, f"expected a collection of marker ids, got {value!r:.40}")
    return frozenset(as_int(v, name, minimum=0, maximum=2**62) for v in value)


def _as_gray(gray: object, name: str) -> NDArray[np.uint8]:
    """``gray`` checked as the 8-bit single-channel image the OpenCV stages take (from
    :func:`to_gray`), C-contiguous (OpenCV needs it)."""
    if not isinstance(gray, np.ndarray) or gray.dtype != np.uint8:
        raise InvalidArgumentError(name, "expected a uint8 grey image (see to_gray)")
    if gray.ndim != 2:
        raise ShapeError(name, f"expected a (H, W) grey image, got shape {gray.shape}")
    return np.ascontiguousarray(gray)


def _as_quads(quads: ArrayLike, name: str) -> NDArray[np.float64]:
    """One quad (4, 2) or a batch (K, 4, 2) of pixel corners, finite."""
    q = as_array(quads, name)
    if q.shape[-2:] != (4, 2) or q.ndim not in (2, 3):
        raise ShapeError(name, f"expected (4, 2) or (K, 4, 2) corners, got {q.shape}")
    return q


def _in_image(
    corners: NDArray[np.float64], gray: NDArray[np.uint8], name: str
) -> NDArray[np.float64]:
    """``corners`` unchanged if every one lies within the image, one image size around it
    (refinement samples the image there; far-off corners overflow pixel indices)."""
    h, w = gray.shape
    x, y = corners[..., 0], corners[..., 1]
    if np.any((x < -w) | (x > 2 * w) | (y < -h) | (y > 2 * h)):
        raise InvalidArgumentError(name, "corners far outside the image")
    return corners


def _check_stage_objects(dictionary: object, params: object) -> None:
    if not isinstance(dictionary, MarkerDictionary):
        raise InvalidArgumentError("dictionary", "expected a MarkerDictionary (get_dictionary)")
    if not isinstance(params, DetectorParams):
        raise InvalidArgumentError("params", "expected a DetectorParams")


# --------------------------------------------------------------------------- stage 1


def to_gray(image: ArrayLike, name: str = "image") -> NDArray[np.uint8]:
    """Grey uint8 image from uint8 grey ``(H, W)``, RGB ``(H, W, 3)`` or RGBA ``(H, W, 4)``.

    Table 4.2 "RGB2gray", ``cv2.cvtColor(..., COLOR_RGB2GRAY)`` (ITU-R 601
    luma 0.299 R + 0.587 G + 0.114 B). Channel order is RGB (the renderer's and
    imageio's), not OpenCV's BGR.

    Raises
    ------
    InvalidArgumentError
        If the image is not uint8, is empty or is not an array.
    ShapeError
        For a shape other than (H, W), (H, W, 1), (H, W, 3), (H, W, 4).
    """
    if not isinstance(image, np.ndarray):
        try:
            image = np.asarray(image)
        except (TypeError, ValueError) as exc:  # pragma: no cover
            raise InvalidArgumentError(name, f"not an image array ({exc})") from None
    img: NDArray[np.generic] = image
    if img.dtype != np.uint8:
        raise InvalidArgumentError(name, f"must be 8-bit (uint8), got dtype {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 2:
        gray = img
    elif img.ndim == 3 and img.shape[2] == 3:
        gray = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    elif img.ndim == 3 and img.shape[2] == 4:
        gray = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGBA2GRAY)
    else:
        raise ShapeError(
            name, f"expected (H, W) grey or (H, W, 3) RGB or (H, W, 4) RGBA, got {img.shape}"
        )
    if gray.size == 0:
        raise InvalidArgumentError(name, f"empty image of shape {img.shape}")
    return np.ascontiguousarray(gray, dtype=np.uint8)


# --------------------------------------------------------------------------- stage 2


def estimate_noise(gray: NDArray[np.uint8], *, band_step: int = 40) -> float:
    """Standard deviation of additive white noise, grey levels (Immerkaer 1996).
    Not from the thesis: sets the binarization offset of Table 4.2's "Gray2Binary".

    ``sigma = sqrt(pi / 2) / 6 * mean |I * N|`` with the Laplacian difference
    ``N = [[1, -2, 1], [-2, 4, -2], [1, -2, 1]]``, which cancels locally
    linear image content; evaluated on three-row bands every ``band_step``
    rows (a fraction of the cost of the whole frame). Used to raise the
    adaptive threshold's offset above the noise.
    """
    gray = _as_gray(gray, "gray")
    band_step = as_int(band_step, "band_step", minimum=1, maximum=MAX_SIZE)
    h, w = gray.shape
    if h < 3 or w < 3:
        return 0.0
    starts = np.arange(0, h - 2, band_step)
    rows = (starts[:, None] + np.arange(3)[None, :]).reshape(-1)
    bands = gray[rows].astype(np.int32).reshape(starts.size, 3, w)
    r0, r1, r2 = bands[:, 0], bands[:, 1], bands[:, 2]
    lap = (
        r0[:, :-2]
        - 2 * r0[:, 1:-1]
        + r0[:, 2:]
        - 2 * (r1[:, :-2] - 2 * r1[:, 1:-1] + r1[:, 2:])
        + r2[:, :-2]
        - 2 * r2[:, 1:-1]
        + r2[:, 2:]
    )
    return float(np.sqrt(np.pi / 2.0) / 6.0 * np.mean(np.abs(lap)))


def binarize(
    gray: NDArray[np.uint8],
    method: Literal["adaptive", "otsu"] = "adaptive",
    *,
    block: int = 23,
    offset: float = 7.0,
) -> NDArray[np.uint8]:
    """Binary image, 255 where the grey image is dark (candidate marker ink).

    ``"otsu"``: one global threshold minimising the within-class variance
    (thesis 4.1.1 and Table 4.2, ``cv2.threshold(..., THRESH_OTSU)``).
    ``"adaptive"``: dark where the pixel is more than ``offset`` below the mean
    of its ``block x block`` neighbourhood (``cv2.adaptiveThreshold``), which
    is what "guarantees marker detection even with different local
    illumination changes" (4.1.1) in practice; global Otsu does not.
    """
    gray = _as_gray(gray, "gray")
    method = as_choice(method, "method", ("adaptive", "otsu"))  # type: ignore[assignment]
    block = as_int(block, "block", minimum=3, maximum=MAX_SIZE)
    offset = as_scalar(offset, "offset")
    if method == "otsu":
        _, out = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        return np.asarray(out, dtype=np.uint8)
    if method == "adaptive":
        if block < 3 or block % 2 == 0:
            raise InvalidArgumentError("block", f"must be odd and >= 3, got {block}")
        out = cv2.adaptiveThreshold(
            gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, block, offset
        )
        return np.asarray(out, dtype=np.uint8)
    raise InvalidArgumentError("method", f"must be 'adaptive' or 'otsu', got {method!r}")


# --------------------------------------------------------------------------- stage 3


def _signed_area(quad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shoelace area of (..., 4, 2) quads; positive = clockwise on screen (y down)."""
    x, y = quad[..., 0], quad[..., 1]
    xn, yn = x[..., _NEXT], y[..., _NEXT]
    return 0.5 * np.sum(x * yn - xn * y, axis=-1)


_NEXT = np.array([1, 2, 3, 0])
#: Distance (px) from a contour vertex to the square's true corner, along the
#: diagonal: half a pixel inside each of the two edges.
_CONTOUR_INSET = 0.5 * np.sqrt(2.0)
_PREV = np.array([3, 0, 1, 2])


def find_quads(
    binary: NDArray[np.uint8],
    *,
    min_side_px: float = 12.0,
    approx_rate: float = 0.03,
) -> NDArray[np.float64]:
    """Convex quadrilaterals among the boundaries of the dark regions.

    Returns ``(N, 4, 2)`` float64 corners, each quad clockwise as seen on the
    screen (image y down), i.e. positive signed area in image coordinates, the
    order a marker seen from its front has for TL, TR, BR, BL. The start corner
    is arbitrary (fixed later by decoding). Quads are rejected early when the
    contour has fewer than ``4 min_side_px`` pixels (4.1.1, "calculate the
    number of pixels which belong to the perimeter"), when a side is shorter
    than ``min_side_px``, when the polygon is not convex, or when a corner lies
    on the outermost pixel row or column (the marker is cut by the frame).
    """
    binary = _as_gray(binary, "binary")
    min_side_px = as_positive(min_side_px, "min_side_px", allow_zero=True)
    approx_rate = as_positive(approx_rate, "approx_rate", allow_zero=True)
    if approx_rate > 1.0:  # a fraction of the contour length
        raise InvalidArgumentError("approx_rate", f"must be in [0, 1], got {approx_rate!r}")
    h, w = binary.shape
    contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    min_len = 4.0 * min_side_px
    found: list[NDArray[np.generic]] = []
    lengths = np.fromiter(map(len, contours), dtype=np.int64, count=len(contours))
    for i in np.nonzero(lengths >= min_len)[0].tolist():
        cnt = contours[i]
        approx = cv2.approxPolyDP(cnt, approx_rate * float(lengths[i]), True)
        if len(approx) == 4 and cv2.isContourConvex(approx):
            found.append(approx)
    if not found:
        return np.zeros((0, 4, 2), dtype=np.float64)
    q = np.stack(found).reshape(-1, 4, 2).astype(np.float64)
    sides = np.linalg.norm(q - q[:, _NEXT], axis=2)
    keep = sides.min(axis=1) >= min_side_px
    keep &= (q[..., 0].min(axis=1) >= 1) & (q[..., 1].min(axis=1) >= 1)
    keep &= (q[..., 0].max(axis=1) <= w - 2) & (q[..., 1].max(axis=1) <= h - 2)
    q = q[keep]
    ccw = _signed_area(q) < 0
    q[ccw] = q[ccw][:, ::-1]
    return q


def square_to_quad(quads: NDArray[np.float64]) -> NDArray[np.float64]:
    """Homographies (K, 3, 3) mapping the unit square (0,0), (1,0), (1,1), (0,1) to quads.

    Closed form of the projective square-to-quadrilateral map (Heckbert 1989,
    "Fundamentals of texture mapping", 2.2.3), vectorized over quads; equal to
    ``cv2.getPerspectiveTransform`` (tested).
    """
    quads = as_array(quads, "quads", (None, 4, 2))
    x0, x1, x2, x3 = (quads[:, i, 0] for i in range(4))
    y0, y1, y2, y3 = (quads[:, i, 1] for i in range(4))
    dx1, dx2, dx3 = x1 - x2, x3 - x2, x0 - x1 + x2 - x3
    dy1, dy2, dy3 = y1 - y2, y3 - y2, y0 - y1 + y2 - y3
    den = dx1 * dy2 - dx2 * dy1
    den = np.where(np.abs(den) > 1e-12, den, 1e-12)
    g = (dx3 * dy2 - dx2 * dy3) / den
    hh = (dx1 * dy3 - dx3 * dy1) / den
    out = np.empty((quads.shape[0], 3, 3))
    out[:, 0, 0] = x1 - x0 + g * x1
    out[:, 0, 1] = x3 - x0 + hh * x3
    out[:, 0, 2] = x0
    out[:, 1, 0] = y1 - y0 + g * y1
    out[:, 1, 1] = y3 - y0 + hh * y3
    out[:, 1, 2] = y0
    out[:, 2, 0] = g
    out[:, 2, 1] = hh
    out[:, 2, 2] = 1.0
    return out


@lru_cache(maxsize=16)
def _sample_grid(grid_size: int, samples_per_axis: int) -> NDArray[np.float64]:
    """Unit-square coordinates (P, 2) of the samples, cell by cell, ring included."""
    g = grid_size + 2
    frac = np.linspace(0.3, 0.7, samples_per_axis)  # central part of each cell
    cells = np.arange(-1, grid_size + 1, dtype=np.float64)
    v_cell, u_cell = np.meshgrid(cells, cells, indexing="ij")
    fv, fu = np.meshgrid(frac, frac, indexing="ij")
    u = (u_cell[:, :, None, None] + fu[None, None]) / grid_size
    v = (v_cell[:, :, None, None] + fv[None, None]) / grid_size
    return np.stack([u.reshape(g * g, -1), v.reshape(g * g, -1)], axis=-1).reshape(-1, 2)


def sample_cells(
    gray: NDArray[np.uint8],
    quads: ArrayLike,
    grid_size: int,
    *,
    samples_per_axis: int = 3,
) -> NDArray[np.float64]:
    """Mean grey level of each cell of the quads' grids plus a one-cell ring around it.
    Table 4.2, "Internal area sampling".

    A quad's corners ``q0..q3`` are the cell-grid points (0, 0), (G, 0),
    (G, G), (0, G) (x along row 0, G = ``grid_size``). Each cell is read at
    ``samples_per_axis``^2 points spread over its central 40 % (bilinear,
    ``cv2.remap``) through the quad's homography (:func:`square_to_quad`):
    the outer parts of a cell straddle its neighbours after blur and corner
    error. One quad ``(4, 2)`` gives a ``(G + 2, G + 2)`` array, a batch
    ``(K, 4, 2)`` a ``(K, G + 2, G + 2)`` one; index ``[r + 1, c + 1]`` is
    cell ``(r, c)`` of the square, the outer ring is the quiet zone.
    """
    gray = _as_gray(gray, "gray")
    quads = _as_quads(quads, "quads")
    grid_size = as_int(grid_size, "grid_size", minimum=1, maximum=1000)
    samples_per_axis = as_int(samples_per_axis, "samples_per_axis", minimum=1, maximum=100)
    q = np.asarray(quads, dtype=np.float64)
    single = q.ndim == 2
    q = q[None] if single else q
    g = grid_size + 2
    k = q.shape[0]
    if k == 0:
        return np.zeros((0, g, g))
    uv = _sample_grid(grid_size, samples_per_axis)  # (P, 2)
    hom = square_to_quad(q)  # (K, 3, 3)
    num_x = (
        hom[:, 0, 0, None] * uv[None, :, 0]
        + hom[:, 0, 1, None] * uv[None, :, 1]
        + hom[:, 0, 2, None]
    )
    num_y = (
        hom[:, 1, 0, None] * uv[None, :, 0]
        + hom[:, 1, 1, None] * uv[None, :, 1]
        + hom[:, 1, 2, None]
    )
    den = hom[:, 2, 0, None] * uv[None, :, 0] + hom[:, 2, 1, None] * uv[None, :, 1] + 1.0
    map_x = (num_x / den).astype(np.float32)
    map_y = (num_y / den).astype(np.float32)
    vals = cv2.remap(gray, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    means = vals.reshape(k, g, g, -1).astype(np.float64).mean(axis=3)
    return means[0] if single else means


# --------------------------------------------------------------------------- stage 5


@lru_cache(maxsize=16)
def _level_design(
    grid_size: int, border_cells: int
) -> tuple[
    NDArray[np.float64],
    NDArray[np.bool_],
    NDArray[np.bool_],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """Design matrix of a plane a + b x + c y over the (G+2)^2 sampled cells, the ring
    and border masks, and the least-squares operators (pseudo-inverses) for each."""
    g = grid_size + 2
    yy, xx = np.mgrid[0:g, 0:g].astype(np.float64)
    xx = (xx - (g - 1) / 2) / g
    yy = (yy - (g - 1) / 2) / g
    design = np.stack([np.ones_like(xx), xx, yy], axis=-1).reshape(-1, 3)
    ring = np.zeros((g, g), dtype=bool)
    ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
    border = np.zeros((g, g), dtype=bool)
    b = border_cells
    border[1:-1, 1:-1] = True
    border[1 + b : g - 1 - b, 1 + b : g - 1 - b] = False
    ring_f = ring.reshape(-1)
    border_f = border.reshape(-1)
    return (
        design,
        ring_f,
        border_f,
        np.linalg.pinv(design[ring_f]),
        np.linalg.pinv(design[border_f]),
    )


class CellRead(NamedTuple):
    """Output of :func:`classify_cells`.
    Table 4.2, "Internal area sampling" and the 4.1.1 rejection criteria."""

    content: NDArray[np.uint8]
    uncertain: NDArray[np.bool_]
    verdict: NDArray[np.str_]
    levels: NDArray[np.float64]


def classify_cells(
    means: ArrayLike,
    border_cells: int,
    *,
    min_contrast: float = 8.0,
    max_border_error_rate: float = 0.2,
    min_cell_margin: float = 0.15,
) -> CellRead:
    """Black/white content cells from sampled means, with a verdict per quad.

    ``means`` is ``(G+2, G+2)`` or ``(K, G+2, G+2)`` from :func:`sample_cells`.
    The white level is a plane fitted to the quiet-zone ring, the black level a
    plane fitted to the border cells, and each cell is black (1) when darker
    than the midpoint of the two planes at its position: ALVAR's threshold
    (halfway between the ring and border means) made to follow an illumination
    gradient across the marker. Verdicts (thesis 4.1.1 fast rejection):
    ``"contrast"`` when white minus black is under ``min_contrast`` somewhere
    on the marker (blank, grey and all-dark quads); ``"border"`` when more than
    ``max_border_error_rate`` of the border cells read white; ``"changes"``
    when the black square has no black/white change along its rows or along
    its columns (an all-black square); else ``"ok"``.

    A content cell is ``uncertain`` when its mean lies within
    ``min_cell_margin`` of the contrast from the threshold (between 35 % and
    65 % of the way from black to white with the default 0.15): the decoder
    treats it as an erasure (:meth:`MarkerDictionary.match_batch`).

    Returns :class:`CellRead` ``(content, uncertain, verdict, levels)``:
    ``(n, n)`` uint8 (1 = black), ``(n, n)`` bool, a 0-d string array and the
    content cells' normalized brightness ``(n, n)`` (0 = black level, 1 = white
    level) for one quad; ``(K, n, n)``, ``(K, n, n)``, ``(K,)``, ``(K, n, n)``
    for a batch.
    """
    means = as_array(means, "means")
    if means.ndim not in (2, 3) or means.shape[-1] != means.shape[-2] or means.shape[-1] < 3:
        raise ShapeError("means", f"expected (G+2, G+2) or (K, G+2, G+2), got {means.shape}")
    border_cells = as_int(
        border_cells, "border_cells", minimum=1, maximum=(means.shape[-1] - 2) // 2
    )
    min_contrast = as_positive(min_contrast, "min_contrast", allow_zero=True)
    max_border_error_rate = as_positive(
        max_border_error_rate, "max_border_error_rate", allow_zero=True
    )
    min_cell_margin = as_positive(min_cell_margin, "min_cell_margin", allow_zero=True)
    m = np.asarray(means, dtype=np.float64)
    single = m.ndim == 2
    m = m[None] if single else m
    k, g = m.shape[0], m.shape[1]
    design, ring, border, ring_pinv, border_pinv = _level_design(g - 2, border_cells)
    flat = m.reshape(k, -1)
    white = (flat[:, ring] @ ring_pinv.T) @ design.T  # (K, g*g)
    black = (flat[:, border] @ border_pinv.T) @ design.T
    contrast_ok = (white - black).min(axis=1) >= min_contrast
    dark = (flat < 0.5 * (white + black)).reshape(k, g, g)
    n_border = int(np.count_nonzero(border))
    border_white = n_border - np.count_nonzero(dark.reshape(k, -1)[:, border], axis=1)
    border_ok = border_white <= max_border_error_rate * n_border
    square = dark[:, 1:-1, 1:-1].astype(np.int8)
    # Changes counted over the black square (border included), so that codes
    # constant along one direction (ARUCO_ORIGINAL id 0) still pass while an
    # all-dark square does not.
    changes_ok = (square[:, 1:, :] != square[:, :-1, :]).any(axis=(1, 2)) & (
        square[:, :, 1:] != square[:, :, :-1]
    ).any(axis=(1, 2))
    verdict = np.where(
        ~contrast_ok,
        "contrast",
        np.where(~border_ok, "border", np.where(~changes_ok, "changes", "ok")),
    )
    b = border_cells
    content = dark[:, 1 + b : g - 1 - b, 1 + b : g - 1 - b].astype(np.uint8)
    level = (flat - black) / np.maximum(white - black, 1e-9)
    doubtful = (np.abs(level - 0.5) < min_cell_margin).reshape(k, g, g)
    uncertain = doubtful[:, 1 + b : g - 1 - b, 1 + b : g - 1 - b]
    inner = level.reshape(k, g, g)[:, 1 + b : g - 1 - b, 1 + b : g - 1 - b]
    if single:
        return CellRead(content[0], uncertain[0], np.asarray(verdict[0]), inner[0])
    return CellRead(content, uncertain, np.asarray(verdict), inner)


# --------------------------------------------------------------------------- stage 6-8


@dataclass(frozen=True, eq=False)
class Candidate:
    """A decoded quad before refinement: corners in quad order, id, orientation.
    Table 4.2, "Check marker's code"."""

    quad: NDArray[np.float64]
    marker_id: int
    orientation: int
    errors: int


def decode_quads(
    gray: NDArray[np.uint8],
    quads: NDArray[np.float64],
    dictionary: MarkerDictionary,
    params: DetectorParams,
) -> list[Candidate]:
    """Sample, classify and decode a batch of quads; the markers among them.
    Table 4.2, "Internal area sampling" and "Check marker's code".

    Decoding is :meth:`MarkerDictionary.match_batch` (bounded distance within
    the dictionary's unique-decoding radius, orientation-ambiguous ids
    rejected); with ``params.expected_ids`` other ids are dropped.
    """
    gray = _as_gray(gray, "gray")
    quads = as_array(quads, "quads", (None, 4, 2))
    _check_stage_objects(dictionary, params)
    if quads.shape[0] == 0:
        return []
    means = sample_cells(
        gray, quads, dictionary.grid_size, samples_per_axis=params.samples_per_axis
    )
    content, uncertain, verdict, levels = classify_cells(
        means,
        dictionary.border_cells,
        min_contrast=params.min_contrast,
        max_border_error_rate=params.max_border_error_rate,
        min_cell_margin=params.min_cell_margin,
    )
    ok = np.nonzero(verdict == "ok")[0]
    if ok.size == 0:
        return []
    ids, orient, dist = dictionary.match_batch(
        content[ok], params.max_errors, uncertain[ok], levels[ok], params.min_soft_gap
    )
    out = []
    for i, mid, o, d in zip(ok, ids, orient, dist, strict=True):
        if mid < 0:
            continue
        if params.expected_ids is not None and int(mid) not in params.expected_ids:
            continue
        out.append(Candidate(quads[i], int(mid), int(o), int(d)))
    return out


def decode_candidate(
    gray: NDArray[np.uint8],
    quad: NDArray[np.float64],
    dictionary: MarkerDictionary,
    params: DetectorParams,
) -> Candidate | None:
    """Sample, classify and decode one quad; ``None`` when it is not a marker.
    Table 4.2, "Internal area sampling" and "Check marker's code"."""
    quad = as_array(quad, "quad", (4, 2))
    found = decode_quads(gray, np.asarray(quad, dtype=np.float64)[None], dictionary, params)
    return found[0] if found else None


def order_corners(quad: NDArray[np.float64], orientation: int) -> NDArray[np.float64]:
    """Corners TL, TR, BR, BL of the marker from the sampled quad and the read's orientation.
    Table 4.2, "Check marker's code" (orientation).

    The sampled grid's row 0 runs from ``quad[0]`` to ``quad[1]``; a read with
    ``physical = rot90(canonical, o)`` has the canonical corner ``k`` at the
    physical corner ``(k - o) mod 4``.
    """
    quad = as_array(quad, "quad", (4, 2))
    orientation = as_int(orientation, "orientation", minimum=0, maximum=3)
    idx = [(k - orientation) % 4 for k in range(4)]
    return np.asarray(quad, dtype=np.float64)[idx]


def refine_corners(
    gray: NDArray[np.uint8],
    corners: NDArray[np.float64],
    cell_px: float,
    *,
    window_cells: float = 0.3,
) -> NDArray[np.float64]:
    """Sub-pixel corners by ``cv2.cornerSubPix`` (gradient orthogonality).
    Not from the thesis (Table 4.2 does not refine corners): sub-pixel corners.

    The half-window is ``window_cells`` of a cell, clipped to 2..5 px; contour
    vertices sit on the dark boundary pixels, about half a pixel inside the
    true edge, which refinement removes.
    """
    gray = _as_gray(gray, "gray")
    corners = _in_image(as_array(corners, "corners", (None, 2)), gray, "corners")
    cell_px = as_positive(cell_px, "cell_px")
    window_cells = as_positive(window_cells, "window_cells")
    half = int(np.clip(round(window_cells * cell_px), 2, 5))
    pts = np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    cv2.cornerSubPix(gray, pts, (half, half), (-1, -1), criteria)
    out = pts.reshape(-1, 2).astype(np.float64)
    # A corner that wandered more than a cell is a refinement failure: keep the
    # contour estimate there.
    bad = np.linalg.norm(out - corners, axis=1) > max(cell_px, 2.0)
    out[bad] = corners[bad]
    return out


def _line_intersections(
    normals: NDArray[np.float64], offsets: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Corner k of each quad = intersection of its sides k-1 and k (lines n . x = c).

    ``normals`` (K, 4, 2), ``offsets`` (K, 4) -> corners (K, 4, 2) and a (K,)
    mask of quads whose adjacent sides are not parallel.
    """
    n_prev = normals[:, _PREV]
    c_prev = offsets[:, _PREV]
    a11, a12 = n_prev[..., 0], n_prev[..., 1]
    a21, a22 = normals[..., 0], normals[..., 1]
    det = a11 * a22 - a12 * a21
    ok = np.all(np.abs(det) > 1e-6, axis=1)
    safe = np.where(np.abs(det) > 1e-6, det, 1.0)
    x = (c_prev * a22 - a12 * offsets) / safe
    y = (a11 * offsets - a21 * c_prev) / safe
    return np.stack([x, y], axis=-1), ok


def refine_corners_edges(
    gray: NDArray[np.uint8],
    corners: ArrayLike,
    cell_px: ArrayLike,
    *,
    iterations: int = 2,
) -> NDArray[np.float64]:
    """Corners as intersections of lines fitted to sub-pixel edge points of the four sides.
    Not from the thesis (Table 4.2 does not refine corners): sub-pixel corners.

    ``corners`` is one quad ``(4, 2)`` or a batch ``(K, 4, 2)`` (all quads of a
    frame are refined together, in one ``cv2.remap`` call per iteration);
    ``cell_px`` the cell side in pixels, scalar or ``(K,)``.

    Along each side (between 15 % and 85 % of its length, away from the
    corners) grey profiles are sampled across the edge (``cv2.remap``,
    bilinear, up to half a cell each way so that they stay inside the black
    border and the quiet zone, at most 3 px); the edge point comes from the
    integral of the profile normalized between its dark and bright ends,
    which is exact for a step blurred by any unit-area kernel, pixel
    integration included. A total-least-squares
    line is fitted to each side's points, refitted once without the points far
    off it (occlusion, clutter), and adjacent lines are intersected. Under a
    pinhole camera without distortion the sides of the square are straight
    lines, so this uses every edge pixel rather than the corner's
    neighbourhood only; on noisy images it beats ``cornerSubPix`` several
    times over (see the tests). A quad keeps its input corners when a side
    has fewer than 4 edge points or a corner would move by more than a cell.
    """
    gray = _as_gray(gray, "gray")
    corners = _in_image(_as_quads(corners, "corners"), gray, "corners")
    cell_px = as_array(cell_px, "cell_px")
    if np.any(cell_px <= 0):
        raise InvalidArgumentError("cell_px", "cell sizes must be positive")
    if cell_px.shape not in ((), (1,), corners.shape[:1] if corners.ndim == 3 else (1,)):
        raise ShapeError("cell_px", f"expected a scalar or one per quad, got {cell_px.shape}")
    iterations = as_int(iterations, "iterations", minimum=0, maximum=100)
    start = np.asarray(corners, dtype=np.float64)
    single = start.ndim == 2
    quads = start[None] if single else start
    refined, _ = _refine_edges(gray, quads, cell_px, iterations)
    return refined[0] if single else refined


_UNIT = np.linspace(-1.0, 1.0, 13)  # profile samples across an edge, in units of the reach
_END = 3  # samples at each end of a profile that give its dark and bright levels
_T_CACHE: dict[int, NDArray[np.float64]] = {}


def _along(m: int) -> NDArray[np.float64]:
    """m positions between 15 % and 85 % of a side (cached)."""
    t = _T_CACHE.get(m)
    if t is None:
        t = _T_CACHE[m] = np.linspace(0.15, 0.85, m)
    return t


def _refine_edges(
    gray: NDArray[np.uint8], quads: NDArray[np.float64], cell_px: ArrayLike, iterations: int
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Batched :func:`refine_corners_edges` -> ``(corners, ok)``; failed quads keep their
    input corners and ``ok`` False.

    Coarse to fine: when half a cell exceeds 6 px, a first pass searches the
    edge over half a cell each way (the contour of a large marker may be the
    inner boundary of the dark band an adaptive threshold leaves along its
    edges, many pixels inside), then ``iterations`` passes over at most 3 px.
    Written with few, whole-batch numpy operations: the per-call overhead,
    not the arithmetic, is what costs here.
    """
    k_quads = quads.shape[0]
    if k_quads == 0:
        return quads.copy(), np.zeros(0, dtype=bool)
    cell = np.broadcast_to(np.asarray(cell_px, dtype=np.float64), (k_quads,))
    n_sides = 4 * k_quads
    c = quads.copy()
    valid = np.ones(k_quads, dtype=bool)
    fine = np.clip(0.5 * cell, 1.0, 3.0)
    coarse = bool(np.any(0.5 * cell > 6.0))
    schedule = [np.maximum(0.5 * cell, 1.0)] if coarse else []
    schedule += [fine] * iterations
    limit = np.maximum(cell, 2.0)
    n_steps = _UNIT.size
    # +1 for quads clockwise on screen (the detector's order), -1 otherwise, so
    # that the normals below point out of the square either way.
    winding = np.repeat(np.where(_signed_area(quads) >= 0, 1.0, -1.0), 4)
    for reach in schedule:
        p0 = c.reshape(n_sides, 2)
        vec = (c[:, _NEXT] - c).reshape(n_sides, 2)
        length = np.sqrt(vec[:, 0] ** 2 + vec[:, 1] ** 2)
        length[length < 1e-9] = 1.0
        # Normal (d_y, -d_x): outward for a clockwise (screen) quad.
        nx = winding * vec[:, 1] / length
        ny = -winding * vec[:, 0] / length
        m = int(np.clip(float(length.max()) / 3.0, 6, 40))
        t = _along(m)
        r_side = np.repeat(reach, 4)  # (S,)
        steps = r_side[:, None] * _UNIT[None, :]  # (S, n)
        bx = p0[:, 0:1] + t[None, :] * vec[:, 0:1]  # (S, m)
        by = p0[:, 1:2] + t[None, :] * vec[:, 1:2]
        map_x = (bx[:, :, None] + steps[:, None, :] * nx[:, None, None]).astype(np.float32)
        map_y = (by[:, :, None] + steps[:, None, :] * ny[:, None, None]).astype(np.float32)
        prof = cv2.remap(
            gray,
            map_x.reshape(-1, n_steps),
            map_y.reshape(-1, n_steps),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        prof = prof.astype(np.float64).reshape(n_sides, m, n_steps)
        lo = prof[:, :, :_END].mean(axis=2)
        hi = prof[:, :, -_END:].mean(axis=2)
        contrast = hi - lo
        good = contrast > 10.0
        # Edge position by the integral of the normalized profile: for a step
        # at s0 blurred by any unit-area kernel, the integral of (1 - b(s))
        # over [-r, r] is s0 + r, exactly, also for the box filter of pixel
        # integration (a 50 %-crossing with linear interpolation is biased by
        # up to 0.1 px there, depending on the sub-pixel phase).
        bright = np.clip(
            (prof - lo[:, :, None]) / np.where(good, contrast, 1.0)[:, :, None], 0.0, 1.0
        )
        dark_sum = n_steps - bright.sum(axis=2) - 0.5 * (2.0 - bright[:, :, 0] - bright[:, :, -1])
        delta = r_side * (_UNIT[1] - _UNIT[0])
        s_cross = delta[:, None] * dark_sum - r_side[:, None]  # (S, m)
        ex = bx + s_cross * nx[:, None]
        ey = by + s_cross * ny[:, None]
        w = good.astype(np.float64)
        enough = (w.sum(axis=1) >= 4).reshape(k_quads, 4).all(axis=1)
        w[np.repeat(~enough, 4)] = 1.0  # keep the fit defined; the quad is reset below
        lnx, lny, off = _fit_lines(ex, ey, w)
        flip = lnx * nx + lny * ny < 0
        lnx[flip] *= -1.0
        lny[flip] *= -1.0
        off[flip] *= -1.0
        new, ok = _line_intersections(
            np.stack([lnx, lny], axis=1).reshape(k_quads, 4, 2), off.reshape(k_quads, 4)
        )
        moved = np.sqrt(((new - quads) ** 2).sum(axis=2)).max(axis=1)
        valid &= ok & enough & (moved <= limit)
        c = np.where(valid[:, None, None], new, quads)
    return c, valid


def _fit_lines(
    x: NDArray[np.float64], y: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Weighted total-least-squares lines ``nx x + ny y = c`` through (S, m) points.

    The normal is perpendicular to the direction of largest spread of the 2 x 2
    weighted covariance (closed form). One robust refit: points more than
    3 x 1.4826 x the median absolute residual (at least 0.05 px) off the first
    line get weight 0.
    """
    w = weights
    for it in range(2):
        wsum = w.sum(axis=1)
        mx = (w * x).sum(axis=1) / wsum
        my = (w * y).sum(axis=1) / wsum
        dx = x - mx[:, None]
        dy = y - my[:, None]
        sxx = (w * dx * dx).sum(axis=1)
        syy = (w * dy * dy).sum(axis=1)
        sxy = (w * dx * dy).sum(axis=1)
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        nx = -np.sin(theta)
        ny = np.cos(theta)
        if it == 1:
            break
        absr = np.abs(dx * nx[:, None] + dy * ny[:, None])
        absr[w <= 0] = np.inf
        count = (w > 0).sum(axis=1)
        med = np.sort(absr, axis=1)[np.arange(x.shape[0]), count // 2]
        new_w = np.where(absr <= np.maximum(4.4478 * med, 0.05)[:, None], w, 0.0)
        if np.any(new_w.sum(axis=1) < 4):
            break
        w = new_w
    return nx, ny, nx * mx + ny * my


def _dedupe(cands: Sequence[Candidate]) -> list[Candidate]:
    """Keep one candidate per physical marker: the same id at nearly the same place.

    Of the candidates of one id within half a marker side of each other, the
    one read with the fewest errors is kept, then the larger (the outer
    contour of the black square rather than an inner one).
    """
    if len(cands) <= 1:
        return list(cands)
    quads = np.stack([c.quad for c in cands])
    area = np.abs(_signed_area(quads))
    centres = quads.mean(axis=1)
    order = sorted(range(len(cands)), key=lambda i: (cands[i].errors, -float(area[i])))
    kept: list[int] = []
    for i in order:
        size = float(np.sqrt(area[i]))
        if any(
            cands[k].marker_id == cands[i].marker_id
            and float(np.hypot(*(centres[k] - centres[i]))) < 0.5 * size
            for k in kept
        ):
            continue
        kept.append(i)
    return [cands[i] for i in kept]


def detect_markers(
    image: ArrayLike,
    *,
    dictionary: str = "alvar",
    params: DetectorParams | None = None,
    expected_ids: Collection[int] | None = None,
) -> list[Detection]:
    """Detect square fiducial markers of ``dictionary`` in an 8-bit image.

    Parameters
    ----------
    image:
        uint8 grey ``(H, W)`` or RGB ``(H, W, 3)`` (RGBA accepted).
    dictionary:
        ``"alvar"`` (thesis default), ``"aruco_original"``,
        ``"apriltag_36h11"`` or any ``cv2.aruco`` predefined dictionary name.
    params:
        :class:`DetectorParams`; defaults suit the thesis camera (800 x 800).
    expected_ids:
        Installed ids (the marker map). Reads of other ids are dropped: with
        ALVAR this is what turns a mirror image (which reads as another valid
        id, see :func:`agvloc.reference.markers.codec.mirror_id`) into a rejection.

    Returns
    -------
    list[Detection]
        Sorted by id, then by the first corner (deterministic).

    Raises
    ------
    InvalidArgumentError, ShapeError
        For a non-uint8, empty or wrongly shaped image, an unknown dictionary
        or an expected id outside it.
    """
    gray = to_gray(image)
    dct = get_dictionary(dictionary)
    p = params if params is not None else DetectorParams()
    if not isinstance(p, DetectorParams):
        raise InvalidArgumentError("params", f"expected DetectorParams, got {type(p).__name__}")
    if expected_ids is not None:
        ids = frozenset(dct.check_id(i, "expected_ids") for i in expected_ids)
        p = DetectorParams(**{**p.__dict__, "expected_ids": ids})
    methods: tuple[Literal["adaptive", "otsu"], ...]
    methods = ("adaptive", "otsu") if p.threshold == "both" else (p.threshold,)
    offset = p.adaptive_offset
    if p.noise_offset_factor > 0 and "adaptive" in methods:
        # Keep the local threshold above the noise: with the offset under
        # about 3 sigma every noisy flat area breaks into thousands of
        # specks, and contour tracing of them dominates the frame time.
        offset = max(offset, p.noise_offset_factor * estimate_noise(gray))
    cands: list[Candidate] = []
    for method in methods:
        binary = binarize(gray, method, block=p.adaptive_block, offset=offset)
        quads = find_quads(binary, min_side_px=p.min_side_px, approx_rate=p.approx_rate)
        cands.extend(decode_quads(gray, quads, dct, p))
    n_content = dct.content_size**2
    kept = _dedupe(cands)
    if not kept:
        return []
    corners = np.stack([order_corners(c.quad, c.orientation) for c in kept])
    side = np.linalg.norm(corners - corners[:, _NEXT], axis=2).mean(axis=1)
    cell_px = side / dct.grid_size
    if p.refine == "edges":
        # Contour vertices lie on the dark boundary pixels, about half a pixel
        # inside the square's edges: start the edge search from corners moved
        # out by that much (along the diagonal), so that one fine pass already
        # sees the whole edge transition inside its window.
        out_dir = corners - corners.mean(axis=1, keepdims=True)
        out_dir /= np.maximum(np.sqrt((out_dir**2).sum(axis=2, keepdims=True)), 1e-9)
        corners = corners + _CONTOUR_INSET * out_dir
        corners, refined_ok = _refine_edges(gray, corners, cell_px, p.refine_passes)
        # A marker whose edges cannot be measured (cut by the frame, smeared
        # by motion) is dropped rather than reported with contour corners
        # that may be pixels off.
        kept = [c for c, ok in zip(kept, refined_ok, strict=True) if ok]
        corners = corners[refined_ok]
    elif p.refine == "subpix":
        corners = np.stack(
            [
                refine_corners(gray, q, float(cp), window_cells=p.refine_window_cells)
                for q, cp in zip(corners, cell_px, strict=True)
            ]
        )
    out = [
        Detection(c.marker_id, q, dct.name, c.errors / n_content)
        for c, q in zip(kept, corners, strict=True)
    ]
    out.sort(key=lambda d: (d.marker_id, float(d.corners[0, 0]), float(d.corners[0, 1])))
    return out


# --------------------------------------------------------------------------- long runs


@dataclass(frozen=True, eq=False)
class FrameResult:
    """The outcome of one frame of :func:`detect_markers_in_files`. Table 4.2, per frame.

    ``error`` is None for a frame that was read and searched (``detections``
    may be empty), else says why the frame was skipped (``detections`` empty).
    """

    source: str
    detections: tuple[Detection, ...]
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def decode_image(data: bytes) -> NDArray[np.uint8]:
    """Encoded 8-bit image bytes (PNG, JPEG, ... as ``cv2.imdecode`` reads them) as grey
    ``(H, W)`` or RGB ``(H, W, 3)`` uint8; an alpha channel is dropped. Not from the thesis:
    file input of Table 4.2's pipeline, the one image decoder of the project.

    Raises
    ------
    InvalidArgumentError
        Naming ``data`` when the bytes are not an image, not 8-bit, empty or of an
        unexpected channel count.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise InvalidArgumentError(
            "data", f"expected encoded image bytes, got {type(data).__name__}"
        )
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InvalidArgumentError("data", "not a readable image")
    if img.dtype != np.uint8:
        raise InvalidArgumentError("data", f"not an 8-bit image ({img.dtype})")
    if img.size == 0:
        raise InvalidArgumentError("data", "an empty image")
    if img.ndim == 3 and img.shape[2] == 3:
        return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    if img.ndim == 3 and img.shape[2] == 4:
        return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGRA2RGB))
    if img.ndim == 2:
        return np.asarray(img, dtype=np.uint8)
    raise InvalidArgumentError("data", f"unexpected image shape {img.shape}")


def read_image_file(path: str | Path) -> NDArray[np.uint8]:
    """An 8-bit PNG/JPEG/... file as grey ``(H, W)`` or RGB ``(H, W, 3)`` uint8
    (:func:`decode_image`). Not from the thesis: file input of Table 4.2's pipeline.

    Raises
    ------
    InvalidArgumentError
        Naming ``path`` when it is not a path, or the file is missing, unreadable, not
        an image, not 8-bit or empty.
    """
    if not isinstance(path, str | Path) or (isinstance(path, str) and not path):
        raise InvalidArgumentError("path", f"expected a file path, got {path!r:.40}")
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InvalidArgumentError("path", f"{p}: cannot be read ({exc.strerror})") from None
    try:
        return decode_image(data)
    except InvalidArgumentError as exc:
        raise InvalidArgumentError("path", f"{p}: {exc.problem}") from None


def detect_markers_in_files(
    paths: Iterable[str | Path],
    *,
    dictionary: str = "alvar",
    params: DetectorParams | None = None,
    expected_ids: Collection[int] | None = None,
) -> Iterator[FrameResult]:
    """Detect markers in a sequence of image files, one :class:`FrameResult` per file.
    Table 4.2, frame by frame.

    A corrupt, missing or unsupported frame is reported in its result and the
    run goes on (a long recording with one bad frame still gives every other
    frame). An unknown dictionary or a bad ``expected_ids`` is an error of the
    whole run and raises before the first frame.
    """
    get_dictionary(dictionary)
    if expected_ids is not None:
        dct = get_dictionary(dictionary)
        expected_ids = frozenset(dct.check_id(i, "expected_ids") for i in expected_ids)
    if isinstance(paths, str | bytes | Path) or not isinstance(paths, Iterable):
        raise InvalidArgumentError("paths", "expected an iterable of file paths")
    if params is not None and not isinstance(params, DetectorParams):
        raise InvalidArgumentError("params", f"not DetectorParams: {type(params).__name__}")
    for path in paths:
        try:
            img = read_image_file(path)
            dets = detect_markers(
                img, dictionary=dictionary, params=params, expected_ids=expected_ids
            )
        except LocalizationError as exc:
            yield FrameResult(str(path), (), str(exc))
            continue
        yield FrameResult(str(path), tuple(dets))
