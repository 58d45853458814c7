"""The reference square-marker detector: the pipeline of thesis Table 4.2 on OpenCV primitives.

Stages (each a public function that can be tested alone):

1. :func:`to_gray` -- "RGB2gray": uint8 RGB (H, W, 3) or grey (H, W) -> grey.
2. :func:`binarize` -- "Otsu algorithm" + "Gray2Binary": global Otsu as the
   thesis prints it, or a local mean (``cv2.adaptiveThreshold``) that survives
   uneven illumination (the default). Dark pixels become 255.
3. :func:`find_quads` -- "Edge detection" + "Quadrilateral detection":
   ``cv2.findContours`` boundaries, ``cv2.approxPolyDP`` to four vertices,
   convexity, and the fast rejection of 4.1.1 ("FAST ACCEPTANCE AND REJECTION
   CRITERIA": quads with too few perimeter pixels, too short sides).
4. :func:`sample_cells` -- "Internal area sampling": the quad is unwarped by a
   homography (``cv2.getPerspectiveTransform`` + ``cv2.warpPerspective``) and
   each cell's mean intensity is read over its central part, for the black
   square and a one-cell quiet-zone ring around it.
5. :func:`classify_cells` -- the cell threshold, the rejection of
   low-contrast and all-black quads (4.1.1 "reject quadrilaterals which have
   all pixels black") and of quads without enough intensity changes in two
   perpendicular directions (4.1.1, last criterion); the black border check.
6. decoding -- "Forward error correction" + "ID extraction": bounded-distance
   matching in the dictionary (:mod:`reference.markers.dictionaries`; for ALVAR
   the same decoder as :func:`reference.markers.codec.decode_cells`). The CRC
   step of Table 4.2 belongs to ARTag, which did not run (errata); see
   :mod:`reference.markers.coding` for it.
7. :func:`refine_corners` -- "Corners extraction": ``cv2.cornerSubPix`` on the
   grey image, window scaled to the cell size.
8. :func:`order_corners` -- corners rotated so that corner 0 is the marker's
   top-left (TL, TR, BR, BL of the marker frame: (-e/2, e/2), (e/2, e/2),
   (e/2, -e/2), (-e/2, -e/2)).

Pixel coordinates use the pixel-centre convention: the centre of the top-left
pixel is (0, 0) (OpenCV's).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from reference.errors import InvalidArgumentError, ShapeError
from reference.markers.dictionaries import MarkerDictionary, get_dictionary

__all__ = [
    "Candidate",
    "Detection",
    "DetectorParams",
    "binarize",
    "classify_cells",
    "decode_candidate",
    "detect_markers",
    "find_quads",
    "order_corners",
    "refine_corners",
    "refine_corners_edges",
    "sample_cells",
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
        c = np.array(self.corners, dtype=np.float64)
        if c.shape != (4, 2):
            raise ShapeError("corners", f"expected shape (4, 2), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise InvalidArgumentError("corners", "contains NaN or infinity")
        c.setflags(write=False)
        object.__setattr__(self, "corners", c)
        object.__setattr__(self, "marker_id", int(self.marker_id))
        object.__setattr__(self, "decode_error", float(self.decode_error))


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
    min_side_px:
        Shortest accepted quad side. 9 cells need about 1.5 px each to be
        sampled at all.
    approx_rate:
        ``approxPolyDP`` tolerance as a fraction of the contour length (0.03,
        as ``cv2.aruco``'s ``polygonalApproxAccuracyRate``).
    min_contrast:
        Smallest accepted difference, grey levels, between the fitted white
        and black levels of a quad (rejects blank, grey and all-black quads).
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
        Half-window of ``"subpix"`` as a fraction of a cell (0.6: the window
        must hold the corner's two edges but not the quiet zone's outer edge,
        one cell out, nor the next cell corner inside).
    """

    threshold: Literal["adaptive", "otsu", "both"] = "adaptive"
    adaptive_block: int = 23
    adaptive_offset: float = 7.0
    min_side_px: float = 12.0
    approx_rate: float = 0.03
    min_contrast: float = 20.0
    max_border_error_rate: float = 0.2
    max_errors: int | None = None
    refine: Literal["edges", "subpix", "none"] = "edges"
    refine_window_cells: float = 0.6
    samples_per_cell: int = 5
    expected_ids: frozenset[int] | None = field(default=None)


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


def _signed_area(quad: NDArray[np.float64]) -> float:
    x, y = quad[:, 0], quad[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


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
    than ``min_side_px``, when the polygon is not convex, or when a corner
    touches the image border (its refinement window would leave the image).
    """
    h, w = binary.shape
    contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    min_len = 4.0 * min_side_px
    quads: list[NDArray[np.float64]] = []
    for cnt in contours:
        if len(cnt) < min_len:
            continue
        approx = cv2.approxPolyDP(cnt, approx_rate * len(cnt), True)
        if len(approx) != 4 or not cv2.isContourConvex(approx):
            continue
        q = approx.reshape(4, 2).astype(np.float64)
        sides = np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)
        if sides.min() < min_side_px:
            continue
        if (q[:, 0].min() < 1 or q[:, 1].min() < 1 or q[:, 0].max() > w - 2
                or q[:, 1].max() > h - 2):
            continue
        if _signed_area(q) < 0:
            q = q[::-1].copy()
        quads.append(q)
    if not quads:
        return np.zeros((0, 4, 2), dtype=np.float64)
    return np.stack(quads)


# --------------------------------------------------------------------------- stage 4


def sample_cells(
    gray: NDArray[np.uint8],
    quad: NDArray[np.float64],
    grid_size: int,
    *,
    samples_per_cell: int = 5,
) -> NDArray[np.float64]:
    """Mean grey level of each cell of the quad's grid plus a one-cell ring around it.

    The quad's corners ``q0..q3`` are the cell-grid points (0, 0), (G, 0),
    (G, G), (0, G) (x along row 0, G = ``grid_size``). The patch is unwarped
    with a homography at ``samples_per_cell`` pixels per cell and each cell's
    mean is taken over its central ``samples_per_cell - 2`` square (the
    outermost samples would straddle cell edges after perspective and blur).
    Returns a ``(G + 2, G + 2)`` array; index ``[r + 1, c + 1]`` is cell
    ``(r, c)`` of the square, the outer ring is the quiet zone.
    """
    s = samples_per_cell
    g = grid_size + 2
    side = g * s
    # Destination pixel centres are integers, so cell-grid point u maps to
    # pixel (u + 1) * s - 0.5.
    lo = s - 0.5
    hi = (grid_size + 1) * s - 0.5
    dst = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], dtype=np.float32)
    m = cv2.getPerspectiveTransform(quad.astype(np.float32), dst)
    patch = cv2.warpPerspective(gray, m, (side, side), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
    cells = patch.reshape(g, s, g, s).astype(np.float64)
    inner = cells[:, 1 : s - 1, :, 1 : s - 1] if s > 2 else cells
    return inner.mean(axis=(1, 3))


# --------------------------------------------------------------------------- stage 5


@lru_cache(maxsize=16)
def _level_design(grid_size: int, border_cells: int) -> tuple[
    NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_],
    NDArray[np.float64], NDArray[np.float64]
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
    return (design, ring_f, border_f, np.linalg.pinv(design[ring_f]),
            np.linalg.pinv(design[border_f]))


def classify_cells(
    means: NDArray[np.float64],
    border_cells: int,
    *,
    min_contrast: float = 20.0,
    max_border_error_rate: float = 0.2,
) -> tuple[NDArray[np.uint8] | None, str]:
    """Black/white content cells from sampled means, or ``(None, reason)``.

    The white level is a plane fitted to the quiet-zone ring, the black level a
    plane fitted to the border cells, and each cell is black when darker than
    the midpoint of the two planes at its position. This is ALVAR's threshold
    (halfway between the ring and border means) made to follow an illumination
    gradient across the marker. Rejections (thesis 4.1.1 fast rejection):
    ``"contrast"`` when white minus black is under ``min_contrast`` somewhere
    on the marker (blank, grey and all-dark quads); ``"border"`` when more than
    ``max_border_error_rate`` of the border cells read white; ``"changes"``
    when the black square has no black/white change along its rows or along
    its columns (an all-black square).
    """
    g = means.shape[0]
    design, ring, border, ring_pinv, border_pinv = _level_design(g - 2, border_cells)
    flat = means.reshape(-1)
    white = design @ (ring_pinv @ flat[ring])
    black = design @ (border_pinv @ flat[border])
    contrast = white - black
    if float(contrast.min()) < min_contrast:
        return None, "contrast"
    dark = (flat < 0.5 * (white + black)).reshape(g, g)
    n_border = int(np.count_nonzero(border))
    border_white = n_border - int(np.count_nonzero(dark.reshape(-1)[border]))
    if border_white > max_border_error_rate * n_border:
        return None, "border"
    b = border_cells
    square = dark[1:-1, 1:-1].astype(np.int8)
    # Changes counted over the black square (border included), so that codes
    # constant along one direction (ARUCO_ORIGINAL id 0) still pass while an
    # all-dark square does not.
    if not (np.any(np.diff(square, axis=0)) and np.any(np.diff(square, axis=1))):
        return None, "changes"
    content = dark[1 + b : g - 1 - b, 1 + b : g - 1 - b].astype(np.uint8)
    return content, "ok"


# --------------------------------------------------------------------------- stage 6-8


@dataclass(frozen=True, eq=False)
class Candidate:
    """A decoded quad before refinement: corners in quad order, id, orientation."""

    quad: NDArray[np.float64]
    marker_id: int
    orientation: int
    errors: int


def decode_candidate(
    gray: NDArray[np.uint8],
    quad: NDArray[np.float64],
    dictionary: MarkerDictionary,
    params: DetectorParams,
) -> Candidate | None:
    """Sample, classify and decode one quad; ``None`` when it is not a marker."""
    means = sample_cells(gray, quad, dictionary.grid_size,
                         samples_per_cell=params.samples_per_cell)
    content, _ = classify_cells(
        means, dictionary.border_cells, min_contrast=params.min_contrast,
        max_border_error_rate=params.max_border_error_rate,
    )
    if content is None:
        return None
    match = dictionary.match(content, params.max_errors)
    if match.marker_id is None:
        return None
    mid = match.marker_id
    if params.expected_ids is not None and mid not in params.expected_ids:
        return None
    return Candidate(quad, mid, match.orientation, match.distance)


def order_corners(quad: NDArray[np.float64], orientation: int) -> NDArray[np.float64]:
    """Corners TL, TR, BR, BL of the marker from the sampled quad and the read's orientation.

    The sampled grid's row 0 runs from ``quad[0]`` to ``quad[1]``; a read with
    ``physical = rot90(canonical, o)`` has the canonical corner ``k`` at the
    physical corner ``(k - o) mod 4``.
    """
    idx = [(k - orientation) % 4 for k in range(4)]
    return np.asarray(quad, dtype=np.float64)[idx]


def refine_corners(
    gray: NDArray[np.uint8],
    corners: NDArray[np.float64],
    cell_px: float,
    *,
    window_cells: float = 0.6,
) -> NDArray[np.float64]:
    """Sub-pixel corners by ``cv2.cornerSubPix`` (gradient orthogonality).

    The half-window is ``window_cells`` of a cell, clipped to 2..8 px; contour
    vertices sit on the dark boundary pixels, about half a pixel inside the
    true edge, which refinement removes.
    """
    half = int(np.clip(round(window_cells * cell_px), 2, 8))
    pts = np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    cv2.cornerSubPix(gray, pts, (half, half), (-1, -1), criteria)
    out = pts.reshape(-1, 2).astype(np.float64)
    # A corner that wandered more than a cell is a refinement failure: keep the
    # contour estimate there.
    bad = np.linalg.norm(out - corners, axis=1) > max(cell_px, 2.0)
    out[bad] = corners[bad]
    return out


def _line_intersections(normals: NDArray[np.float64], offsets: NDArray[np.float64]
                        ) -> NDArray[np.float64] | None:
    """Corner k = intersection of side k-1 and side k (lines n . x = c)."""
    out = np.empty((4, 2))
    for k in range(4):
        a = np.stack([normals[k - 1], normals[k]])
        det = float(np.linalg.det(a))
        if abs(det) < 1e-6:
            return None
        out[k] = np.linalg.solve(a, np.array([offsets[k - 1], offsets[k]]))
    return out


def refine_corners_edges(
    gray: NDArray[np.uint8],
    corners: NDArray[np.float64],
    cell_px: float,
    *,
    iterations: int = 2,
) -> NDArray[np.float64]:
    """Corners as intersections of lines fitted to sub-pixel edge points of the four sides.

    Along each side (between 15 % and 85 % of its length, away from the
    corners) grey profiles are sampled across the edge (``cv2.remap``,
    bilinear, quarter-pixel steps, up to half a cell each way so that they
    stay inside the black border and the quiet zone); the edge point is where
    the profile crosses halfway between its dark and bright ends, the 50 %
    level of a blurred step, unbiased for a symmetric blur. A total-least-
    squares line is fitted to each side's points, refitted once without the
    points more than 3 robust deviations off it (occlusion, clutter), and
    adjacent lines are intersected. Under a pinhole camera without distortion
    the sides of the square are straight lines, so this uses every edge pixel
    rather than the corner's neighbourhood only; on noisy images it beats
    ``cornerSubPix`` several times over (see the tests). Falls back to the
    input corners when a side has too few edge points or a corner moves by
    more than a cell.
    """
    start = np.asarray(corners, dtype=np.float64)
    c = start.copy()
    reach = float(np.clip(0.5 * cell_px, 1.0, 4.0))
    steps = np.arange(-reach, reach + 1e-9, 0.25)
    n_steps = steps.size
    k_end = max(1, n_steps // 5)
    for _ in range(iterations):
        p0 = c
        p1 = np.roll(c, -1, axis=0)
        vec = p1 - p0
        length = np.linalg.norm(vec, axis=1)
        if np.any(length < 1e-9):
            return start
        d = vec / length[:, None]
        n = np.stack([d[:, 1], -d[:, 0]], axis=1)
        outward = np.einsum("ij,ij->i", n, 0.5 * (p0 + p1) - c.mean(axis=0))
        n[outward < 0] *= -1.0
        m = int(np.clip(float(length.mean()) / 2.0, 6, 80))
        t = np.linspace(0.15, 0.85, m)
        base = p0[:, None, :] + t[None, :, None] * vec[:, None, :]  # (4, m, 2)
        pts = base[:, :, None, :] + steps[None, None, :, None] * n[:, None, None, :]
        map_x = np.ascontiguousarray(pts[..., 0].reshape(4 * m, n_steps), dtype=np.float32)
        map_y = np.ascontiguousarray(pts[..., 1].reshape(4 * m, n_steps), dtype=np.float32)
        prof = cv2.remap(gray, map_x, map_y, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
        lo = prof[:, :k_end].mean(axis=1)
        hi = prof[:, -k_end:].mean(axis=1)
        mid = 0.5 * (lo + hi)
        above = prof > mid[:, None]
        idx = np.argmax(above, axis=1)  # first dark-to-bright crossing
        good = ((hi - lo) > 10.0) & (idx > 0)
        j = np.clip(idx, 1, n_steps - 1)
        rows = np.arange(4 * m)
        y0 = prof[rows, j - 1]
        y1 = prof[rows, j]
        rise = np.where(y1 > y0, y1 - y0, 1.0)
        frac = np.clip((mid - y0) / rise, 0.0, 1.0)
        s_cross = (steps[j - 1] + 0.25 * frac).reshape(4, m)
        edge = base + s_cross[..., None] * n[:, None, :]  # (4, m, 2)
        w = good.reshape(4, m).astype(np.float64)
        if np.any(w.sum(axis=1) < 4):
            return start
        normals, offsets = _fit_lines(edge, w)
        flip = np.einsum("ij,ij->i", normals, n) < 0
        normals[flip] *= -1.0
        offsets[flip] *= -1.0
        new = _line_intersections(normals, offsets)
        if new is None or np.max(np.linalg.norm(new - start, axis=1)) > max(cell_px, 2.0):
            return start
        c = new
    return c


def _fit_lines(points: NDArray[np.float64], weights: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted total-least-squares lines n . x = c through (K, m, 2) points.

    One robust refit: points more than 3 x 1.4826 x the median absolute
    residual (at least 0.05 px) off the first line get weight 0.
    """
    w = weights.copy()
    normals = np.zeros((points.shape[0], 2))
    offsets = np.zeros(points.shape[0])
    for _ in range(2):
        wsum = w.sum(axis=1)
        mean = np.einsum("km,kmi->ki", w, points) / wsum[:, None]
        dev = points - mean[:, None, :]
        cov = np.einsum("km,kmi,kmj->kij", w, dev, dev)
        _, vecs = np.linalg.eigh(cov)
        normals = vecs[:, :, 0]  # eigenvector of the smallest eigenvalue
        offsets = np.einsum("ki,ki->k", normals, mean)
        resid = np.einsum("kmi,ki->km", points, normals) - offsets[:, None]
        # Median absolute residual per side over the points still in use
        # (sorted with the unused ones pushed to the end).
        absr = np.where(w > 0, np.abs(resid), np.inf)
        srt = np.sort(absr, axis=1)
        count = (w > 0).sum(axis=1)
        med = srt[np.arange(srt.shape[0]), count // 2]
        new_w = np.where(absr <= np.maximum(3.0 * 1.4826 * med, 0.05)[:, None], w, 0.0)
        if np.any(new_w.sum(axis=1) < 4):
            break
        w = new_w
    return normals, offsets


def _dedupe(cands: Sequence[Candidate]) -> list[Candidate]:
    """Keep one candidate per physical marker: the same id at nearly the same place."""
    kept: list[Candidate] = []
    for c in sorted(cands, key=lambda c: (c.errors, -abs(_signed_area(c.quad)))):
        centre = c.quad.mean(axis=0)
        size = float(np.sqrt(abs(_signed_area(c.quad))))
        if any(k.marker_id == c.marker_id
               and float(np.linalg.norm(k.quad.mean(axis=0) - centre)) < 0.5 * size
               for k in kept):
            continue
        kept.append(c)
    return kept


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
        id, see :func:`reference.markers.codec.mirror_id`) into a rejection.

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
    if expected_ids is not None:
        ids = frozenset(dct.check_id(i, "expected_ids") for i in expected_ids)
        p = DetectorParams(**{**p.__dict__, "expected_ids": ids})
    methods: tuple[Literal["adaptive", "otsu"], ...]
    methods = ("adaptive", "otsu") if p.threshold == "both" else (p.threshold,)
    cands: list[Candidate] = []
    for method in methods:
        binary = binarize(gray, method, block=p.adaptive_block, offset=p.adaptive_offset)
        for quad in find_quads(binary, min_side_px=p.min_side_px, approx_rate=p.approx_rate):
            cand = decode_candidate(gray, quad, dct, p)
            if cand is not None:
                cands.append(cand)
    n_content = dct.content_size**2
    out: list[Detection] = []
    for c in _dedupe(cands):
        corners = order_corners(c.quad, c.orientation)
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
        cell_px = side / dct.grid_size
        if p.refine == "edges":
            corners = refine_corners_edges(gray, corners, cell_px)
        elif p.refine == "subpix":
            corners = refine_corners(gray, corners, cell_px, window_cells=p.refine_window_cells)
        out.append(Detection(c.marker_id, corners, dct.name, c.errors / n_content))
    out.sort(key=lambda d: (d.marker_id, float(d.corners[0, 0]), float(d.corners[0, 1])))
    return out

