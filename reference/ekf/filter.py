"""The EKF equations of thesis ch. 6 in textbook form: the normative reference.

:func:`predict` (eqs 6.5-6.6), :func:`update` (eqs 6.7-6.9, Joseph form, gating) and the
robot_localization initialization. Every function takes one filter (``x`` (15,), ``P`` (15, 15)) or
a batch along leading axes (``x`` (..., 15), ``P`` (..., 15, 15)); the state and its conventions are
in :mod:`agvloc.reference.ekf.state`, the motion model in :mod:`agvloc.reference.ekf.model`.
:class:`agvloc.reference.ekf.BatchFilter` computes the same equations in faster orders and is tested
against these functions; so does :mod:`agvloc.reference.ekf.single` for one filter, to which
:func:`predict` and :func:`update` hand a single ``x``, ``P`` (one line each, after the checks).

Departures from the print (errata, ch. 6):

- Eq 6.6 adds ``Q`` once per step; robot_localization adds ``dt * Q`` (Q is a rate). Both
  exist in the field, so :func:`predict` takes the convention as a required argument (E5).
- Eq 6.7: the innovation is ``z - h(x(k|k-1))`` with ``H`` evaluated at ``x(k|k-1)``, not
  at ``x(k-1|k-1)``; its angle entries are wrapped to (-pi, pi] (E2, E6).
- Eq 6.9: the gain ``L`` is n x m, not n x n, and both covariances are the a-priori
  ``P(k|k-1)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.ekf import single
from agvloc.reference.ekf.checks import as_covariance, as_dt, as_indices, as_q_convention, as_state
from agvloc.reference.ekf.linalg import sandwich, spd_solve, symmetrize
from agvloc.reference.ekf.model import transition_and_jacobian
from agvloc.reference.ekf.state import (
    ANGLE_INDICES,
    ORIENTATION,
    STATE_SIZE,
    TWO_D_INDICES,
    TWO_D_VARIANCE,
    QConvention,
)
from agvloc.reference.errors import ShapeError
from agvloc.reference.frames import wrap_angle
from agvloc.reference.validation import as_array, as_bool, as_positive, finite_result

__all__ = [
    "UpdateResult",
    "initialize_from_measurement",
    "predict",
    "two_d_pseudo_measurement",
    "update",
]

FloatArray = NDArray[np.float64]


def predict(
    x: ArrayLike,
    P: ArrayLike,
    dt: float,
    Q: ArrayLike,
    *,
    q_convention: QConvention,
    validate: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """The EKF prediction of eqs 6.5-6.6::

        x <- f(x, dt)               (6.5, eq 6.11's model, angles wrapped)
        P <- F P F^T + Q_k          (6.6, F = df/dx at the a-posteriori x(k-1|k-1))

    Parameters
    ----------
    x, P:
        State(s) (..., 15) and covariance(s) (..., 15, 15), symmetric positive
        semi-definite.
    dt:
        Step [s], finite and >= 0.
    Q:
        Process noise, (15, 15) or (..., 15, 15), symmetric positive semi-definite.
    q_convention:
        ``"per_step"``: ``Q_k = Q`` whatever ``dt`` (thesis eq 6.6);
        ``"rate"``: ``Q_k = dt * Q`` (robot_localization's ``predict``, Q is a rate in
        [unit^2 / s]). No default: the two differ by a factor ``dt``, so the caller must
        say which one its ``Q`` means.
    validate:
        Check every argument (shapes, finiteness, symmetry and positive
        semi-definiteness). Turn off only in a hot loop whose inputs are known valid.

    Returns
    -------
    x, P:
        The a-priori state ``x(k|k-1)`` and covariance ``P(k|k-1)``, symmetrized
        (``(P + P^T)/2``) so that round-off never makes it asymmetric.
    """
    validate = as_bool(validate, "validate")
    per_step = as_q_convention(q_convention) == "per_step"
    if validate:
        x = as_state(x)
        dt = as_dt(dt)
        P = as_covariance(P, "P", STATE_SIZE, x.shape[:-1])
        Q = as_covariance(Q, "Q", STATE_SIZE, x.shape[:-1])
    else:
        x, P, Q = (np.asarray(a, dtype=np.float64) for a in (x, P, Q))
    if x.ndim == 1 and P.ndim == 2 and Q.ndim == 2:  # one filter: ekf.single, the same bits
        return _checked_prediction(*single.predict_one(x, P, dt, Q, per_step=per_step), validate)
    x_pred, F = transition_and_jacobian(x, dt, validate=False)
    Q_k = Q if per_step else dt * Q
    P_pred = symmetrize(sandwich(F, P)) + Q_k
    return _checked_prediction(x_pred, P_pred, validate)


def _checked_prediction(
    x_pred: FloatArray, P_pred: FloatArray, validate: bool
) -> tuple[FloatArray, FloatArray]:
    if validate:
        # Finite but extreme inputs (1e300 m/s, dt = 1e300 s) overflow: raise, never inf.
        finite_result(x_pred, "x", "the predicted state")
        finite_result(P_pred, "P", "the predicted covariance")
    return x_pred, P_pred


class UpdateResult(NamedTuple):
    """What :func:`update` returns; batched fields have the batch shape of the state.

    Attributes
    ----------
    x, P:
        A-posteriori state ``x(k|k)`` (..., 15) and covariance ``P(k|k)`` (..., 15, 15);
        equal to the inputs where the measurement was rejected by the gate.
    innovation:
        ``nu = z - h(x(k|k-1))`` (..., m), angle entries wrapped to (-pi, pi].
    S:
        Innovation covariance ``H P H^T + R`` (..., m, m).
    nis:
        Normalized innovation squared ``nu^T S^-1 nu`` (...,): chi-square with m degrees of
        freedom when the filter is consistent; its square root is the Mahalanobis distance.
    accepted:
        Whether the measurement passed the gate (...,) (always true without a gate).
    """

    x: FloatArray
    P: FloatArray
    innovation: FloatArray
    S: FloatArray
    nis: FloatArray
    accepted: NDArray[np.bool_]


def wrap_measured_angles(values: FloatArray, indices: Sequence[int]) -> FloatArray:
    """``values`` (..., m) of the state entries ``indices`` with the angle entries wrapped
    to (-pi, pi] (errata E6), in place; returned."""
    columns = [j for j, i in enumerate(indices) if i in ANGLE_INDICES]
    if columns:
        # the angles of a measurement are usually adjacent: a slice, not a gathering copy
        adjacent = columns == list(range(columns[0], columns[-1] + 1))
        cols: slice | list[int] = slice(columns[0], columns[-1] + 1) if adjacent else columns
        values[..., cols] = wrap_angle(values[..., cols])
    return values


def joseph_covariance(
    P: FloatArray, HP: FloatArray, L: FloatArray, R: FloatArray, indices: NDArray[np.intp]
) -> FloatArray:
    """Eq 6.8 in Joseph form, ``(I - L H) P (I - L H)^T + L R L^T``, for ``H`` selecting
    the state entries ``indices`` (``HP = H P``, its rows ``indices`` of ``P``); symmetrized.

    Factored through ``H`` being a selection, with ``A = I - L H``:
    ``A P A^T + L R L^T = (A P) - (A P)[:, indices] L^T + (L R) L^T``, ``A P = P - L (H P)``,
    exact for any gain ``L`` (no optimal-gain simplification), with 15 x m x 15 products
    instead of 15^3. Not expanded into ``A P - (P H^T - L S) L^T``: with a huge prior (1e10
    and up) that subtracts numbers of the prior's size and loses the posterior's digits
    (at 1e16 it returns 0 for a variance of R).
    """
    Lt = np.swapaxes(L, -1, -2)
    AP = P - L @ HP
    P_new = AP - AP.take(indices, axis=-1) @ Lt + (L @ R) @ Lt
    return symmetrize(P_new)


def update(
    x: ArrayLike,
    P: ArrayLike,
    z: ArrayLike,
    R: ArrayLike,
    indices: Sequence[int],
    *,
    gate: float | None = None,
    validate: bool = True,
) -> UpdateResult:
    """The EKF correction of eqs 6.7-6.9 in Joseph form, for a measurement of a state subset.

    ``h(x) = x[indices]`` (every sensor of the thesis measures state entries directly:
    marker poses, Wi-Fi positions, IMU rates and accelerations; see
    :data:`agvloc.reference.ekf.state.MEASUREMENT_INDICES`), so ``H`` is the selection matrix and
    the same at every state. With ``x, P`` the a-priori ``x(k|k-1), P(k|k-1)``::

        nu = z - H x                   (6.7, angle entries wrapped to (-pi, pi])
        S  = H P H^T + R
        L  = P H^T S^-1                (6.9, n x m)
        x  <- x + L nu                 (6.7, angles wrapped)
        P  <- (I - L H) P (I - L H)^T + L R L^T     (6.8, Joseph form)

    and the gate: ``nu^T S^-1 nu >= gate^2`` rejects the measurement.

    Parameters
    ----------
    x, P:
        A-priori state(s) (..., 15) and covariance(s) (..., 15, 15).
    z:
        Measurement (..., m) of the entries ``indices``, finite. NaN is rejected here;
        :class:`agvloc.reference.ekf.Filter` drops NaN entries first, as robot_localization does.
    R:
        Measurement covariance (m, m) or (..., m, m), symmetric positive semi-definite
        with ``H P H^T + R`` positive definite.
    indices:
        The m distinct state indices measured, in the order of ``z``.
    gate:
        Mahalanobis-distance threshold: a measurement with ``nu^T S^-1 nu >= gate^2`` is
        rejected and leaves ``x, P`` unchanged (robot_localization's
        ``*_rejection_threshold``). ``None`` accepts everything.
    validate:
        Check every argument. Turn off only in a hot loop whose inputs are known valid.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidArgumentError
        Bad argument (named in the error), including indices outside the state.
    DegenerateGeometryError
        ``H P H^T + R`` is singular (``R`` named).
    """
    validate = as_bool(validate, "validate")
    if validate:
        x, P, z, R, idx, gate = _checked_update_arguments(x, P, z, R, indices, gate)
    else:
        idx = tuple(indices)
        x, P, z, R = (np.asarray(a, dtype=np.float64) for a in (x, P, z, R))
    if x.ndim == 1 and P.ndim == 2 and z.ndim == 1 and R.ndim == 2:  # one filter: ekf.single
        x_new, P_new, innovation, S, nis, ok = single.update_one(x, P, z, R, idx, gate)
        return _checked_update(
            UpdateResult(x_new, P_new, innovation, S, np.asarray(nis), np.asarray(ok)), validate
        )
    batch: tuple[int, ...] = ()
    if x.ndim > 1 or P.ndim > 2 or z.ndim > 1 or R.ndim > 2:
        batch = np.broadcast_shapes(x.shape[:-1], P.shape[:-2], z.shape[:-1], R.shape[:-2])
    if x.shape[:-1] != batch:  # a single state or covariance serves the whole batch
        x = np.broadcast_to(x, (*batch, STATE_SIZE))
    if P.shape[:-2] != batch:
        P = np.broadcast_to(P, (*batch, STATE_SIZE, STATE_SIZE))
    ix = np.asarray(idx, dtype=np.intp)

    innovation = wrap_measured_angles(z - x.take(ix, axis=-1), idx)  # nu = z - H x (6.7)
    HP = P.take(ix, axis=-2)  # H P: the rows idx of P
    S = HP.take(ix, axis=-1) + R  # H P H^T + R (a selection of symmetric P is symmetric)
    # One solve gives L^T = S^-1 H P (6.9; S and P symmetric) and S^-1 nu.
    solved = spd_solve(S, np.concatenate([HP, innovation[..., None]], axis=-1))
    L = np.swapaxes(solved[..., :STATE_SIZE], -1, -2)
    nis = np.einsum("...i,...i->...", innovation, solved[..., STATE_SIZE])
    x_new = x + (L @ innovation[..., None])[..., 0]  # x + L nu (6.7)
    x_new[..., ORIENTATION] = wrap_angle(x_new[..., ORIENTATION])
    P_new = joseph_covariance(P, HP, L, R, ix)  # (6.8)

    accepted = np.ones(batch, dtype=bool) if gate is None else nis < gate * gate
    if not accepted.all():  # a rejected measurement leaves the filter as it was
        x_new = np.where(accepted[..., None], x_new, x)
        P_new = np.where(accepted[..., None, None], P_new, P)
    result = UpdateResult(x_new, P_new, innovation, S, np.asarray(nis), np.asarray(accepted))
    return _checked_update(result, validate)


def _checked_update(result: UpdateResult, validate: bool) -> UpdateResult:
    if validate:
        # Finite but extreme inputs (1e300 m, a 1e-300 variance) overflow: the error names
        # what the caller can change.
        finite_result(result.x, "z", "the updated state")
        finite_result(result.P, "R", "the updated covariance")
        finite_result(result.nis, "R", "the normalized innovation squared")
    return result


def _checked_update_arguments(
    x: ArrayLike,
    P: ArrayLike,
    z: ArrayLike,
    R: ArrayLike,
    indices: Sequence[int],
    gate: float | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, tuple[int, ...], float | None]:
    idx = as_indices(indices)
    m = len(idx)
    xa = as_state(x)
    Pa = as_covariance(P, "P", STATE_SIZE, xa.shape[:-1])
    za = as_array(z, "z", (..., m))
    try:
        if za.ndim > 1 and xa.ndim > 1:  # a single z or x broadcasts against any batch
            np.broadcast_shapes(za.shape[:-1], xa.shape[:-1])
    except ValueError:
        raise ShapeError(
            "z", f"batch shape {za.shape[:-1]} does not match the state's {xa.shape[:-1]}"
        ) from None
    Ra = as_covariance(R, "R", m, xa.shape[:-1])
    g = None if gate is None else as_positive(gate, "gate")
    return xa, Pa, za, Ra, idx, g


def initialize_from_measurement(
    x: ArrayLike, P: ArrayLike, z: ArrayLike, R: ArrayLike, indices: Sequence[int]
) -> tuple[FloatArray, FloatArray]:
    """Copy a measurement into the state and covariance, as robot_localization does first.

    ``x[indices] = z`` (angles wrapped), ``P[indices, indices] = R`` and the
    cross-covariances between measured and unmeasured entries are set to zero (so ``P``
    stays positive semi-definite); unmeasured entries keep their values. Single filter or
    batch, like :func:`update`.
    """
    idx = as_indices(indices)
    x = as_state(x)
    P = as_covariance(P, "P", STATE_SIZE, x.shape[:-1])
    z = as_array(z, "z", (..., len(idx)))
    R = as_covariance(R, "R", len(idx), x.shape[:-1])
    batch = np.broadcast_shapes(x.shape[:-1], P.shape[:-2], z.shape[:-1], R.shape[:-2])
    x_new = np.broadcast_to(x, (*batch, STATE_SIZE)).copy()
    P_new = np.broadcast_to(P, (*batch, STATE_SIZE, STATE_SIZE)).copy()
    ix = np.asarray(idx)
    x_new[..., ix] = z
    x_new[..., ORIENTATION] = wrap_angle(x_new[..., ORIENTATION])
    P_new[..., ix, :] = 0.0
    P_new[..., :, ix] = 0.0
    P_new[..., ix[:, None], ix[None, :]] = R
    return x_new, P_new


def two_d_pseudo_measurement() -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """robot_localization's ``two_d_mode`` measurement: ``(z, R, indices)``.

    Zeros for z, roll, pitch, vz, vroll, vpitch, az (:data:`TWO_D_INDICES`) with variance
    :data:`TWO_D_VARIANCE` each, fused with every measurement so the filter stays planar
    (thesis ch. 8 evaluates x, y, yaw only).
    """
    m = len(TWO_D_INDICES)
    return np.zeros(m), TWO_D_VARIANCE * np.eye(m), TWO_D_INDICES
