"""Vectors of the ``markers`` capability: the ALVAR codec and the CRC-16 of thesis 4.1.2.

Expected cells come from the reference adapter of :mod:`agvloc.reference.markers.codec`, checked
against an independent encoder (:mod:`.oracles`) written from the
format's description (the project's marker notes, read from ALVAR's
``Marker.cpp`` / ``Bitset.cpp``): the fixed cells, the raster order of the 16
code cells, and the extended Hamming word computed from parity sums over bit
positions rather than the codec's unrolled formulas; and against the notes'
worked examples (nibble 0001 -> 11010010, id 1 -> 0000000011010010). The CRC
cases are checked against ``binascii.crc_hqx``.
"""

from __future__ import annotations

import numpy as np

from agvloc.conformance.vectors import VectorFile, oracles
from agvloc.reference.markers import codec

FLAGS = {
    "worked_example": "an example worked out in the marker notes",
    "every_rotation": "the marker seen in each of its four rotations",
    "single_error": "one cell flipped: must be corrected",
    "fixed_cell_error": "one of the 9 fixed (orientation / resolution) cells flipped",
    "double_error": "two cells flipped: must be rejected, never miscorrected",
    "all_white": "an all-white interior: ALVAR reads id 0 (its phantom), must be rejected",
    "all_black": "an all-black interior: ALVAR reads id 255 (its phantom), must be rejected",
    "mirror": "the mirror image of an installed marker, which reads cell for cell as another "
    "valid id: must be rejected when that id is not installed",
    "broken_border": "a 9 x 9 grid with two white border cells",
    "nibble_order": "catches the low nibble coded first",
    "random": "random valid input (seeded)",
    "check_value": "the CRC catalogue's check input 123456789",
    "augmentation": "catches a division without the 16 appended zero bits",
    "initial_value": "a nonzero initial register",
    "invalid_type": "an argument of the wrong type",
    "out_of_range": "a value outside its domain",
    "invalid_shape": "an argument of the wrong shape",
}

RNG_SEED = 412  # section 4.1.2
#: The expected result of a grid that must be rejected: no id (its orientation and status
#: are not compared; a rejection's orientation is -1 by the protocol).
REJECTED = {"marker_id": None}


def _check(ok: bool, what: str) -> None:
    if not ok:
        raise AssertionError(f"reference disagrees with the oracle on {what}")


def _cells(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "alvar_cells",
        "9 x 9 ALVAR grid of an id (1 = black, row 0 on top)",
        "encoder written from the format description; the notes' worked examples",
        atol=0.0,
    )
    _check(oracles.hamming_word(1) == [1, 1, 0, 1, 0, 0, 1, 0], "nibble 0001 -> 11010010")
    _check(oracles.hamming_word(5) == [0, 1, 0, 0, 1, 0, 1, 1], "nibble 0101 -> 01001011")
    ids = [
        (0, ["worked_example"]),
        (1, ["worked_example"]),
        (5, ["mirror"]),
        (14, ["mirror"]),
        (16, ["nibble_order"]),
        (255, ["worked_example"]),
    ]
    ids += [(int(i), ["random"]) for i in rng.choice(np.arange(17, 255), 6, replace=False)]
    for mid, flags in ids:
        got = g.expect(f"id {mid}", {"marker_id": mid}, flags=flags)
        _check(np.array_equal(got["cells"], oracles.alvar_cells(mid)), f"cells of id {mid}")
    for value, flag in [
        (256, "out_of_range"),
        (-1, "out_of_range"),
        ("7", "invalid_type"),
        (2.5, "invalid_type"),
        (None, "invalid_type"),
    ]:
        g.reject(f"marker_id = {value!r}", {"marker_id": value}, flags=[flag], argument="marker_id")


def _decode(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "decode_alvar_cells",
        "id and orientation of a read grid; rejections where ALVAR is weak",
        "grids built by the independent encoder, rotated with numpy.rot90, cells "
        "flipped by hand; expected ids known by construction",
        atol=0.0,
    )
    for mid in (1, 77, 200):
        for o in range(4):
            full = np.rot90(oracles.alvar_cells(mid), o)
            g.expect(
                f"id {mid} turned {90 * o} deg",
                {"cells": full.tolist(), "expected_ids": None},
                flags=["every_rotation"],
                result={"marker_id": mid, "orientation": o},
            )
    for mid in rng.choice(256, 4, replace=False):
        mid = int(mid)
        o = int(rng.integers(4))
        content = np.rot90(oracles.alvar_cells(mid)[2:7, 2:7], o).copy()
        for cell, flag in [(int(rng.integers(25)), "single_error"), (12, "fixed_cell_error")]:
            bad = content.copy()
            bad.reshape(-1)[cell] ^= 1
            g.expect(
                f"id {mid} turned {90 * o} deg, cell {cell} flipped",
                {"cells": bad.tolist(), "expected_ids": None},
                flags=[flag],
                result={"marker_id": mid, "orientation": o},
            )
        a, b = rng.choice(25, 2, replace=False)
        bad = content.copy()
        bad.reshape(-1)[[a, b]] ^= 1
        g.expect(
            f"id {mid}, cells {int(a)} and {int(b)} flipped",
            {"cells": bad.tolist(), "expected_ids": None},
            flags=["double_error"],
            result=REJECTED,
        )
    for value, flag in [(0, "all_white"), (1, "all_black")]:
        content = np.full((5, 5), value)
        full = np.ones((9, 9), dtype=int)
        full[2:7, 2:7] = value
        for grid, what in [(content, "5 x 5"), (full, "9 x 9")]:
            g.expect(
                f"{flag.replace('_', '-')} interior ({what})",
                {"cells": grid.tolist(), "expected_ids": None},
                flags=[flag],
                result=REJECTED,
            )
    for mid in (5, 1, 3):
        mirrored = oracles.alvar_cells(mid)[:, ::-1]
        partner = codec.mirror_id(mid)
        _check(partner != mid, "mirror")
        g.expect(
            f"mirror image of id {mid} (reads as {partner}), only {mid} installed",
            {"cells": mirrored.tolist(), "expected_ids": [mid]},
            flags=["mirror"],
            result=REJECTED,
        )
        g.expect(
            f"mirror image of id {mid}, every id installed: it is marker {partner}",
            {"cells": mirrored.tolist(), "expected_ids": None},
            flags=["mirror"],
            result={"marker_id": partner, "orientation": 0},
        )
    broken = oracles.alvar_cells(9)
    broken[0, 3] = broken[8, 5] = 0
    g.expect(
        "id 9 with two white border cells",
        {"cells": broken.tolist(), "expected_ids": None},
        flags=["broken_border"],
        result=REJECTED,
    )
    for cells, flag, what in [
        (np.zeros((7, 7), dtype=int).tolist(), "invalid_shape", "7 x 7"),
        (np.full((5, 5), 2).tolist(), "out_of_range", "a cell holding 2"),
        ("cells", "invalid_type", "a string"),
    ]:
        g.reject(
            f"cells: {what}", {"cells": cells, "expected_ids": None}, flags=[flag], argument="cells"
        )


def _crc(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group(
        "crc16",
        "CRC-16 x^16 + x^12 + x^5 + 1 by polynomial division",
        "binascii.crc_hqx (CRC-16/XMODEM and its initial register)",
        atol=0.0,
    )
    cases: list[tuple[bytes, int, list[str]]] = [
        (b"123456789", 0, ["check_value"]),
        (b"", 0, ["augmentation"]),
        (b"\x00", 0, ["augmentation"]),
        (b"\x80", 0, ["augmentation"]),
        (b"123456789", 0xFFFF, ["initial_value"]),
        (b"ARTag", 0x1D0F, ["initial_value"]),
    ]
    cases += [
        (bytes(rng.integers(0, 256, int(n)).astype(np.uint8).tolist()), 0, ["random"])
        for n in (1, 2, 7, 33)
    ]
    for data, init, flags in cases:
        g.expect(
            f"{len(data)} bytes, initial 0x{init:04X}",
            {"data": list(data), "initial": init},
            flags=flags,
            result={"crc": oracles.crc16(data, init)},
        )
    for args, arg, flag in [
        ({"data": [1, 256], "initial": 0}, "data", "out_of_range"),
        ({"data": "abc", "initial": 0}, "data", "invalid_type"),
        ({"data": [1], "initial": 70000}, "initial", "out_of_range"),
    ]:
        g.reject(f"{arg} invalid", args, flags=[flag], argument=arg)


def generate() -> VectorFile:
    rng = np.random.default_rng(RNG_SEED)
    v = VectorFile(
        family="markers",
        capability="markers",
        flags=FLAGS,
        header=[
            "ALVAR resolution 5, margin 2 (the format ar_track_alvar read in the thesis), "
            "and the CRC-16 the thesis describes in 4.1.2.",
            "Orientation o: physical grid = numpy.rot90(canonical grid, o).",
        ],
    )
    _cells(v, rng)
    _decode(v, rng)
    _crc(v, rng)
    return v
