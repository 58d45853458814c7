"""The small linear algebra of the filter equations, for one filter or a stack of them.

Not from the thesis: how ``S^-1`` (eq 6.9) and ``F P F^T`` (eq 6.6) are computed, kept out
of :mod:`agvloc.reference.ekf.filter` so that the equations read as printed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack as _lapack

from agvloc.reference.errors import DegenerateGeometryError

__all__: list[str] = []  # helpers of the package, not its API

FloatArray = NDArray[np.float64]

#: The error of a ``S = H P H^T + R`` that is not positive definite (``R`` is named: it is
#: what the caller controls).
NOT_POSITIVE_DEFINITE_S = (
    "the innovation covariance H P H^T + R is not positive definite: "
    "the measurement cannot be weighed"
)


def symmetrize(P: FloatArray) -> FloatArray:
    """``(P + P^T) / 2``: round-off never leaves a covariance asymmetric."""
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def sandwich(F: FloatArray, P: FloatArray) -> FloatArray:
    """``F P F^T`` of one matrix or of stacks (..., n, n)."""
    if F.ndim == 2 and P.ndim == 2:
        return np.asarray(F @ P @ F.T, dtype=np.float64)
    # For stacks of small matrices einsum's contraction path beats matmul's loop.
    return np.asarray(np.einsum("...ij,...jk,...lk->...il", F, P, F, optimize=True))


def _cholesky(S: FloatArray) -> FloatArray:
    try:
        return np.asarray(np.linalg.cholesky(S), dtype=np.float64)
    except np.linalg.LinAlgError:
        raise DegenerateGeometryError("R", NOT_POSITIVE_DEFINITE_S) from None


def spd_inverse(S: FloatArray) -> FloatArray:
    """``S^-1`` for symmetric positive-definite ``S`` (..., m, m), by Cholesky ``S = C C^T``.

    ``S^-1 = C^-T C^-1``, with ``C^-1`` by forward substitution vectorized over the batch:
    for the small m of a measurement and thousands of filters this beats one LAPACK call
    per filter (``numpy.linalg.inv``/``solve`` loop over the batch).

    Raises
    ------
    DegenerateGeometryError
        ``S`` is not positive definite (``R`` named).
    """
    chol = _cholesky(S)
    m = S.shape[-1]
    c = np.moveaxis(chol, (-2, -1), (0, 1))  # c[i][j] is the batch of C_ij
    inv_diag = [1.0 / c[i, i] for i in range(m)]
    ci = np.zeros_like(c)  # C^-1, lower triangular
    for j in range(m):
        ci[j, j] = inv_diag[j]
        for i in range(j + 1, m):
            acc = c[i, j] * ci[j, j]
            for k in range(j + 1, i):
                acc = acc + c[i, k] * ci[k, j]
            ci[i, j] = -acc * inv_diag[i]
    inv_c = np.moveaxis(ci, (0, 1), (-2, -1))
    return np.asarray(np.swapaxes(inv_c, -1, -2) @ inv_c, dtype=np.float64)


def spd_solve(S: FloatArray, B: FloatArray) -> FloatArray:
    """``S^-1 B`` for symmetric positive-definite ``S`` (..., m, m) and ``B`` (..., m, k).

    One matrix: LAPACK ``dposv`` (Cholesky and solve in one call); a stack:
    :func:`spd_inverse` times ``B``.

    Raises
    ------
    DegenerateGeometryError
        ``S`` is not positive definite (``R`` named).
    """
    if S.ndim == 2 and B.ndim == 2:
        _, solution, info = _lapack.dposv(S, B)
        if info != 0:  # info > 0: S is not positive definite
            _cholesky(S)  # raises the typed error
            raise DegenerateGeometryError("R", f"LAPACK dposv failed (info {info})")
        return np.asarray(solution, dtype=np.float64)
    return np.asarray(spd_inverse(S) @ B, dtype=np.float64)
