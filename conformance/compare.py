"""Comparison of an implementation's result with an expected result.

Numbers (and arrays of them) must agree within ``|a - e| <= atol + rtol |e|``
elementwise, with the same shape; booleans, integers given as such, strings and
null must be equal. Two kinds of value have more than one right answer and are
compared by what they mean: quaternions (q and -q are one rotation) and
roll-pitch-yaw triples (compared through the rotation they build, computed here
with scipy, independently of any implementation). Matrices computed with
cancellation, such as covariances, are compared to the scale of the whole matrix
(``"scaled"``: ``|a - e| <= atol + rtol max|e|``): an entry that is zero in exact
arithmetic comes out as rounding noise of the largest entries, 2e-9 in a covariance
of 1e10, or exactly zero where an implementation skips a structural zero, and both
are right.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["Tolerance", "compare"]


@dataclass(frozen=True)
class Tolerance:
    atol: float = 1e-9
    rtol: float = 1e-9

    @classmethod
    def from_json(cls, data: dict[str, float] | None) -> Tolerance:
        data = data or {}
        return cls(atol=float(data.get("atol", 1e-9)), rtol=float(data.get("rtol", 1e-9)))


def _as_float_array(value: Any) -> np.ndarray | None:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr


def _numeric(path: str, expected: Any, actual: Any, tol: Tolerance) -> list[str]:
    e = _as_float_array(expected)
    a = _as_float_array(actual)
    if a is None or e is None:
        return [f"{path}: expected numbers, got {str(actual)[:80]}"]
    if a.shape != e.shape:
        return [f"{path}: expected shape {e.shape}, got {a.shape}"]
    if e.size == 0:
        return []
    both_nan = np.isnan(e) & np.isnan(a)
    diff = np.where(both_nan, 0.0, np.abs(a - e))
    bound = tol.atol + tol.rtol * np.abs(e)
    bad = ~both_nan & ~(diff <= bound)  # NaN in only one of them counts as bad
    if not np.any(bad):
        return []
    worst = np.unravel_index(
        int(np.argmax(np.where(bad, np.nan_to_num(diff, nan=np.inf), -1))), e.shape
    )
    at = f"[{', '.join(map(str, worst))}]" if e.ndim else ""
    return [
        f"{path}{at}: expected {float(e[worst])!r}, got {float(a[worst])!r} "
        f"({int(np.sum(bad))} of {e.size} entries outside atol={tol.atol:g}, rtol={tol.rtol:g})"
    ]


def _quaternion(path: str, expected: Any, actual: Any, tol: Tolerance) -> list[str]:
    e = _as_float_array(expected)
    a = _as_float_array(actual)
    if a is None or e is None or a.shape != e.shape:
        return _numeric(path, expected, actual, tol)
    plus = _numeric(path, e, a, tol)
    minus = _numeric(path, e, -a, tol)
    return [] if not plus or not minus else [p + " (also compared with -q)" for p in plus]


def _rpy(path: str, expected: Any, actual: Any, tol: Tolerance) -> list[str]:
    e = _as_float_array(expected)
    a = _as_float_array(actual)
    if a is None or e is None or a.shape != e.shape or e.shape[-1:] != (3,):
        return _numeric(path, expected, actual, tol)
    if not np.all(np.isfinite(a)):
        return [f"{path}: non-finite angles {a.tolist()}"]
    r_e = Rotation.from_euler("xyz", e.reshape(-1, 3)).as_matrix()
    r_a = Rotation.from_euler("xyz", a.reshape(-1, 3)).as_matrix()
    errors = _numeric(path + " (as rotation matrix)", r_e, r_a, tol)
    if not errors and (np.any(np.abs(a) > np.pi + tol.atol)):
        errors = [f"{path}: angles {a.tolist()} outside (-pi, pi]"]
    return errors


def _scaled(path: str, expected: Any, actual: Any, tol: Tolerance) -> list[str]:
    e = _as_float_array(expected)
    if e is None or e.size == 0 or not np.all(np.isfinite(e)):
        return _numeric(path, expected, actual, tol)
    scale = float(np.abs(e).max())
    widened = Tolerance(atol=tol.atol + tol.rtol * scale, rtol=0.0)
    errors = _numeric(path, expected, actual, widened)
    return [f"{m} (to the scale of the matrix, {scale:g})" for m in errors]


_KINDS = {"quaternion": _quaternion, "rpy": _rpy, "scaled": _scaled}


def _all_numbers(value: Any) -> bool:
    """True for a number or a (nested) list holding only numbers (not booleans)."""
    if isinstance(value, list):
        return all(_all_numbers(v) for v in value)
    return isinstance(value, int | float) and not isinstance(value, bool)


def compare(
    expected: Any,
    actual: Any,
    tolerance: Tolerance,
    how: dict[str, str] | None = None,
    path: str = "result",
) -> list[str]:
    """Differences between ``expected`` and ``actual`` (empty when they agree).

    ``how`` maps top-level keys to a comparison kind (``"quaternion"``, ``"rpy"``,
    ``"scaled"``).
    Only the keys of ``expected`` are compared: an implementation may return more.
    """
    how = how or {}
    if isinstance(expected, dict):
        if not isinstance(actual, dict):
            return [f"{path}: expected an object, got {str(actual)[:80]}"]
        problems: list[str] = []
        for key, value in expected.items():
            if key not in actual:
                problems.append(f"{path}.{key}: missing")
                continue
            kind = how.get(key) if path == "result" else None
            sub = f"{path}.{key}"
            if kind is not None:
                problems += _KINDS[kind](sub, value, actual[key], tolerance)
            else:
                problems += compare(value, actual[key], tolerance, None, sub)
        return problems
    if expected is None or isinstance(expected, bool | str):
        ok = actual == expected and type(actual) is type(expected)
        return [] if ok else [f"{path}: expected {expected!r}, got {str(actual)[:80]}"]
    if isinstance(expected, list) and not _all_numbers(expected):
        # A list of strings, objects or mixed values: element by element.
        if not isinstance(actual, list) or len(actual) != len(expected):
            return [f"{path}: expected a list of {len(expected)}, got {str(actual)[:80]}"]
        problems = []
        for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
            problems += compare(e, a, tolerance, None, f"{path}[{i}]")
        return problems
    if isinstance(expected, int) and not isinstance(expected, bool):
        if isinstance(actual, bool) or not isinstance(actual, int | float) or actual != expected:
            return [f"{path}: expected {expected!r}, got {str(actual)[:80]}"]
        return []
    return _numeric(path, expected, actual, tolerance)
