"""Broken ``markers`` implementations (thesis 4.1.2: the ALVAR codec, the CRC-16)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.conformance.broken import Broken, BrokenReference
from agvloc.reference.markers import codec


class AlvarPhantoms(BrokenReference):
    """ALVAR's own decoder: orientation vote and per-block SECDED, no uniform check,
    so an all-white interior reads as id 0 and an all-black one as id 255."""

    claims = ("markers",)

    def decode_alvar_cells(self, cells: Any, expected_ids: Any) -> dict:
        res = codec.decode_cells(np.asarray(cells), method="alvar")
        if (
            res.marker_id is not None
            and expected_ids is not None
            and (res.marker_id not in expected_ids)
        ):
            return {"marker_id": None, "orientation": -1}
        return {"marker_id": res.marker_id, "orientation": res.orientation}


class IgnoresInstalledIds(BrokenReference):
    """Returns whatever id the cells read, installed or not (mirror images get through)."""

    claims = ("markers",)

    def decode_alvar_cells(self, cells: Any, expected_ids: Any) -> dict:
        return self.reference("decode_alvar_cells", cells=cells, expected_ids=None)


class LowNibbleFirst(BrokenReference):
    """Codes the low nibble in the first eight code cells."""

    claims = ("markers",)

    def alvar_cells(self, marker_id: Any) -> dict:
        cells = np.asarray(self.reference("alvar_cells", marker_id=marker_id)["cells"])
        mid = int(marker_id)
        swapped = ((mid & 15) << 4) | (mid >> 4)
        cells[2:7, 2:7] = codec.alvar_content(swapped)
        return {"cells": cells}


class CrcWithoutAppendedZeros(BrokenReference):
    """Divides the message as is, without appending the 16 zero bits of 4.1.2."""

    claims = ("markers",)

    def crc16(self, data: Any, initial: Any) -> dict:
        from agvloc.reference.markers.coding import CRC16_GENERATOR, crc_remainder

        ref = self.reference("crc16", data=data, initial=initial)  # validates the input
        del ref
        bits = (
            np.unpackbits(np.frombuffer(bytes(data), dtype=np.uint8))
            if data
            else np.zeros(0, dtype=np.uint8)
        )
        rem = crc_remainder(bits, CRC16_GENERATOR, append_zeros=False)
        return {"crc": int("".join(map(str, rem.tolist())), 2) ^ int(initial)}


BROKEN = [
    Broken(
        "agvloc.conformance.broken.markers:AlvarPhantoms",
        "markers",
        ("4.1.2 ALVAR",),
        "ALVAR's decoder: all-white reads as id 0, all-black as 255",
    ),
    Broken(
        "agvloc.conformance.broken.markers:IgnoresInstalledIds",
        "markers",
        ("4.1.2 ALVAR",),
        "accepts mirror images as other installed-or-not ids",
    ),
    Broken(
        "agvloc.conformance.broken.markers:LowNibbleFirst",
        "markers",
        ("4.1.2 ALVAR",),
        "codes the nibbles in the wrong order",
    ),
    Broken(
        "agvloc.conformance.broken.markers:CrcWithoutAppendedZeros",
        "markers",
        ("4.1.2 CRC",),
        "CRC division without the appended zero bits",
    ),
]
