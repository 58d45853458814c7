"""Reference adapter for the ``markers`` capability (thesis 4.1.2: the ALVAR codec, CRC-16)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agvloc.reference.errors import InvalidArgumentError
from agvloc.reference.markers import codec, coding

CAPABILITY = "markers"


def _ids(value: Any, name: str) -> set[int] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in value
    ):
        raise InvalidArgumentError(name, "must be null or a list of integer ids")
    return set(value)


def alvar_cells(marker_id: Any) -> dict:
    return {"cells": codec.alvar_cells(marker_id)}


def decode_alvar_cells(cells: Any, expected_ids: Any) -> dict:
    if not isinstance(cells, list):
        raise InvalidArgumentError("cells", "must be a (5, 5) or (9, 9) list of lists of 0/1")
    try:
        arr = np.asarray(cells)
    except ValueError as exc:  # ragged lists
        raise InvalidArgumentError("cells", f"not a rectangular array ({exc})") from None
    if arr.dtype.kind not in "iub":
        raise InvalidArgumentError("cells", "must hold the integers 0 and 1")
    res = codec.decode_cells(arr, expected_ids=_ids(expected_ids, "expected_ids"))
    return {
        "marker_id": res.marker_id,
        "orientation": res.orientation if res.accepted else -1,
        "status": res.status,
    }


def crc16(data: Any, initial: Any) -> dict:
    if not isinstance(data, list) or not all(
        isinstance(b, int) and not isinstance(b, bool) and 0 <= b <= 255 for b in data
    ):
        raise InvalidArgumentError("data", "must be a list of integers 0..255")
    if isinstance(initial, bool) or not isinstance(initial, int):
        raise InvalidArgumentError("initial", "must be an integer 0..65535")
    return {"crc": coding.crc16(bytes(data), initial)}
