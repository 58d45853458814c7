"""Filter consistency over Monte Carlo runs: NEES, NIS and their chi-square bounds.

A Kalman filter is consistent when its errors match its covariance (Bar-Shalom, Li and
Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001, sec. 5.4):

- NEES ``eps = e^T P^-1 e`` with ``e = x_true - x_hat`` is chi-square with n degrees of
  freedom (n = state size);
- NIS ``nu^T S^-1 nu`` (:attr:`agvloc.reference.ekf.UpdateResult.nis`) is chi-square with m
  (measurement size).

Averaged over N independent runs at one time step, ``N * mean`` is chi-square with ``N n``
degrees of freedom, so the two-sided ``1 - alpha`` interval of the mean is
``chi2.ppf([alpha/2, 1 - alpha/2], N n) / N`` (:func:`chi_square_bounds`). These are the
checks the thesis never made (ch. 8 reports only error statistics) and that any
implementation of its EKF can be held to on data where its model is true.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from agvloc.reference.ekf.state import ANGLE_INDICES, STATE_SIZE
from agvloc.reference.errors import DegenerateGeometryError, InvalidArgumentError, ShapeError
from agvloc.reference.frames import wrap_angle
from agvloc.reference.validation import MAX_SIZE, as_array, as_int, as_positive, finite_result

__all__ = [
    "average_nees",
    "chi_square_bounds",
    "fraction_inside",
    "nees",
    "nis",
]

FloatArray = NDArray[np.float64]


def _cholesky(P: FloatArray, name: str) -> FloatArray:
    try:
        return np.asarray(np.linalg.cholesky(P), dtype=np.float64)
    except np.linalg.LinAlgError:
        raise DegenerateGeometryError(
            name, "not positive definite: the normalized error is undefined"
        ) from None


def _normalized_square(e: FloatArray, P: FloatArray, name: str) -> FloatArray:
    chol = _cholesky(P, name)
    # e^T P^-1 e = |C^-1 e|^2 with P = C C^T.
    y = np.linalg.solve(chol, e[..., None])[..., 0]
    out = np.asarray(np.sum(y * y, axis=-1), dtype=np.float64)
    # Finite inputs can still overflow (an error of 1e300, a variance of 1e-320).
    finite_result(out, name, "the normalized error squared")
    return out


def nees(
    x_true: ArrayLike,
    x_estimate: ArrayLike,
    P: ArrayLike,
    *,
    angle_indices: Sequence[int] | None = None,
) -> FloatArray:
    """Normalized estimation error squared ``e^T P^-1 e`` per filter, shape (...).

    Not from the thesis: the standard consistency test (Bar-Shalom et al.), checking ch. 6.

    ``x_true`` and ``x_estimate`` are (..., n), ``P`` (..., n, n) positive definite. The
    error's angle entries are wrapped to (-pi, pi]; by default these are
    :data:`agvloc.reference.ekf.ANGLE_INDICES` when n = 15, none otherwise. An error so large
    (or a covariance so small, subnormal) that the result overflows float64 raises
    ``NonFiniteError`` ("value too large") naming ``P``.

    Raises
    ------
    ShapeError
        Inconsistent shapes.
    DegenerateGeometryError
        ``P`` not positive definite.
    """
    # The covariance fixes n (it must be square), so a mis-shaped state is named as such.
    cov = as_array(P, "P", (..., None, None))
    n = cov.shape[-1]
    if cov.ndim < 2 or cov.shape[-2] != n:
        raise ShapeError("P", f"expected square (..., n, n) matrices, got {cov.shape}")
    xt = as_array(x_true, "x_true", (..., n))
    xe = as_array(x_estimate, "x_estimate", (..., n))
    try:
        np.broadcast_shapes(xt.shape[:-1], xe.shape[:-1], cov.shape[:-2])
    except ValueError:
        raise ShapeError(
            "P", f"batch shape {cov.shape[:-2]} does not match the states' {xt.shape[:-1]}"
        ) from None
    if angle_indices is None:
        angle_indices = ANGLE_INDICES if n == STATE_SIZE else ()
    if isinstance(angle_indices, str | bytes) or not isinstance(angle_indices, Sequence):
        raise InvalidArgumentError("angle_indices", "expected a sequence of indices")
    angle_indices = [as_int(i, "angle_indices") for i in angle_indices]
    bad = [i for i in angle_indices if not 0 <= i < n]
    if bad:
        raise InvalidArgumentError("angle_indices", f"{bad} outside 0..{n - 1}")
    try:
        e = np.broadcast_to(xt - xe, np.broadcast_shapes(xt.shape, xe.shape)).copy()
        finite_result(e, "x_estimate", "the estimation error")
    except ValueError:
        raise ShapeError(
            "x_estimate", f"shape {xe.shape} does not match x_true {xt.shape}"
        ) from None
    if angle_indices:
        cols = list(angle_indices)
        e[..., cols] = wrap_angle(e[..., cols])
    return _normalized_square(e, cov, "P")


def nis(innovation: ArrayLike, S: ArrayLike) -> FloatArray:
    """Normalized innovation squared ``nu^T S^-1 nu``, shape (...).

    Not from the thesis: the standard consistency test (Bar-Shalom et al.), checking ch. 6.

    ``innovation`` (..., m) already wrapped (as :func:`agvloc.reference.ekf.update` returns it),
    ``S`` (..., m, m) positive definite.
    """
    cov = as_array(S, "S", (..., None, None))
    m = cov.shape[-1]
    if cov.shape[-2] != m:
        raise ShapeError("S", f"expected square (..., m, m) matrices, got {cov.shape}")
    nu = as_array(innovation, "innovation", (..., m))
    try:
        np.broadcast_shapes(nu.shape[:-1], cov.shape[:-2])
    except ValueError:
        raise ShapeError(
            "S", f"batch shape {cov.shape[:-2]} does not match the innovations' {nu.shape[:-1]}"
        ) from None
    return _normalized_square(nu, cov, "S")


def chi_square_bounds(dof: int, runs: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds of the mean of ``runs`` independent chi-square(``dof``) values.

    ``chi2.ppf([alpha/2, 1 - alpha/2], runs * dof) / runs`` with ``alpha = 1 - confidence``
    (Bar-Shalom et al. 2001, eq 5.4.2-8). For one run it is the interval of a single
    NEES or NIS value.
    """
    dof = as_int(dof, "dof", minimum=1, maximum=MAX_SIZE)
    runs = as_int(runs, "runs", minimum=1, maximum=MAX_SIZE)
    c = as_positive(confidence, "confidence")
    if c >= 1.0:
        raise InvalidArgumentError("confidence", f"must be in (0, 1), got {confidence!r}")
    alpha = 1.0 - c
    k = int(runs) * int(dof)
    lo, hi = stats.chi2.ppf([alpha / 2.0, 1.0 - alpha / 2.0], k) / int(runs)
    return float(lo), float(hi)


def average_nees(
    x_true: ArrayLike,
    x_estimate: ArrayLike,
    P: ArrayLike,
    *,
    angle_indices: Sequence[int] | None = None,
) -> FloatArray:
    """NEES averaged over Monte Carlo runs: inputs (runs, steps, n), result (steps,).

    Not from the thesis: the standard Monte Carlo consistency test (Bar-Shalom et al.).
    """
    eps = nees(x_true, x_estimate, P, angle_indices=angle_indices)
    if eps.ndim != 2:
        raise ShapeError("x_true", f"expected (runs, steps, n), got {np.shape(x_true)}")
    return np.asarray(eps.mean(axis=0), dtype=np.float64)


def fraction_inside(values: ArrayLike, bounds: tuple[float, float]) -> float:
    """Fraction of ``values`` inside the closed interval ``bounds`` (a consistent filter's
    per-step average NEES falls inside its 95% bounds about 95% of the time).

    Not from the thesis: a summary of the consistency test.
    """
    v = as_array(values, "values")
    b = as_array(bounds, "bounds", (2,))
    lo, hi = float(b[0]), float(b[1])
    if not lo <= hi:
        raise InvalidArgumentError("bounds", f"lower {lo!r} above upper {hi!r}")
    if v.size == 0:
        raise ShapeError("values", "empty")
    return float(np.mean((v >= lo) & (v <= hi)))
