"""ALVAR marker codec, resolution 5, margin 2 (ids 0..255).

The thesis (section 4.1, Fig. 4.2) describes "9 x 9 units, a 2-unit border and a
5 x 5 data grid"; that is the default marker of ALVAR, the library behind ROS
``ar_track_alvar`` which the thesis ran (Appendix B, node
``individualMarkersNoKinect``). The "10 id bits + 15 redundant bits, CRC-16"
sentences of 4.1.2 describe ARTag, which did *not* run (see ``docs/errata.md``);
the CRC and parity steps of 4.1.2 are implemented on their own in
:mod:`agvloc.reference.markers.coding`.

Cell grid
---------
``alvar_cells(id)`` is a 9 x 9 array, ``1`` = black, row 0 = the top of the
printed marker (towards the marker frame's +y, "north"), column 0 = its left
(towards -x). Rows/columns 0, 1, 7, 8 are the black border. The 5 x 5 content
grid (row ``j`` from the top, column ``i`` from the left) holds

- a fixed "resolution line" in row 2: white, black, white, black, white;
- fixed orientation cells in column 2: rows 0, 1 black, rows 3, 4 white;
- 16 code cells, in raster order (0,0) (0,1) (0,3) (0,4) (1,0) (1,1) (1,3)
  (1,4) (3,0) (3,1) (3,3) (3,4) (4,0) (4,1) (4,3) (4,4), holding
  ``hamming84(id >> 4) || hamming84(id & 15)``.

``hamming84`` is the extended Hamming SECDED code: a nibble ``d3 d5 d6 d7``
(most significant bit first) becomes the word ``p1 p2 d3 p4 d5 d6 d7 p8`` at
positions 1..8 with ``p1 = d3^d5^d7``, ``p2 = d3^d6^d7``, ``p4 = d5^d6^d7`` and
``p8`` the XOR of positions 1..7. (ALVAR ``Bitset.cpp``/``Marker.cpp``; facts
collected in the project's marker notes and verified by the tests against the
worked examples 0001 -> 11010010 and id 1 -> 0000000011010010.)

Orientation
-----------
A marker seen rotated is read as ``physical = numpy.rot90(canonical, o)``: the
canonical cell ``(j, i)`` lands on the physical cell ``(j, i)``, ``(4-i, j)``,
``(4-j, 4-i)``, ``(i, 4-j)`` for ``o = 0, 1, 2, 3`` (a counter-clockwise turn of
``90 o`` degrees as the grid is drawn, row 0 on top).

Two decoders
------------
``decode_cells(..., method="alvar")`` reproduces ALVAR: orientation by the
fewest fixed-cell disagreements, per-block SECDED (one error corrected per
block, a double error rejects the marker) and ``decode_error = (fixed-cell
disagreements + corrected bits) / 25``. It has ALVAR's weaknesses: an all-white
interior decodes as id 0 (4 fixed-cell disagreements, decode error 0.16; ALVAR's
acceptance test averages it with a zero margin error to exactly its default
``max_new_marker_error`` 0.08, so it is accepted) and an all-black interior as
id 255 (5 disagreements, 0.2, averaged 0.1).

``decode_cells(..., method="strict")`` (the default) is a bounded-distance
decoder over the whole 25-cell content: it finds the nearest of the
256 x 4 rotated code words and accepts it only within ``max_errors`` cells
(default 1). The minimum distance between two rotated code words of distinct
(id, rotation) pairs is 4 cells (tested), so radius 1 is the largest radius at
which every accepted word is unambiguous, every single-cell error (code *or*
fixed cell) is corrected, and every double error is rejected rather than
miscorrected. All-white (distance 4 from id 0) and all-black (distance 5 from
id 255) are rejected with ``status="uniform"``.

Mirror images
-------------
The content layout is symmetric under a left-right flip except for the code
cells, and the flip maps each SECDED word to another valid SECDED word, so the
mirror image of marker ``a`` *is* the marker ``mirror_id(a)`` cell for cell
(1 <-> 10, 5 <-> 14, ...; 16 ids are their own mirror image, so the notes'
"every mirror image reads as another id" holds for 240 of the 256). No decoder
can tell them apart from the cells, nor from the quad's winding: a mirror seen
from the front winds like a marker. The reference therefore

- publishes the pairing (:func:`mirror_id`) and a mirror-safe id set
  (:data:`MIRROR_SAFE_IDS`, 136 ids: one of each pair plus the self-mirror
  ones) for new installations;
- given the installed ids (``expected_ids``), reports a read whose id is not
  installed but whose mirror partner is as ``status="mirrored"`` (no id)
  instead of returning a wrong marker, and the detector drops reads outside
  the installed set.

The thesis's own map (Tables A.5-A.6, ids 0-29) installs 12 ids whose mirror
partners are installed too (1/10, 2/13, 3/7, 5/14, 6/9, 8/12): there a mirror
image is indistinguishable from a real marker, which only a map-consistency
check on the resulting pose can catch. ALVAR's only guard is dropping poses
whose z axis faces away from the camera, which a mirror seen from the front
does not trigger.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.validation import as_array, as_int

__all__ = [
    "ALVAR_CONTENT_SIZE",
    "ALVAR_GRID_SIZE",
    "ALVAR_MARGIN",
    "ALVAR_MAX_NEW_MARKER_ERROR",
    "ALVAR_NUM_IDS",
    "CODE_CELLS",
    "FIXED_CELLS",
    "MIRROR_SAFE_IDS",
    "DecodeResult",
    "alvar_cells",
    "alvar_code_bits",
    "alvar_content",
    "cells_to_image",
    "decode_cells",
    "hamming84_decode",
    "hamming84_encode",
    "marker_image",
    "mirror_id",
    "rotate_content",
]

#: Content grid side (ALVAR ``marker_resolution`` default 5).
ALVAR_CONTENT_SIZE = 5
#: Black border width in cells (ALVAR ``marker_margin`` default 2).
ALVAR_MARGIN = 2
#: Whole black square side in cells.
ALVAR_GRID_SIZE = ALVAR_CONTENT_SIZE + 2 * ALVAR_MARGIN
#: Ids representable at resolution 5 (8 data bits).
ALVAR_NUM_IDS = 256
#: ar_track_alvar's default ``max_new_marker_error`` (Appendix B launch file).
ALVAR_MAX_NEW_MARKER_ERROR = 0.08

#: Fixed content cells ``(row, col) -> colour`` (1 = black).
FIXED_CELLS: dict[tuple[int, int], int] = {
    (2, 0): 0,
    (2, 1): 1,
    (2, 2): 0,
    (2, 3): 1,
    (2, 4): 0,
    (0, 2): 1,
    (1, 2): 1,
    (3, 2): 0,
    (4, 2): 0,
}
#: Code cells in the order the 16 code bits are laid out.
CODE_CELLS: tuple[tuple[int, int], ...] = tuple((j, i) for j in (0, 1, 3, 4) for i in (0, 1, 3, 4))

DecodeStatus = Literal[
    "ok",  # exact code word
    "corrected",  # accepted after correcting cells
    "double_error",  # a SECDED block reports two errors (ALVAR rejection)
    "orientation",  # fixed cells too far from the pattern in every rotation
    "uniform",  # interior all one colour (ALVAR's phantom 0 / 255)
    "too_many_errors",  # strict decoder: nearest word beyond max_errors
    "border",  # 9 x 9 input whose black border is broken
    "mirrored",  # the mirror image of an expected marker (see module doc)
    "unexpected",  # a valid id outside expected_ids
]


@dataclass(frozen=True)
class DecodeResult:
    """Outcome of decoding one cell grid. Thesis section 4.1.2 (decoding), ALVAR's rules.

    Attributes
    ----------
    marker_id:
        The decoded id, or ``None`` when the grid was rejected.
    orientation:
        ``o`` in ``physical = rot90(canonical, o)`` (0..3); -1 when rejected
        before an orientation could be chosen.
    corrected_bits:
        Number of cells that disagreed with the accepted code word (fixed
        cells included in the strict decoder; code bits only in ALVAR's).
    decode_error:
        ALVAR's measure: (fixed-cell disagreements + corrected bits) / 25.
    status:
        One of ``ok``, ``corrected``, ``double_error``, ``orientation``,
        ``uniform``, ``too_many_errors``, ``border``, ``mirrored``,
        ``unexpected``; only ``ok`` and ``corrected`` carry an id.
    """

    marker_id: int | None
    orientation: int
    corrected_bits: int
    decode_error: float
    status: DecodeStatus

    @property
    def accepted(self) -> bool:
        """True when the grid decoded to a marker id."""
        return self.marker_id is not None


# --------------------------------------------------------------------------- encoding


def _check_id(marker_id: object, name: str = "marker_id") -> int:
    if isinstance(marker_id, bool) or not isinstance(marker_id, (int, np.integer)):
        raise InvalidArgumentError(name, f"must be an integer, got {type(marker_id).__name__}")
    value = int(marker_id)
    if not 0 <= value < ALVAR_NUM_IDS:
        raise InvalidArgumentError(
            name, f"ALVAR resolution 5 has ids 0..{ALVAR_NUM_IDS - 1}, got {value}"
        )
    return value


def hamming84_encode(nibble: int) -> NDArray[np.uint8]:
    """Extended Hamming(8,4) SECDED word of a 4-bit value, positions 1..8.

    Bits ``d3 d5 d6 d7`` are the nibble MSB first; the word is
    ``p1 p2 d3 p4 d5 d6 d7 p8`` with even parity over the Hamming groups and
    ``p8`` the overall parity (ALVAR ``BitsetExt::hamming_enc_block``; thesis
    4.1.2 "FEC ... Hamming algorithm ... parity bits").
    """
    if isinstance(nibble, bool) or not isinstance(nibble, (int, np.integer)):
        raise InvalidArgumentError("nibble", "must be an integer 0..15")
    n = int(nibble)
    if not 0 <= n < 16:
        raise InvalidArgumentError("nibble", f"must be 0..15, got {n}")
    d3, d5, d6, d7 = (n >> 3) & 1, (n >> 2) & 1, (n >> 1) & 1, n & 1
    p1 = d3 ^ d5 ^ d7
    p2 = d3 ^ d6 ^ d7
    p4 = d5 ^ d6 ^ d7
    word = [p1, p2, d3, p4, d5, d6, d7]
    p8 = int(np.bitwise_xor.reduce(word))
    return np.array([*word, p8], dtype=np.uint8)


def hamming84_decode(word: ArrayLike) -> tuple[int | None, int]:
    """Decode one SECDED word (positions 1..8) -> ``(nibble | None, corrected)``.
    Thesis 4.1.2 (Hamming correction), ALVAR's extended Hamming(8,4).

    The syndrome is the XOR of the positions 1..7 that hold a one. Zero
    syndrome and even overall parity: no error. Odd overall parity: a single
    error at the syndrome position (position 8 when the syndrome is zero),
    corrected. Nonzero syndrome with even overall parity: a double error,
    returned as ``(None, 2)``.
    """
    as_array(word, "word")  # real, finite numbers (bools, objects, strings refused)
    w = np.asarray(word)
    if w.shape != (8,):
        raise ShapeError("word", f"expected shape (8,), got {w.shape}")
    if w.dtype.kind not in "iu":
        raise InvalidArgumentError("word", f"expected integer bits 0/1, got {w.dtype}")
    if not np.all((w == 0) | (w == 1)):
        raise InvalidArgumentError("word", "must hold only 0 and 1")
    bits = [int(b) for b in w]
    syndrome = 0
    for pos in range(1, 8):
        if bits[pos - 1]:
            syndrome ^= pos
    parity = sum(bits) & 1
    corrected = 0
    if parity == 1:
        if syndrome == 0:
            bits[7] ^= 1
        else:
            bits[syndrome - 1] ^= 1
        corrected = 1
    elif syndrome != 0:
        return None, 2
    nibble = (bits[2] << 3) | (bits[4] << 2) | (bits[5] << 1) | bits[6]
    return nibble, corrected


def alvar_code_bits(marker_id: int) -> NDArray[np.uint8]:
    """The 16 code bits of ``marker_id``: ``hamming84(id >> 4) || hamming84(id & 15)``.
    Thesis 4.1.2 (the id coded with redundancy), ALVAR's format."""
    mid = _check_id(marker_id)
    return np.concatenate([hamming84_encode(mid >> 4), hamming84_encode(mid & 15)])


def alvar_content(marker_id: int) -> NDArray[np.uint8]:
    """The 5 x 5 content grid of ``marker_id`` (1 = black, row 0 on top).
    Thesis section 4.1, Fig. 4.2 (the 5 x 5 data grid)."""
    bits = alvar_code_bits(marker_id)
    grid = np.zeros((ALVAR_CONTENT_SIZE, ALVAR_CONTENT_SIZE), dtype=np.uint8)
    for (j, i), colour in FIXED_CELLS.items():
        grid[j, i] = colour
    for (j, i), bit in zip(CODE_CELLS, bits, strict=True):
        grid[j, i] = bit
    return grid


def alvar_cells(marker_id: int) -> NDArray[np.uint8]:
    """The 9 x 9 cell grid of ALVAR marker ``marker_id`` (resolution 5, margin 2).
    Thesis section 4.1, Fig. 4.2 (9 x 9 units, 2-unit border).

    ``1`` = black. Row 0 is the top of the printed marker (towards the marker
    frame's +y), column 0 its left (towards -x). The outer two rings are black.

    Raises
    ------
    InvalidArgumentError
        If ``marker_id`` is not an integer in 0..255.
    """
    grid = np.ones((ALVAR_GRID_SIZE, ALVAR_GRID_SIZE), dtype=np.uint8)
    m = ALVAR_MARGIN
    grid[m : m + ALVAR_CONTENT_SIZE, m : m + ALVAR_CONTENT_SIZE] = alvar_content(marker_id)
    return grid


def cells_to_image(
    cells: NDArray[np.uint8], pixels_per_cell: int = 10, quiet_zone_cells: int = 1
) -> NDArray[np.uint8]:
    """Render a black-is-1 cell grid as a uint8 image with a white quiet zone.
    Not from the thesis: a rendering helper.

    Each cell becomes a ``pixels_per_cell`` square; ``quiet_zone_cells`` white
    cells pad every side. 0 = black, 255 = white.
    """
    ppc = _check_count(pixels_per_cell, "pixels_per_cell", minimum=1)
    quiet = _check_count(quiet_zone_cells, "quiet_zone_cells", minimum=0)
    padded = np.pad(_as_grid(cells, "cells"), quiet, constant_values=0)
    big = np.kron(padded, np.ones((ppc, ppc), dtype=np.uint8))
    return np.where(big == 1, 0, 255).astype(np.uint8)


def _check_count(value: object, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidArgumentError(name, f"must be an integer, got {type(value).__name__}")
    # at most 10^4: an image of 10^4 px per cell is already 10^9 pixels
    return as_int(value, name, minimum=minimum, maximum=10_000)


def marker_image(
    marker_id: int, pixels_per_cell: int = 10, quiet_zone_cells: int = 1
) -> NDArray[np.uint8]:
    """A printable / texture image of ALVAR marker ``marker_id``.
    Thesis section 4.1, Fig. 4.2 (the printed marker).

    Returns an ``(H, W)`` uint8 array, 0 = black, 255 = white, with
    ``H = W = (9 + 2 quiet_zone_cells) * pixels_per_cell``: the 9 x 9 black
    square (of side ``9 * pixels_per_cell`` pixels, which is the marker size
    ``e`` of the marker frame) plus a white quiet zone of ``quiet_zone_cells``
    cells on each side. ALVAR's sampler reads a white ring one cell outside the
    black square, so at least one quiet-zone cell is needed to print a marker
    ALVAR can read.

    Raises
    ------
    InvalidArgumentError
        For an id outside 0..255, ``pixels_per_cell < 1`` or
        ``quiet_zone_cells < 0``.
    """
    return cells_to_image(alvar_cells(marker_id), pixels_per_cell, quiet_zone_cells)


# --------------------------------------------------------------------------- decoding


def rotate_content(grid: ArrayLike, orientation: int) -> NDArray[np.uint8]:
    """Physical grid of a canonical grid seen with ``orientation``: ``rot90(grid, o)``.
    Thesis 4.1.2 (the orientation read from the marker's fixed cells)."""
    g = _as_grid(grid, "grid", binary=False)
    o = as_int(orientation, "orientation", minimum=0, maximum=3)
    return np.ascontiguousarray(np.rot90(g, o))


def _as_grid(value: ArrayLike, name: str, *, binary: bool = True) -> NDArray[np.uint8]:
    """A square 2-D grid of cells 0/1 (or, not ``binary``, of any uint8 value 0..255):
    integers; bools, floats, NaN refused."""
    arr = as_array(value, name)  # real, finite numbers
    raw = np.asarray(value)
    if raw.dtype.kind not in "iu" or arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ShapeError(
            name, f"expected a square integer grid of cells, got {raw.dtype} {arr.shape}"
        )
    if binary and not np.all((arr == 0) | (arr == 1)):
        raise InvalidArgumentError(name, "cells must be 0 or 1")
    if not np.all((arr >= 0) & (arr <= 255)):
        raise InvalidArgumentError(name, "cells must be in 0..255")
    return arr.astype(np.uint8)


def _pack(grid: NDArray[np.uint8]) -> int:
    """25-cell grid -> integer, cell (0,0) in bit 24 (raster order, MSB first)."""
    value = 0
    for b in grid.reshape(-1):
        value = (value << 1) | int(b)
    return value


@lru_cache(maxsize=1)
def _templates() -> NDArray[np.int64]:
    """(256, 4) packed content words: template[id, o] = pack(rot90(content(id), o))."""
    out = np.zeros((ALVAR_NUM_IDS, 4), dtype=np.int64)
    for mid in range(ALVAR_NUM_IDS):
        content = alvar_content(mid)
        for o in range(4):
            out[mid, o] = _pack(rotate_content(content, o))
    return out


_POPCOUNT8 = np.array([bin(v).count("1") for v in range(256)], dtype=np.int64)


def _popcount(values: NDArray[np.int64]) -> NDArray[np.int64]:
    v = values
    total = np.zeros(v.shape, dtype=np.int64)
    for shift in range(0, 32, 8):
        total += _POPCOUNT8[(v >> shift) & 0xFF]
    return total


def _as_cells(cells: ArrayLike) -> tuple[NDArray[np.uint8], int | None]:
    """Validate a (5,5) or (9,9) 0/1 array; return the content and border errors."""
    try:
        arr = np.asarray(cells)
    except (TypeError, ValueError) as exc:  # pragma: no cover - numpy accepts almost anything
        raise InvalidArgumentError("cells", f"not an array ({exc})") from None
    if arr.shape not in ((5, 5), (9, 9)):
        raise ShapeError("cells", f"expected shape (5, 5) or (9, 9), got {arr.shape}")
    if arr.dtype.kind not in "biuf":
        raise InvalidArgumentError("cells", f"must be numeric 0/1, got dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise InvalidArgumentError("cells", "contains NaN or infinity")
    if not np.all((arr == 0) | (arr == 1)):
        raise InvalidArgumentError("cells", "must hold only 0 (white) and 1 (black)")
    arr = arr.astype(np.uint8)
    if arr.shape == (9, 9):
        m = ALVAR_MARGIN
        border = np.ones((9, 9), dtype=bool)
        border[m : m + 5, m : m + 5] = False
        border_errors = int(np.count_nonzero(arr[border] == 0))
        return np.ascontiguousarray(arr[m : m + 5, m : m + 5]), border_errors
    return arr, None


_FIXED_MASKS: list[tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.uint8]]] = []


def _fixed_masks() -> list[tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.uint8]]]:
    """For each orientation, physical (rows, cols, colours) of the fixed cells."""
    if not _FIXED_MASKS:
        for o in range(4):
            canon = np.full((5, 5), 2, dtype=np.uint8)
            for (j, i), colour in FIXED_CELLS.items():
                canon[j, i] = colour
            phys = rotate_content(canon, o)
            rows, cols = np.nonzero(phys != 2)
            _FIXED_MASKS.append((rows, cols, phys[rows, cols]))
    return _FIXED_MASKS


def _decode_alvar(content: NDArray[np.uint8]) -> DecodeResult:
    """ALVAR's decoder (MarkerData::DecodeContent): orientation vote + per-block SECDED."""
    disagreements = []
    for rows, cols, colours in _fixed_masks():
        disagreements.append(int(np.count_nonzero(content[rows, cols] != colours)))
    orientation = int(np.argmin(disagreements))  # first minimum, as ALVAR's loop
    fixed_err = disagreements[orientation]
    canonical = np.rot90(content, -orientation)
    bits = np.array([canonical[j, i] for j, i in CODE_CELLS], dtype=np.uint8)
    hi, c_hi = hamming84_decode(bits[:8])
    lo, c_lo = hamming84_decode(bits[8:])
    if hi is None or lo is None:
        return DecodeResult(
            None, orientation, c_hi + c_lo, (fixed_err + c_hi + c_lo) / 25.0, "double_error"
        )
    corrected = c_hi + c_lo
    err = (fixed_err + corrected) / 25.0
    status: DecodeStatus = "ok" if fixed_err + corrected == 0 else "corrected"
    return DecodeResult((hi << 4) | lo, orientation, corrected, err, status)


def _decode_strict(content: NDArray[np.uint8], max_errors: int) -> DecodeResult:
    word = _pack(content)
    n_black = int(np.count_nonzero(content))
    if n_black in (0, 25):
        return DecodeResult(None, -1, 0, 0.0, "uniform")
    dist = _popcount(_templates() ^ word)
    flat = int(np.argmin(dist))
    mid, orientation = divmod(flat, 4)
    d = int(dist[mid, orientation])
    if d > max_errors:
        return DecodeResult(None, orientation, d, d / 25.0, "too_many_errors")
    return DecodeResult(mid, orientation, d, d / 25.0, "ok" if d == 0 else "corrected")


def decode_cells(
    cells: ArrayLike,
    *,
    method: Literal["strict", "alvar"] = "strict",
    max_errors: int = 1,
    expected_ids: Collection[int] | None = None,
) -> DecodeResult:
    """Decode an ALVAR cell grid read from an image.
    Thesis 4.1.2 and Table 4.2 ("Check marker's code"), ALVAR's rules.

    Parameters
    ----------
    cells:
        ``(5, 5)`` content grid or ``(9, 9)`` whole marker, 0 = white,
        1 = black, in physical orientation (row 0 = top of the image patch).
        For a 9 x 9 grid the black border is checked: the strict decoder
        rejects a grid with more than ``max_errors`` white border cells
        (``status="border"``); ALVAR's decoder ignores the border (ALVAR scores
        it separately as the margin error).
    method:
        ``"strict"`` (default): bounded-distance decoding within
        ``max_errors`` cells over the whole content, uniform interiors
        rejected. ``"alvar"``: ALVAR's decoder, weaknesses included (see the
        module docstring).
    max_errors:
        Strict decoder's acceptance radius in cells, 0 or 1 (the minimum
        distance 4 makes 1 the largest radius with unique decoding).
    expected_ids:
        Optional set of installed ids. A decoded id not in it is reported as
        ``"mirrored"`` when its mirror partner is installed, else
        ``"unexpected"``, and carries no id.

    Returns
    -------
    DecodeResult

    Raises
    ------
    ShapeError
        If ``cells`` is not 5 x 5 or 9 x 9.
    InvalidArgumentError
        If ``cells`` holds anything but 0 and 1, ``method`` is unknown or
        ``max_errors`` is not 0 or 1.
    """
    content, border_errors = _as_cells(cells)
    if method not in ("strict", "alvar"):
        raise InvalidArgumentError("method", f"must be 'strict' or 'alvar', got {method!r}")
    if (
        isinstance(max_errors, bool)
        or not isinstance(max_errors, (int, np.integer))
        or int(max_errors) not in (0, 1)
    ):
        raise InvalidArgumentError(
            "max_errors",
            f"must be 0 or 1 (half the minimum distance 4, rounded down), got {max_errors!r}",
        )
    expected = None
    if expected_ids is not None:
        expected = {_check_id(e, "expected_ids") for e in expected_ids}

    if method == "alvar":
        result = _decode_alvar(content)
    else:
        if border_errors is not None and border_errors > max_errors:
            return DecodeResult(None, -1, border_errors, border_errors / 25.0, "border")
        result = _decode_strict(content, int(max_errors))
    if expected is not None and result.marker_id is not None and result.marker_id not in expected:
        status: DecodeStatus = (
            "mirrored" if mirror_id(result.marker_id) in expected else ("unexpected")
        )
        return DecodeResult(
            None, result.orientation, result.corrected_bits, result.decode_error, status
        )
    return result


# --------------------------------------------------------------------------- mirror images


@lru_cache(maxsize=1)
def _mirror_table() -> tuple[int, ...]:
    table = []
    for mid in range(ALVAR_NUM_IDS):
        flipped = alvar_content(mid)[:, ::-1]
        res = _decode_strict(np.ascontiguousarray(flipped), 0)
        # The flip keeps the fixed cells in place (row 2 and column 2 are
        # symmetric), so the read is in orientation 0 with no error.
        if res.marker_id is None or res.orientation != 0:  # pragma: no cover - tested
            raise AssertionError(f"mirror of {mid} is not a marker")
        table.append(res.marker_id)
    return tuple(table)


def mirror_id(marker_id: int) -> int:
    """The id whose cells are the left-right mirror image of ``marker_id``'s.
    Not from the thesis: names the mirror reads the strict decoder reports.

    A marker seen in a mirror (or printed mirrored, or seen through the back of
    a transparent sheet) is read by any decoder as ``mirror_id(marker_id)``;
    ``mirror_id(mirror_id(a)) == a``. Examples from the marker notes:
    1 <-> 10, 5 <-> 14.
    """
    return _mirror_table()[_check_id(marker_id)]


def _mirror_safe() -> tuple[int, ...]:
    """Ids that are their own mirror image, plus the smaller id of every mirror pair.

    Installing only these ids guarantees that the mirror image of an installed
    marker is either itself or an id that is not installed (so
    ``decode_cells(..., expected_ids=MIRROR_SAFE_IDS)`` reports it as
    ``"mirrored"``).
    """
    table = _mirror_table()
    return tuple(mid for mid in range(ALVAR_NUM_IDS) if table[mid] >= mid)


#: Ids whose mirror image is themselves or an id not in this set (see :func:`mirror_id`).
MIRROR_SAFE_IDS: tuple[int, ...] = _mirror_safe()
