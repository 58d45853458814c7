"""JSON encoding of the values the protocol carries.

Arrays travel as nested lists of numbers (row-major, the shape implied by the
nesting). JSON has no NaN or infinity, yet invalid-input cases must be able to
send them, so a non-finite number is written as one of the strings ``"NaN"``,
``"Infinity"`` or ``"-Infinity"`` (the JavaScript spellings). Nothing else is
special: integers, booleans, strings and ``null`` are plain JSON.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["NON_FINITE", "decode", "dumps", "loads", "to_json"]

#: The strings that stand for non-finite numbers.
NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _encode_float(x: float) -> float | str:
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return x


def to_json(value: Any) -> Any:
    """Turn numpy arrays/scalars (and containers of them) into strict-JSON values."""
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer | int):
        return int(value)
    if isinstance(value, np.floating | float):
        return _encode_float(float(value))
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v) for v in value]
    return value


def decode(value: Any) -> Any:
    """Inverse of :func:`to_json` for numbers: the non-finite strings become floats.

    Lists are left as lists; callers turn them into arrays with the dtype they expect.
    """
    if isinstance(value, str) and value in NON_FINITE:
        return NON_FINITE[value]
    if isinstance(value, list):
        return [decode(v) for v in value]
    if isinstance(value, dict):
        return {k: decode(v) for k, v in value.items()}
    return value


def dumps(value: Any) -> str:
    """One line of strict JSON (no NaN tokens, no newlines)."""
    return json.dumps(to_json(value), allow_nan=False, separators=(",", ":"))


def loads(line: str) -> Any:
    """Parse one line of strict JSON; NaN/Infinity tokens are refused."""

    def _refuse(token: str) -> Any:
        raise ValueError(f"non-standard JSON token {token!r}")

    return json.loads(line, parse_constant=_refuse)
