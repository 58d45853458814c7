"""Synthetic marker frames with exactly known corners, for tests and quick experiments.

A marker is drawn by *inverse mapping*: every supersample of every pixel is
mapped through the inverse homography into the marker's cell grid and takes
the colour of the cell it falls in, so the image is the area average (box
filter, ``supersample``^2 samples per pixel) of the exact piecewise-constant
pattern under the perspective map. No texture is resampled, so edges carry no
interpolation or aliasing bias: the known corners are the ground truth to a
small fraction of a pixel, independent of the detector and of OpenGL (the
golden sets of ``fixtures/golden/`` are the rendered counterpart).

The box filter is sampled on a regular ``supersample x supersample`` grid per
pixel, so a pixel's coverage is quantized to steps of 1/supersample along each
axis: an edge within a fraction of a degree of a pixel row or column comes out
as a staircase, which can bias a line fitted to it by up to about
1/(2 supersample) px at its ends. Use a larger ``supersample``, or edges at
least a couple of degrees off the axes, where sub-0.1 px truth matters.

Pixel coordinates: pixel-centre convention, the centre of the top-left pixel
is (0, 0), pixel ``(r, c)`` covers ``[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]``.
Noise: the thesis's additive white Gaussian noise, N(0, 0.007) on a 0..1
scale, independent per pixel (section 7.3.2), drawn from a seeded generator.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.markers.dictionaries import get_dictionary
from agvloc.reference.validation import (
    as_array,
    as_int,
    as_positive,
    as_rng,
    as_rotation,
    as_scalar,
)

__all__ = [
    "THESIS_PIXEL_NOISE",
    "add_pixel_noise",
    "draw_cells",
    "draw_marker",
    "marker_corners_in_image",
]

#: Standard deviation of the thesis's per-pixel Gaussian noise on a 0..1 scale (7.3.2).
THESIS_PIXEL_NOISE = 0.007


def _homography_unit_to_quad(corners: NDArray[np.float64]) -> NDArray[np.float64]:
    src = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    return np.asarray(
        cv2.getPerspectiveTransform(src.astype(np.float32), corners.astype(np.float32)),
        dtype=np.float64,
    )


def draw_cells(
    canvas: ArrayLike,
    cells: ArrayLike,
    corners: ArrayLike,
    *,
    quiet_zone_cells: int = 1,
    supersample: int = 4,
    black: float = 0.0,
    white: float = 255.0,
) -> NDArray[np.float64]:
    """Composite a black-is-1 cell grid onto a grey canvas, its outer square at ``corners``.
    Not from the thesis: synthetic test frames.

    Parameters
    ----------
    canvas:
        ``(H, W)`` grey background (any real dtype); not modified.
    cells:
        ``(G, G)`` grid, 1 = black, row 0 = the top edge (``corners[0]`` to
        ``corners[1]``).
    corners:
        ``(4, 2)`` pixel positions of the grid's outer corners TL, TR, BR, BL
        (cell-grid points (0, 0), (G, 0), (G, G), (0, G)).
    quiet_zone_cells:
        White cells drawn around the grid (part of the marker's print).
    supersample:
        Samples per pixel and axis (box filter). 4 quantizes each pixel's coverage to
        1/16, which leaves a staircase on edges a few degrees off a pixel row: a
        sub-pixel corner refiner was measured up to about 0.2 px off on it (0.34 px at
        4, 0.16 px at 16 for the same OpenCV-refined marker, docs/ecosystem). Raise it
        where corners are compared tighter than about 0.4 px; the cost grows with its
        square.

    Returns
    -------
    ``(H, W)`` float64 image.
    """
    bg = as_array(canvas, "canvas", (None, None))
    grid = as_array(cells, "cells")
    if grid.ndim != 2 or grid.shape[0] != grid.shape[1] or grid.shape[0] == 0:
        raise ShapeError("cells", f"expected a square (G, G) grid, got {grid.shape}")
    if not np.all((grid == 0) | (grid == 1)):
        raise InvalidArgumentError("cells", "cells must be 0 (white) or 1 (black)")
    quad = as_array(corners, "corners", (4, 2))
    if np.abs(quad).max() > 1e7:  # pixel indices must fit; no image is 10^7 px wide
        raise InvalidArgumentError("corners", "beyond 1e7 px")
    quiet_zone_cells = as_int(quiet_zone_cells, "quiet_zone_cells", minimum=0, maximum=1000)
    # supersample^2 samples per pixel: 64 is far past any anti-aliasing need
    supersample = as_int(supersample, "supersample", minimum=1, maximum=64)
    black = as_scalar(black, "black")
    white = as_scalar(white, "white")
    g = grid.shape[0]
    q = quiet_zone_cells
    # Padded grid: value 1 black, 0 white, -1 outside the print.
    padded = np.pad(grid.astype(np.int8), q, constant_values=0)
    hom = _homography_unit_to_quad(quad)  # unit square of the G-cell grid -> image
    inv = np.linalg.inv(hom)
    # Bounding box of the print (grid + quiet zone) in the image.
    lo, hi = -q / g, 1 + q / g
    box = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]])
    proj = np.c_[box, np.ones(4)] @ hom.T
    if np.any(proj[:, 2] <= 0):
        raise InvalidArgumentError("corners", "the marker's print crosses the horizon")
    pts = proj[:, :2] / proj[:, 2:]
    h, w = bg.shape
    x0 = int(max(0, np.floor(pts[:, 0].min() - 1)))
    x1 = int(min(w - 1, np.ceil(pts[:, 0].max() + 1)))
    y0 = int(max(0, np.floor(pts[:, 1].min() - 1)))
    y1 = int(min(h - 1, np.ceil(pts[:, 1].max() + 1)))
    out = bg.copy()
    if x1 < x0 or y1 < y0:
        return out
    s = supersample
    offs = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(x0, x1 + 1)[:, None] + offs[None, :]).reshape(-1)
    ys = (np.arange(y0, y1 + 1)[:, None] + offs[None, :]).reshape(-1)
    gx, gy = np.meshgrid(xs, ys)
    den = inv[2, 0] * gx + inv[2, 1] * gy + inv[2, 2]
    u = (inv[0, 0] * gx + inv[0, 1] * gy + inv[0, 2]) / den * g + q
    v = (inv[1, 0] * gx + inv[1, 1] * gy + inv[1, 2]) / den * g + q
    inside = (u >= 0) & (u < g + 2 * q) & (v >= 0) & (v < g + 2 * q)
    col = np.clip(np.floor(u), 0, g + 2 * q - 1).astype(np.intp)
    row = np.clip(np.floor(v), 0, g + 2 * q - 1).astype(np.intp)
    value = np.where(padded[row, col] == 1, black, white)
    bg_sub = np.repeat(np.repeat(bg[y0 : y1 + 1, x0 : x1 + 1], s, axis=0), s, axis=1)
    mixed = np.where(inside, value, bg_sub)
    ny, nx = y1 - y0 + 1, x1 - x0 + 1
    out[y0 : y1 + 1, x0 : x1 + 1] = mixed.reshape(ny, s, nx, s).mean(axis=(1, 3))
    return out


def draw_marker(
    canvas: ArrayLike,
    marker_id: int,
    corners: ArrayLike,
    *,
    dictionary: str = "alvar",
    quiet_zone_cells: int = 1,
    supersample: int = 4,
    black: float = 0.0,
    white: float = 255.0,
) -> NDArray[np.float64]:
    """Composite marker ``marker_id`` of ``dictionary`` with its black square at ``corners``.
    Not from the thesis: synthetic test frames.

    ``corners`` are TL, TR, BR, BL of the marker frame (the order
    :class:`agvloc.reference.markers.detector.Detection` reports). See
    :func:`draw_cells`.
    """
    cells = get_dictionary(dictionary).cells(marker_id)
    return draw_cells(
        canvas,
        cells,
        corners,
        quiet_zone_cells=quiet_zone_cells,
        supersample=supersample,
        black=black,
        white=white,
    )


def add_pixel_noise(
    image: ArrayLike,
    sigma: float = THESIS_PIXEL_NOISE,
    *,
    rng: np.random.Generator | int | None = None,
) -> NDArray[np.uint8]:
    """The thesis's camera noise on an image of grey levels 0..255, quantized to uint8.
    Thesis section 7.3.2, Table 7.3 (camera noise N(0, 0.007) on a 0..1 scale).

    ``out = rint(clip(image / 255 + n, 0, 1) * 255)`` with ``n = sigma z`` and ``z``
    standard normal, drawn independently for every pixel and channel, in C order of
    the image array. The arithmetic is float32 (the image and ``z`` as float32, ``z``
    from ``Generator.standard_normal(..., dtype=float32)``) and ``rint`` rounds half to
    even: the golden sets' noisy frames (``fixtures/golden``) are this function's output
    for their seeds, bit for bit. ``sigma = 0`` returns ``rint(clip(image, 0, 255))``
    (a copy of a uint8 image).

    ``image``: any real array, uint8 or float (a synthetic frame of
    :func:`draw_marker`); values outside 0..255 are clipped. ``rng``: a
    ``numpy.random.Generator``, a non-negative seed, or None (fresh entropy); keyword
    only, so that a seed is never taken for ``sigma``. The same seed gives the same
    frame wherever numpy's ``standard_normal`` stream is the same (PCG64, ziggurat).
    NumPy keeps bit generators stable but does not promise the distribution methods'
    streams across releases (NEP 19): the committed noisy golden frames pin the stream,
    and ``tests/test_golden.py`` fails if a numpy upgrade changes it.
    """
    img = as_array(image, "image")
    sd = as_positive(sigma, "sigma", allow_zero=True)
    gen = as_rng(rng)
    if sd == 0:
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)
    noise = gen.standard_normal(img.shape, dtype=np.float32)
    out = np.clip(
        img.astype(np.float32) * np.float32(1.0 / 255.0) + noise * np.float32(sd),
        np.float32(0.0),
        np.float32(1.0),
    )
    return np.rint(out * np.float32(255.0)).astype(np.uint8)


def marker_corners_in_image(
    K: ArrayLike, R_t_c: ArrayLike, t_t_c: ArrayLike, marker_size: float
) -> NDArray[np.float64]:
    """Pixel positions of a marker's corners TL, TR, BR, BL seen by a pinhole camera.

    ``p_c = R_t_c p_t + t_t_c`` with the corners ``(-e/2, e/2, 0)``,
    ``(e/2, e/2, 0)``, ``(e/2, -e/2, 0)``, ``(-e/2, -e/2, 0)`` of the marker
    frame (x right, y up, z out of the marker), camera optical frame (z
    forward, x right, y down), ``uv = K p_c / z`` (eqs 3.6-3.7 with the depth
    division). Raises if a corner is not in front of the camera.
    """
    k = as_array(K, "K", (3, 3))
    r = as_rotation(R_t_c, "R_t_c")
    t = as_array(t_t_c, "t_t_c", (3,))
    e = as_positive(marker_size, "marker_size")
    obj = 0.5 * e * np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], dtype=np.float64)
    pc = obj @ r.T + t
    if np.any(pc[:, 2] <= 1e-9):
        raise InvalidArgumentError("t_t_c", "a marker corner is not in front of the camera")
    uvw = pc @ k.T
    return uvw[:, :2] / uvw[:, 2:]
