"""The checks of the EKF's arguments: states, covariances, steps, measured indices.

Not from the thesis: what makes a bad argument raise a typed error from
:mod:`agvloc.reference.errors` naming it (CONTRIBUTING), shared by the filter equations, the
stream filter and the batch filter.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack as _lapack

from agvloc.reference.ekf.state import STATE_SIZE
from agvloc.reference.errors import InvalidArgumentError, NonFiniteError, ShapeError
from agvloc.reference.validation import as_array, as_choice, as_positive

__all__: list[str] = []  # helpers of the package, not its API

FloatArray = NDArray[np.float64]

# Relative tolerances for "symmetric positive semi-definite": loose enough for covariances
# printed to a few digits or propagated a million steps, tight enough to reject a
# non-symmetric matrix or a clearly negative eigenvalue.
_SYMMETRY_RTOL = 1e-9
_PSD_RTOL = 1e-9


def as_state(x: ArrayLike, name: str = "x") -> FloatArray:
    """``x`` as float64 state(s) (..., 15), finite."""
    return as_array(x, name, (..., STATE_SIZE))


def check_psd(P: FloatArray, name: str) -> None:
    """Raise unless every matrix of ``P`` (..., n, n) is symmetric positive semi-definite.

    Symmetric within a relative ``1e-9`` of its largest entry; positive semi-definite when
    its smallest eigenvalue is >= ``-1e-9`` times its largest magnitude. A Cholesky
    factorization that succeeds proves definiteness cheaply; only when it fails are the
    eigenvalues computed, to accept semi-definite matrices (zero variances).
    """
    if P.size == 0:
        return
    if P.ndim == 2:  # one matrix: the same checks with less per-call overhead
        scale2 = float(np.abs(P).max())
        if float(np.abs(P - P.T).max()) > _SYMMETRY_RTOL * scale2:
            raise InvalidArgumentError(name, "not symmetric")
        if _lapack.dpotrf(P, lower=1, clean=0)[1] == 0:
            return  # Cholesky succeeded: positive definite
    scale = np.max(np.abs(P), axis=(-2, -1))
    asym = np.max(np.abs(P - np.swapaxes(P, -1, -2)), axis=(-2, -1))
    if np.any(asym > _SYMMETRY_RTOL * scale):
        raise InvalidArgumentError(name, "not symmetric")
    try:
        np.linalg.cholesky(P)
        return
    except np.linalg.LinAlgError:
        pass
    eig = np.linalg.eigvalsh(0.5 * (P + np.swapaxes(P, -1, -2)))
    if np.any(eig[..., 0] < -_PSD_RTOL * np.max(np.abs(eig), axis=-1)):
        raise InvalidArgumentError(
            name, f"not positive semi-definite (smallest eigenvalue {float(np.min(eig)):.3g})"
        )


def check_finite_psd(R: FloatArray, name: str) -> None:
    """Raise unless ``R`` is finite and symmetric positive semi-definite."""
    if not np.all(np.isfinite(R)):
        raise NonFiniteError(name, "contains NaN or infinity for a finite measurement entry")
    check_psd(R, name)


def as_covariance(
    P: ArrayLike, name: str, n: int, batch_shape: tuple[int, ...] | None = None
) -> FloatArray:
    """``P`` as symmetric positive semi-definite (..., n, n) matrices whose batch shape
    broadcasts against ``batch_shape``."""
    arr = as_array(P, name, (..., n, n))
    if batch_shape and arr.ndim > 2:  # a single matrix broadcasts against any batch
        try:
            np.broadcast_shapes(arr.shape[:-2], batch_shape)
        except ValueError:
            raise ShapeError(
                name, f"batch shape {arr.shape[:-2]} does not match the state's {batch_shape}"
            ) from None
    check_psd(arr, name)
    return arr


def as_q_convention(q_convention: Any) -> str:
    """``"per_step"`` or ``"rate"`` (eq 6.6; :data:`agvloc.reference.ekf.state.QConvention`)."""
    return as_choice(q_convention, "q_convention", ("per_step", "rate"))


def as_dt(dt: ArrayLike) -> float:
    """A time step [s], finite and >= 0."""
    return as_positive(dt, "dt", allow_zero=True)


def as_indices(indices: Sequence[int] | ArrayLike) -> tuple[int, ...]:
    """Distinct state indices 0..14 of a measurement, at least one."""
    try:
        arr = np.asarray(indices)
    except (TypeError, ValueError):
        raise InvalidArgumentError("indices", "not a sequence of integers") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ShapeError("indices", f"expected a non-empty 1-D sequence, got shape {arr.shape}")
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        if np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise InvalidArgumentError("indices", f"not integers (dtype {arr.dtype})")
    out = tuple(int(i) for i in arr)
    bad = [i for i in out if not 0 <= i < STATE_SIZE]
    if bad:
        raise InvalidArgumentError(
            "indices", f"{bad} outside the state (valid: 0..{STATE_SIZE - 1})"
        )
    if len(set(out)) != len(out):
        raise InvalidArgumentError("indices", f"repeated entries in {list(out)}")
    return out
