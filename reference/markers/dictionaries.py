"""Marker dictionaries the reference detector reads: ALVAR and OpenCV's predefined ones.

A :class:`MarkerDictionary` is a set of square binary codes, each stored in its
four rotations as a packed integer over the ``n x n`` content cells (1 = black,
cell (0, 0) = most significant bit, raster order), with a black border
``border_cells`` wide around the content. The outer side of the black square is
the marker size ``e`` of the marker frame (x right, y up towards content row 0,
z out of the marker; corners TL, TR, BR, BL = (-e/2, e/2), (e/2, e/2),
(e/2, -e/2), (-e/2, -e/2)).

- ``"alvar"``: ALVAR resolution 5, margin 2 (:mod:`agvloc.reference.markers.codec`),
  the format the thesis's ``ar_track_alvar`` read (section 4.1).
- ``"aruco_original"``, ``"apriltag_36h11"`` and the other
  ``cv2.aruco.DICT_*`` names (lower case, without ``DICT_``): bits taken from
  ``cv2.aruco.getPredefinedDictionary(...).bytesList`` through
  ``Dictionary.getBitsFromByteList``, whose bit 1 is a *white* cell (inverted
  here), one-cell black border, rotation 0 = the image OpenCV's
  ``generateImageMarker`` draws. (OpenCV's 36h11 images are rotated 180
  degrees relative to the AprilTag library's; ids agree.)

Decoding is bounded-distance: the nearest code over all ids and rotations,
accepted within ``max_errors`` cells, by default ``(d_min - 1) // 2`` where
``d_min`` is the dictionary's minimum distance between distinct ids (over
rotations), the largest radius at which no read is ambiguous; with the cells'
certainty (:meth:`MarkerDictionary.match_batch`) doubtful cells are erasures
(``2 e + f < d``) and the read must beat every other code word by a soft
margin.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.markers import codec
from agvloc.reference.validation import as_positive

__all__ = [
    "DICTIONARY_NAMES",
    "DictionaryMatch",
    "MarkerDictionary",
    "get_dictionary",
    "marker_cells",
    "marker_image_for",
    "popcount",
    "write_marker_png",
]


def popcount(values: NDArray[np.int64]) -> NDArray[np.int64]:
    """Number of one bits of each non-negative int64 (up to 63 bits).
    Not from the thesis: a helper of the nearest-code search."""
    raw = np.asarray(values) if not isinstance(values, str | bytes) else np.asarray(None)
    if raw.dtype.kind not in "iu" or np.any(raw < 0):
        raise InvalidArgumentError("values", "expected non-negative integers (int64)")
    v = raw.astype(np.int64)
    if hasattr(np, "bitwise_count"):
        return np.bitwise_count(v).astype(np.int64)
    total = np.zeros(v.shape, dtype=np.int64)  # pragma: no cover - numpy < 2
    for shift in range(0, 64, 8):  # pragma: no cover
        total += _POP8[(v >> shift) & 0xFF]
    return total  # pragma: no cover


_POP8 = np.array([bin(v).count("1") for v in range(256)], dtype=np.int64)


def _pack_rows(grid: NDArray[np.uint8]) -> int:
    value = 0
    for b in grid.reshape(-1):
        value = (value << 1) | int(b)
    return value


@dataclass(frozen=True)
class DictionaryMatch:
    """Nearest code word of a read: id, rotation ``o`` (physical = rot90(canonical, o)),
    and Hamming distance in cells; ``marker_id`` is None when rejected.
    Thesis 4.1.2 (identification), generalized to any dictionary."""

    marker_id: int | None
    orientation: int
    distance: int


@dataclass(frozen=True, eq=False)
class MarkerDictionary:
    """A square binary marker dictionary (see the module docstring).
    Thesis section 4.1 (ALVAR) and OpenCV's dictionaries, not in the thesis.

    Attributes
    ----------
    name:
        Public name (``"alvar"``, ``"aruco_original"``, ``"apriltag_36h11"``...).
    content_size:
        Content cells per side (5 for ALVAR and ARUCO_ORIGINAL, 6 for 36h11).
    border_cells:
        Black border width in cells (2 for ALVAR, 1 for OpenCV's).
    contents:
        ``(N, n, n)`` uint8 canonical content grids, 1 = black.
    min_distance:
        Minimum Hamming distance between the code words of two distinct ids,
        over all their rotations (4 for ALVAR, 11 for 36h11, only 1 for
        ARUCO_ORIGINAL, whose ids 255 and 1022 differ in one cell after a
        rotation).
    max_errors:
        Default acceptance radius of :meth:`match`: ``(min_distance - 1) // 2``.
    decode_distance:
        Minimum distance between any two code words a read may be matched
        to: distinct ids in any rotations, and distinct rotations of one id
        (for ids not in ``orientation_ambiguous_ids``); the ``d`` of the
        errors-and-erasures bound of :meth:`match_batch`.
    orientation_ambiguous_ids:
        Ids whose own rotations lie within ``2 max_errors`` cells of each other,
        so that the read cannot fix which corner is the first: ARUCO_ORIGINAL's
        id 1023 is the same in every rotation. :meth:`match` rejects them,
        since a detection with an undefined corner order gives a wrong pose.
    """

    name: str
    content_size: int
    border_cells: int
    contents: NDArray[np.uint8] = field(repr=False)
    min_distance: int
    max_errors: int
    templates: NDArray[np.int64] = field(repr=False)
    orientation_ambiguous_ids: frozenset[int] = frozenset()
    decode_distance: int = 1

    @property
    def size(self) -> int:
        """Number of ids (the thesis's "marker library size", ch. 4 intro item 5)."""
        return int(self.contents.shape[0])

    @property
    def grid_size(self) -> int:
        """Side of the black square in cells (content + 2 borders)."""
        return self.content_size + 2 * self.border_cells

    def check_id(self, marker_id: object, name: str = "marker_id") -> int:
        """Return ``marker_id`` as an int in ``0..size-1`` or raise InvalidArgumentError."""
        if isinstance(marker_id, bool) or not isinstance(marker_id, (int, np.integer)):
            raise InvalidArgumentError(name, f"must be an integer, got {type(marker_id).__name__}")
        v = int(marker_id)
        if not 0 <= v < self.size:
            raise InvalidArgumentError(
                name, f"dictionary {self.name!r} has ids 0..{self.size - 1}, got {v}"
            )
        return v

    def cells(self, marker_id: int) -> NDArray[np.uint8]:
        """The whole black square of ``marker_id`` as cells, 1 = black, row 0 on top."""
        mid = self.check_id(marker_id)
        g = self.grid_size
        grid = np.ones((g, g), dtype=np.uint8)
        b = self.border_cells
        grid[b : b + self.content_size, b : b + self.content_size] = self.contents[mid]
        return grid

    def match(self, content: ArrayLike, max_errors: int | None = None) -> DictionaryMatch:
        """Nearest code word of a physical ``(n, n)`` content read (1 = black).

        Uniform reads (all black or all white) are always rejected: they are
        what a blank or occluded square gives (ALVAR's phantom ids 0 and 255).
        """
        arr = np.asarray(content)
        n = self.content_size
        if arr.shape != (n, n):
            raise ShapeError("content", f"expected shape ({n}, {n}), got {arr.shape}")
        radius = self._radius(max_errors)
        black = int(np.count_nonzero(arr))
        if black in (0, n * n):
            return DictionaryMatch(None, -1, 0)
        word = _pack_rows(arr.astype(np.uint8))
        dist = popcount(self.templates ^ word)
        flat = int(np.argmin(dist))
        mid, o = divmod(flat, 4)
        d = int(dist[mid, o])
        if d > radius or (mid in self.orientation_ambiguous_ids):
            return DictionaryMatch(None, o, d)
        return DictionaryMatch(mid, o, d)

    def match_batch(
        self,
        contents: ArrayLike,
        max_errors: int | None = None,
        erasures: ArrayLike | None = None,
        levels: ArrayLike | None = None,
        min_soft_gap: float | None = None,
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """:meth:`match` over ``(K, n, n)`` reads: ``(ids, orientations, distances)``,
        id -1 where rejected.

        ``erasures`` (``(K, n, n)`` bool, optional) marks cells read too close
        to the threshold to trust. They are left out of the distance, and a
        read is accepted only when ``2 e + f < decode_distance`` (``e`` cells
        in error among the trusted ones, ``f`` erasures), the classical bound
        for unique errors-and-erasures decoding, besides ``e <= max_errors``.
        A read of a few confident cells plus many doubtful ones (a small,
        blurred or oblique marker) is thus rejected instead of being pulled to
        the nearest code word of another id.

        ``levels`` (``(K, n, n)``, optional) are the cells' normalized
        brightness (0 = the black level, 1 = the white level). With them the
        read must also be *soft*-unambiguous: its soft distance
        ``sum |level - expected|`` to the accepted code word must be smaller
        than to every other (id, rotation) code word by at least
        ``min_soft_gap`` cells (default ``max(0.5, decode_distance / 4)``: 1
        cell for ALVAR, 2.75 for 36h11, 0.5 for ARUCO_ORIGINAL, whose
        nearest ids differ in a single cell). Blur of a small oblique marker leaves cells
        grey yet on the "right" side of the threshold; this catches the read
        that is one confident cell away from a wrong id and three grey cells
        away from the right one.
        """
        arr = np.asarray(contents)
        n = self.content_size
        if arr.ndim != 3 or arr.shape[1:] != (n, n):
            raise ShapeError("contents", f"expected shape (K, {n}, {n}), got {arr.shape}")
        radius = self._radius(max_errors)
        k = arr.shape[0]
        flat = arr.reshape(k, n * n).astype(np.int64)
        words = flat @ self._weights
        if erasures is None:
            trust = np.full(k, (np.int64(1) << (n * n)) - 1, dtype=np.int64)
            n_erased = np.zeros(k, dtype=np.int64)
        else:
            er = np.asarray(erasures, dtype=bool).reshape(k, n * n)
            n_erased = er.sum(axis=1).astype(np.int64)
            trust = (~er).astype(np.int64) @ self._weights
        diff = (words[:, None, None] ^ self.templates[None]) & trust[:, None, None]
        dist = popcount(diff).reshape(k, -1)
        best = np.argmin(dist, axis=1)
        d = dist[np.arange(k), best]
        ids, orient = np.divmod(best, 4)
        black = flat.sum(axis=1)
        reject = (d > radius) | (black == 0) | (black == n * n)
        reject |= 2 * d + n_erased >= self.decode_distance
        if levels is not None and k:
            gap = max(0.5, self.decode_distance / 4) if min_soft_gap is None else min_soft_gap
            reject |= (
                self._soft_gap(np.asarray(levels, dtype=np.float64).reshape(k, n * n), dist, best)
                < gap
            )
        if self.orientation_ambiguous_ids:
            reject |= self._ambiguous_mask[ids]
        ids = np.where(reject, -1, ids)
        return ids.astype(np.int64), orient.astype(np.int64), (d + n_erased).astype(np.int64)

    @property
    def _ambiguous_mask(self) -> NDArray[np.bool_]:
        cached = self.__dict__.get("_ambiguous_cache")
        if cached is None:
            cached = np.zeros(self.size, dtype=bool)
            cached[list(self.orientation_ambiguous_ids)] = True
            object.__setattr__(self, "_ambiguous_cache", cached)
        return cached

    def _soft_gap(
        self, levels: NDArray[np.float64], dist: NDArray[np.int64], best: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """Soft distance of the runner-up minus that of the hard-best code word.

        The runner-up is searched among the 16 code words nearest in hard
        distance (a far code word cannot be soft-near: every cell it gets
        wrong costs at least 0.35 with the default erasure band).
        """
        n_words = dist.shape[1]
        m = min(16, n_words)
        near = np.argpartition(dist, m - 1, axis=1)[:, :m]  # (K, m)
        tmpl = self._template_bits[near]  # (K, m, n2) 1 = black
        level = np.clip(levels, 0.0, 1.0)[:, None, :]
        soft = np.abs(level - (1.0 - tmpl)).sum(axis=2)  # (K, m)
        is_best = near == best[:, None]
        best_soft = np.where(is_best, soft, np.inf).min(axis=1)
        other = np.where(is_best, np.inf, soft).min(axis=1)
        return other - best_soft

    @property
    def _template_bits(self) -> NDArray[np.float64]:
        """(N * 4, n*n) float 0/1 bits of every (id, rotation) code word, cached."""
        cached = self.__dict__.get("_bits_cache")
        if cached is None:
            n = self.content_size
            rot = np.stack([np.rot90(self.contents, o, axes=(1, 2)) for o in range(4)], axis=1)
            cached = rot.reshape(-1, n * n).astype(np.float64)
            object.__setattr__(self, "_bits_cache", cached)
        return cached

    @property
    def _weights(self) -> NDArray[np.int64]:
        n2 = self.content_size**2
        return (np.int64(1) << np.arange(n2 - 1, -1, -1, dtype=np.int64)).astype(np.int64)

    def _radius(self, max_errors: int | None) -> int:
        radius = self.max_errors if max_errors is None else int(max_errors)
        if radius < 0 or 2 * radius >= self.min_distance:
            raise InvalidArgumentError(
                "max_errors",
                f"must be 0..{(self.min_distance - 1) // 2} for {self.name!r} "
                f"(minimum distance {self.min_distance}), got {radius}",
            )
        return radius


def _build(
    name: str, contents: NDArray[np.uint8], border: int, max_errors: int | None = None
) -> MarkerDictionary:
    n = contents.shape[1]
    templates = np.zeros((contents.shape[0], 4), dtype=np.int64)
    for mid, c in enumerate(contents):
        for o in range(4):
            templates[mid, o] = _pack_rows(np.rot90(c, o))
    n_ids = templates.shape[0]
    flat = templates.reshape(-1)
    # Minimum distance between distinct ids over all rotations, blockwise to
    # keep memory small for 2000-id dictionaries.
    dmin = n * n
    for start in range(0, n_ids, 256):
        stop = min(start + 256, n_ids)
        block = (
            popcount(templates[start:stop, 0, None] ^ flat[None, :])
            .reshape(stop - start, n_ids, 4)
            .min(axis=2)
        )
        block[np.arange(stop - start), np.arange(start, stop)] = n * n + 1
        dmin = min(dmin, int(block.min()))
    radius = (dmin - 1) // 2 if max_errors is None else max_errors
    self_dist = popcount(templates[:, 1:] ^ templates[:, :1]).min(axis=1)
    ambiguous = frozenset(int(i) for i in np.nonzero(self_dist <= 2 * radius)[0])
    usable = np.setdiff1d(np.arange(n_ids), np.array(sorted(ambiguous), dtype=np.int64))
    d_decode = min(dmin, int(self_dist[usable].min())) if usable.size else dmin
    return MarkerDictionary(name, n, border, contents, dmin, radius, templates, ambiguous, d_decode)


_CV_PREFIX = "DICT_"


def _cv_names() -> tuple[str, ...]:
    return tuple(
        sorted(a[len(_CV_PREFIX) :].lower() for a in dir(cv2.aruco) if a.startswith(_CV_PREFIX))
    )


#: Every dictionary name :func:`get_dictionary` accepts.
DICTIONARY_NAMES: tuple[str, ...] = ("alvar", *_cv_names())


@cache
def get_dictionary(name: str = "alvar") -> MarkerDictionary:
    """The dictionary called ``name`` (see :data:`DICTIONARY_NAMES`), built once.
    Thesis section 4.1 (ALVAR) and OpenCV's dictionaries, not in the thesis.

    Raises
    ------
    InvalidArgumentError
        If ``name`` is not a known dictionary.
    """
    if not isinstance(name, str) or name.lower() not in DICTIONARY_NAMES:
        raise InvalidArgumentError(
            "dictionary",
            f"unknown dictionary {name!r}; known: alvar, aruco_original, "
            "apriltag_36h11 and the other cv2.aruco DICT_* names in lower case",
        )
    key = name.lower()
    if key == "alvar":
        contents = np.stack([codec.alvar_content(i) for i in range(codec.ALVAR_NUM_IDS)])
        # ALVAR: d_min 4 under rotation, radius 1 (see codec).
        return _build("alvar", contents, codec.ALVAR_MARGIN)
    cv_dict = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, _CV_PREFIX + key.upper()))
    n = int(cv_dict.markerSize)
    bytes_list = cv_dict.bytesList
    contents = np.stack(
        [
            1 - cv2.aruco.Dictionary.getBitsFromByteList(bytes_list[i : i + 1], n)
            for i in range(bytes_list.shape[0])
        ]
    ).astype(np.uint8)
    return _build(key, contents, 1)


def marker_cells(marker_id: int, dictionary: str = "alvar") -> NDArray[np.uint8]:
    """The black square of ``marker_id`` in ``dictionary`` as cells (1 = black).
    Thesis section 4.1, Fig. 4.2, for any dictionary."""
    return get_dictionary(dictionary).cells(marker_id)


def marker_image_for(
    marker_id: int,
    dictionary: str = "alvar",
    pixels_per_cell: int = 10,
    quiet_zone_cells: int = 1,
) -> NDArray[np.uint8]:
    """Marker image of any dictionary: 0 black, 255 white, white quiet zone around.
    Thesis section 4.1, Fig. 4.2, for any dictionary.

    For ``"alvar"`` this equals :func:`agvloc.reference.markers.codec.marker_image`;
    for OpenCV dictionaries the black square equals
    ``cv2.aruco.generateImageMarker(id, side, borderBits=1)`` (tested).
    """
    return codec.cells_to_image(
        marker_cells(marker_id, dictionary), pixels_per_cell, quiet_zone_cells
    )


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + tag
        + data
        + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    )


def write_marker_png(
    path: str | Path,
    marker_id: int,
    marker_size_m: float,
    *,
    dictionary: str = "alvar",
    pixels_per_cell: int = 10,
    quiet_zone_cells: int = 1,
) -> Path:
    """Write a printable 8-bit grey PNG whose black square prints ``marker_size_m`` wide.
    Not from the thesis: printing helper.

    The physical scale is recorded in the PNG ``pHYs`` chunk (pixels per metre,
    which printers and image viewers honour) and, with the id and dictionary, in
    ``tEXt`` chunks (``agvloc:marker_size_m``, ``agvloc:dictionary``,
    ``agvloc:marker_id``). Returns the path written.

    Raises
    ------
    InvalidArgumentError
        For a non-positive size, an unknown dictionary or id, or bad cell counts.
    """
    if not isinstance(path, str | Path):
        raise InvalidArgumentError("path", f"expected a file path, got {type(path).__name__}")
    size = as_positive(marker_size_m, "marker_size_m")
    if not 1e-6 <= size <= 1e3:  # the DPI written must be a finite, positive integer
        raise InvalidArgumentError("marker_size_m", f"must be in [1e-6, 1e3] m, got {size!r}")
    dct = get_dictionary(dictionary)
    img = marker_image_for(marker_id, dictionary, pixels_per_cell, quiet_zone_cells)
    px_per_m = round(dct.grid_size * pixels_per_cell / size)
    h, w = img.shape
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))
    text = {
        "agvloc:dictionary": dct.name,
        "agvloc:marker_id": str(int(marker_id)),
        "agvloc:marker_size_m": repr(size),
        "agvloc:quiet_zone_cells": str(int(quiet_zone_cells)),
    }
    png = b"\x89PNG\r\n\x1a\n"
    png += _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
    png += _png_chunk(b"pHYs", struct.pack(">IIB", px_per_m, px_per_m, 1))
    for key, value in text.items():
        png += _png_chunk(b"tEXt", key.encode("latin-1") + b"\x00" + value.encode("latin-1"))
    png += _png_chunk(b"IDAT", zlib.compress(raw, 9))
    png += _png_chunk(b"IEND", b"")
    out = Path(path)
    out.write_bytes(png)
    return out
