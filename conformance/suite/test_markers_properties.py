"""Properties of the ``markers`` capability (thesis 4.1.2): the ALVAR codec and the CRC-16.

The oracle is independent of the implementation: cells built by the encoder of
``agvloc.conformance.vectors.oracles`` (written from the format description),
rotations by ``numpy.rot90``, CRCs by ``binascii.crc_hqx``.
"""

from __future__ import annotations

import binascii
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from agvloc.conformance.invoke import call_ok
from agvloc.conformance.marks import expect, property_case
from agvloc.conformance.vectors.oracles import alvar_cells as _oracle_cells

CAP = "markers"
EQ = "4.1.2 ALVAR"


@property_case(CAP, EQ, "cells_match_the_format")
@given(marker_id=st.integers(0, 255))
def test_cells(impl: Any, marker_id: int) -> None:
    cells = np.asarray(call_ok(impl, "alvar_cells", {"marker_id": marker_id})["cells"])
    expect(
        np.array_equal(cells, _oracle_cells(marker_id)),
        EQ,
        f"cells of id {marker_id} differ from the format's layout",
    )


@property_case(CAP, EQ, "rotated_reads_round_trip")
@given(marker_id=st.integers(0, 255), turns=st.integers(0, 3), flip=st.integers(-1, 24))
def test_rotated_read(impl: Any, marker_id: int, turns: int, flip: int) -> None:
    content = np.rot90(_oracle_cells(marker_id)[2:7, 2:7], turns).copy()
    if flip >= 0:
        content.reshape(-1)[flip] ^= 1  # one cell misread: must be corrected
    res = call_ok(impl, "decode_alvar_cells", {"cells": content.tolist(), "expected_ids": None})
    expect(
        (res["marker_id"], res["orientation"]) == (marker_id, turns),
        EQ,
        f"id {marker_id} turned {90 * turns} deg with cell {flip} flipped read as "
        f"({res['marker_id']}, {res['orientation']})",
    )


@property_case(CAP, EQ, "double_errors_rejected")
@given(
    marker_id=st.integers(0, 255),
    turns=st.integers(0, 3),
    cells=st.lists(st.integers(0, 24), min_size=2, max_size=2, unique=True),
)
def test_double_error(impl: Any, marker_id: int, turns: int, cells: list[int]) -> None:
    content = np.rot90(_oracle_cells(marker_id)[2:7, 2:7], turns).copy()
    content.reshape(-1)[cells] ^= 1
    res = call_ok(impl, "decode_alvar_cells", {"cells": content.tolist(), "expected_ids": None})
    expect(
        res["marker_id"] is None,
        EQ,
        f"id {marker_id} with cells {cells} flipped was read as {res['marker_id']}, not "
        "rejected (two errors are beyond a distance-4 code's correction)",
    )


@property_case(CAP, "4.1.2 CRC", "crc16_matches_binascii")
@given(data=st.binary(max_size=40), initial=st.integers(0, 0xFFFF))
def test_crc16(impl: Any, data: bytes, initial: int) -> None:
    crc = call_ok(impl, "crc16", {"data": list(data), "initial": initial})["crc"]
    want = binascii.crc_hqx(data, initial)
    expect(
        crc == want,
        "4.1.2 CRC",
        f"CRC of {data!r} from 0x{initial:04X} is {crc}, binascii says {want}",
    )
