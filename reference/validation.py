"""Input validation shared by every reference module.

Each checker takes the value and the argument's public name, and either returns
the value as a float64 numpy array (or float) or raises a typed error from
:mod:`reference.errors` naming that argument. Shapes are written as tuples in
which ``None`` matches any length, so ``(None, 3)`` means "N x 3, N >= 0" and
a leading ``...`` means "any number of batch dimensions".
"""

from __future__ import annotations

from collections.abc import Sequence
from types import EllipsisType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reference.errors import (
    InvalidArgumentError,
    NonFiniteError,
    NotARotationError,
    ShapeError,
)

__all__ = [
    "ROTATION_TOLERANCE",
    "as_array",
    "as_positive",
    "as_rotation",
    "as_scalar",
]

#: Largest accepted deviation of a rotation matrix: max |R^T R - I| and
#: |det R - 1|. Loose enough for matrices printed to 4 decimals or chained a few
#: thousand times in float64, tight enough to reject a transposed-sign bug.
ROTATION_TOLERANCE = 1e-6

Shape = Sequence[EllipsisType | int | None]


def _shape_matches(actual: tuple[int, ...], expected: Shape) -> bool:
    if len(actual) == len(expected) and all(
        e is None or e == a for a, e in zip(actual, expected, strict=True)
    ):
        return True  # the common case: an exact shape, no leading ellipsis
    exp = list(expected)
    if exp and exp[0] is Ellipsis:
        tail = exp[1:]
        if len(actual) < len(tail):
            return False
        actual = actual[len(actual) - len(tail):]
        exp = tail
    if len(actual) != len(exp):
        return False
    return all(e is None or a == e for a, e in zip(actual, exp, strict=True))


def _shape_text(expected: Shape) -> str:
    parts = ["..." if e is Ellipsis else ("N" if e is None else str(e)) for e in expected]
    return "(" + ", ".join(parts) + ")"


def as_array(
    value: ArrayLike,
    name: str,
    shape: Shape | None = None,
    *,
    finite: bool = True,
) -> NDArray[np.float64]:
    """Return ``value`` as a float64 array, checking its shape and finiteness.

    Raises
    ------
    InvalidArgumentError
        If the value cannot be read as an array of real numbers.
    ShapeError
        If the shape does not match ``shape``.
    NonFiniteError
        If ``finite`` and any entry is NaN or infinite.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(name, f"not an array of real numbers ({exc})") from None
    if shape is not None and not _shape_matches(arr.shape, shape):
        raise ShapeError(name, f"expected shape {_shape_text(shape)}, got {arr.shape}")
    if finite and not np.isfinite(arr).all():
        raise NonFiniteError(name, "contains NaN or infinity")
    return arr


def as_scalar(value: Any, name: str) -> float:
    """Return ``value`` as a finite Python float."""
    arr = as_array(value, name, ())
    return float(arr)


def as_positive(value: Any, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float that is > 0 (or >= 0 with ``allow_zero``)."""
    x = as_scalar(value, name)
    if x < 0 or (x == 0 and not allow_zero):
        bound = "non-negative" if allow_zero else "positive"
        raise InvalidArgumentError(name, f"must be {bound}, got {x!r}")
    return x


def as_rotation(
    value: ArrayLike, name: str, *, tolerance: float = ROTATION_TOLERANCE
) -> NDArray[np.float64]:
    """Return ``value`` as a (..., 3, 3) array of proper rotation matrices.

    A rotation must satisfy ``max |R^T R - I| <= tolerance`` and
    ``|det R - 1| <= tolerance`` (:data:`ROTATION_TOLERANCE` by default).

    Raises
    ------
    NotARotationError
        If a matrix is not orthonormal or is a reflection (det -1).
    """
    r = as_array(value, name, (..., 3, 3))
    if r.size == 0:
        return r
    gram = np.matmul(np.swapaxes(r, -1, -2), r)
    orth_err = np.max(np.abs(gram - np.eye(3)), axis=(-2, -1))
    # det as the triple product of the rows: cheaper than LU for 3x3 batches.
    det = np.sum(r[..., 0, :] * np.cross(r[..., 1, :], r[..., 2, :]), axis=-1)
    if np.any(orth_err > tolerance):
        worst = float(np.max(orth_err))
        raise NotARotationError(
            name, f"not orthonormal: max |R^T R - I| = {worst:.3g} > {tolerance:g}"
        )
    if np.any(np.abs(det - 1.0) > tolerance):
        raise NotARotationError(name, "determinant is not +1 (a reflection, not a rotation)")
    return r
