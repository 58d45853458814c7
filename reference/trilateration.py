"""Trilateration from beacon ranges (thesis section 5.2, eqs 5.6-5.21).

The receiver position ``P`` is found from its ranges ``r_i`` to beacons
``B_i`` (the ranges come from RSSI through eq 5.5, :mod:`agvloc.reference.rssi`):

1. :func:`linearize` subtracts the sphere of a reference beacon ``B_j`` from
   the others (eqs 5.9-5.13), giving ``A rho = b`` with ``rho = P - B_j``
   (eqs 5.14-5.15): **n - 1** equations for n beacons.
2. :func:`solve_normal_equations` (eq 5.18) or :func:`solve_pseudo_inverse`
   (eq 5.19) solves it in the least-squares sense, and the reference is added
   back (eq 5.20) by :func:`trilaterate_lls`.
3. :func:`receiver_to_vehicle` moves the receiver fix to the vehicle origin
   (eq 5.21, with the vehicle's rotation).
4. :func:`trilaterate_ml_batch` refines the linear fix by maximum likelihood
   (Levenberg-Marquardt), and :func:`crlb` is the Cramer-Rao bound any
   unbiased estimator is measured against (Patwari et al. 2003).

Conventions
-----------
SI units (metres); world frame ENU (REP-103, z up); beacons are an ``(N, 3)``
array of world positions, ranges an ``(N,)`` array (``(E, N)`` for E epochs).
``R_v_w, t_r_v`` follow ``p_w = R_v_w p_v + t_v_w``.

Departures from the print (see ``docs/errata.md``)
---------------------------------------------------
- Linearizing n beacons against one of them leaves **n - 1** equations; the
  text after eq 5.12 says ``n - 2`` (its own eq 5.15 has n - 1 rows).
- "At least 4 beacons" is necessary but not sufficient: the rows of ``A`` must
  span 3D. Every layout of thesis Appendix A has all beacons at z = 5 m, so
  the third column of ``A`` is zero, ``A^T A`` is singular and the
  pseudo-inverse of eq 5.19 silently returns ``z = z_0``. This module detects
  the rank deficiency (status ``COPLANAR``) and offers a 2D solve with a known
  receiver height (``known_height=``) instead.
- Table A.4 lists transmitters 0 and 7 at the same point. A duplicate beacon
  adds no geometry, so beacons are counted by distinct position; when the
  reference has a twin its row of ``A`` is zero.
- Eq 5.21 ``V = P - T_r^v`` ignores the vehicle's rotation; the receiver
  offset is fixed in the vehicle frame, so ``p_v = P - R_v^w T_r^v``.

Degenerate geometry
-------------------
The single-epoch functions raise
:class:`~agvloc.reference.errors.DegenerateGeometryError`; the ``*_batch`` functions
return a per-epoch :class:`Status` instead and go on. ``A`` is treated as rank
deficient when ``s_min < RANK_TOLERANCE * s_max`` (its singular values), i.e.
a condition number above ``1 / RANK_TOLERANCE``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.errors import (
    DegenerateGeometryError,
    InvalidArgumentError,
    NonFiniteError,
    ShapeError,
)
from agvloc.reference.validation import (
    MAX_SIZE,
    as_array,
    as_bool,
    as_int,
    as_positive,
    as_rotation,
    as_scalar,
    finite_result,
)

__all__ = [
    "DUPLICATE_TOLERANCE",
    "MAX_MAGNITUDE",
    "RANK_TOLERANCE",
    "BatchResult",
    "LinearSystem",
    "Status",
    "TrilaterationResult",
    "crlb",
    "crlb_rmse",
    "duplicate_pairs",
    "linearize",
    "ml_start_weights",
    "rank_and_condition",
    "receiver_to_vehicle",
    "solve_normal_equations",
    "solve_pseudo_inverse",
    "trilaterate_lls",
    "trilaterate_lls_batch",
    "trilaterate_ml",
    "trilaterate_ml_batch",
]

#: Relative singular-value threshold below which ``A`` is rank deficient
#: (condition number above 1e6). For beacons tens of metres apart this calls a
#: layout coplanar when its out-of-plane spread is below ~0.1 mm.
RANK_TOLERANCE = 1e-6

#: Beacons closer than this (metres) are the same point (Table A.4's 0 and 7).
DUPLICATE_TOLERANCE = 1e-9

#: Largest accepted coordinate, range or height magnitude (metres): far beyond
#: any localization problem, small enough that the sums of products of squares
#: in the normal equations and their determinants stay finite in float64.
MAX_MAGNITUDE = 1e30

Reference = Literal["first", "nearest", "mean"] | int
NoiseModel = Literal["log_normal", "gaussian"]
FloatArray = NDArray[np.float64]


class Status(IntEnum):
    """Outcome of one epoch of a batched solve."""

    OK = 0
    #: Fewer usable beacons than dims + 1 (4 in 3D, 3 with a known height).
    TOO_FEW_BEACONS = 1
    #: Enough beacons, but not enough distinct positions (Table A.4).
    DUPLICATE_BEACONS = 2
    #: The beacons (their horizontal projections with a known height) are on a line.
    COLLINEAR = 3
    #: The beacons are coplanar: the 3D solve is rank 2 (every thesis layout).
    COPLANAR = 4
    #: The integer reference beacon is not usable in this epoch.
    REFERENCE_NOT_USABLE = 5
    #: The maximum-likelihood iteration ran out of its budget (position kept).
    NOT_CONVERGED = 6


# --------------------------------------------------------------------------
# input checks


def _bounded(arr: FloatArray, name: str) -> FloatArray:
    # the normal equations hold products of squares: keep them inside float64
    if arr.size and np.nanmax(np.abs(arr)) > MAX_MAGNITUDE:
        raise InvalidArgumentError(
            name, f"magnitudes above {MAX_MAGNITUDE:g} m overflow the normal equations"
        )
    return arr


def _beacons(value: ArrayLike) -> FloatArray:
    return _bounded(as_array(value, "beacons", (None, 3)), "beacons")


def _ranges(value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    r = as_array(value, "ranges")
    if r.shape != shape:
        raise ShapeError("ranges", f"expected shape {shape} to match beacons, got {r.shape}")
    if np.any(r <= 0):
        raise InvalidArgumentError("ranges", "every range must be positive (metres)")
    return _bounded(r, "ranges")


def _mask(value: ArrayLike | None, shape: tuple[int, ...]) -> NDArray[np.bool_]:
    if value is None:
        return np.ones(shape, dtype=bool)
    m = np.asarray(value)
    if m.dtype != np.bool_:
        raise InvalidArgumentError("usable", f"must be a boolean mask, got dtype {m.dtype}")
    if m.shape != shape:
        raise ShapeError("usable", f"expected shape {shape} to match ranges, got {m.shape}")
    return m


def _dims(known_height: object) -> int:
    return 3 if known_height is None else 2


# --------------------------------------------------------------------------
# the linear system (eqs 5.9-5.15) and its solution (eqs 5.16-5.20)


@dataclass(frozen=True)
class LinearSystem:
    """``A rho = b`` of eq 5.14, with ``rho = P - origin``.

    Attributes
    ----------
    A:
        ``(m, k)`` rows ``B_i - origin`` (eq 5.15); ``k = 2`` with a known height.
    b:
        ``(m,)`` right-hand side ``b_{i,j}`` (eq 5.11).
    origin:
        ``(3,)`` the point ``rho`` is measured from: the reference beacon, or
        the beacons' centroid for ``reference="mean"``.
    reference:
        Index of the reference beacon, None for the centroid.
    rows:
        Beacon index of each row.
    """

    A: FloatArray
    b: FloatArray
    origin: FloatArray
    reference: int | None
    rows: tuple[int, ...]


def linearize(
    beacons: ArrayLike,
    ranges: ArrayLike,
    reference: int | Literal["mean"] = 0,
    *,
    known_height: float | None = None,
) -> LinearSystem:
    """Linearize the sphere equations against a reference (eqs 5.9-5.15).

    With reference beacon ``B_j`` each other beacon gives one row (eq 5.11)::

        (B_i - B_j) . (P - B_j) = b_ij = (r_j^2 - r_i^2 + d_ij^2) / 2

    so n beacons give **n - 1** rows (the text says n - 2; eq 5.15 has n - 1).

    ``reference="mean"`` averages this equation over every choice of ``j``,
    which is the same as linearizing against the centroid ``c`` of the
    beacons: ``(B_i - c) . (P - c) = (|B_i - c|^2 - r_i^2 + mean_k(r_k^2 -
    |B_k - c|^2)) / 2``, one row per beacon (n rows, rank at most n - 1 since
    they sum to zero); it does not depend on the order of the beacons.

    ``known_height`` (the receiver's world z) moves the z term to the right
    side, ``b_i -= (z_i - z_o)(h - z_o)``, and drops the third column, so
    coplanar beacons still give a 2D fix (departure: the thesis has no such
    option and its layouts are all coplanar).
    """
    p = _beacons(beacons)
    n = p.shape[0]
    r = _ranges(ranges, (n,))
    if isinstance(reference, str):
        if reference != "mean":
            raise InvalidArgumentError(
                "reference", f"must be an index or 'mean', got {reference!r}"
            )
        if n == 0:
            raise DegenerateGeometryError("beacons", "no beacons to linearize")
        origin = p.mean(axis=0)
        q = p - origin
        kappa = float(np.mean(r**2 - np.sum(q**2, axis=1)))
        A = q
        b = 0.5 * (np.sum(q**2, axis=1) - r**2 + kappa)
        ref: int | None = None
        rows = tuple(range(n))
    else:
        j = as_int(reference, "reference")
        if not 0 <= j < n:
            raise InvalidArgumentError("reference", f"index {j} is not a beacon (0..{n - 1})")
        rows = tuple(i for i in range(n) if i != j)
        origin = p[j]
        A = p[list(rows)] - origin  # eq 5.15
        d_ij2 = np.sum(A**2, axis=1)  # eq 5.12 squared
        b = 0.5 * (r[j] ** 2 - r[list(rows)] ** 2 + d_ij2)  # eq 5.11
        ref = j
    if known_height is not None:
        h = float(_bounded(np.asarray(as_scalar(known_height, "known_height")), "known_height"))
        b = b - A[:, 2] * (h - origin[2])
        A = A[:, :2]
    return LinearSystem(A=A, b=b, origin=origin.copy(), reference=ref, rows=rows)


def rank_and_condition(A: ArrayLike) -> tuple[int, float]:
    """Numerical rank and 2-norm condition number of ``A`` from its singular values.

    Section 5.2.2: "well formed if and only if A^T A is not singular or poorly conditioned".

    The rank counts singular values above ``RANK_TOLERANCE * s_max``; the
    condition number is ``s_max / s_min`` (inf when ``s_min = 0`` or ``A`` has
    fewer rows than columns).
    """
    a = as_array(A, "A", (None, None))
    if a.size == 0:
        return 0, math.inf
    s = np.linalg.svd(a, compute_uv=False)
    k = a.shape[1]
    rank = int(np.sum(s > RANK_TOLERANCE * s[0])) if s[0] > 0 else 0
    smin = s[-1] if s.size == k else 0.0
    return rank, (float(s[0] / smin) if smin > 0 else math.inf)


def solve_normal_equations(A: ArrayLike, b: ArrayLike) -> FloatArray:
    """Least-squares ``rho = (A^T A)^-1 A^T b`` (eq 5.18).

    Raises :class:`~agvloc.reference.errors.DegenerateGeometryError` naming ``A``
    when ``A^T A`` is singular or so badly conditioned that eq 5.18 is not
    "well formed" (the thesis's own caveat): rank below the column count.
    """
    a = as_array(A, "A", (None, None))
    bb = as_array(b, "b", (a.shape[0],))
    rank, cond = rank_and_condition(a)
    if rank < a.shape[1]:
        raise DegenerateGeometryError(
            "A", f"rank {rank} < {a.shape[1]} (condition number {cond:.3g}): A^T A is singular"
        )
    return np.asarray(np.linalg.solve(a.T @ a, a.T @ bb), dtype=np.float64)


def solve_pseudo_inverse(A: ArrayLike, b: ArrayLike) -> FloatArray:
    """Minimum-norm least-squares ``rho = A^+ b`` (eq 5.19, SVD).

    This never fails, and that is its trap: for coplanar beacons at z = z_0
    the z column of ``A`` is zero and ``A^+`` returns ``rho_z = 0``, i.e.
    ``z = z_0``, a value the data never determined (thesis Listing B.2 does
    this). Check :func:`rank_and_condition` first; :func:`trilaterate_lls`
    does and refuses to present such an answer as a 3D fix.
    """
    a = as_array(A, "A", (None, None))
    bb = as_array(b, "b", (a.shape[0],))
    return np.asarray(np.linalg.pinv(a) @ bb, dtype=np.float64)


def duplicate_pairs(beacons: ArrayLike) -> tuple[tuple[int, int], ...]:
    """Index pairs ``(i, j)``, ``i < j``, of beacons at the same point (Table A.4)."""
    p = _beacons(beacons)
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    i, j = np.nonzero(np.triu(d <= DUPLICATE_TOLERANCE, k=1))
    return tuple((int(a), int(b)) for a, b in zip(i, j, strict=True))


@dataclass(frozen=True)
class TrilaterationResult:
    """One trilateration fix.

    Attributes
    ----------
    position:
        ``(3,)`` receiver position in the world frame, metres (z is the given
        height for a 2D solve).
    used:
        Indices of the beacons that entered the solve.
    reference:
        Reference beacon index, None for the centroid (``reference="mean"``).
    dims:
        3 for a full solve, 2 with a known height.
    rank, condition_number:
        Of the linear system's ``A`` (of the Jacobian at the solution for ML).
    duplicates:
        Pairs of used beacons at the same point.
    status:
        Always :attr:`Status.OK` (failures raise); kept for symmetry with the
        batched results.
    iterations:
        Maximum-likelihood iterations (0 for the linear solve).
    """

    position: FloatArray
    used: tuple[int, ...]
    reference: int | None
    dims: int
    rank: int
    condition_number: float
    duplicates: tuple[tuple[int, int], ...]
    status: Status = Status.OK
    iterations: int = 0


def _pick_reference(
    reference: Reference, used: list[int], ranges: FloatArray
) -> int | Literal["mean"]:
    if isinstance(reference, str):
        if reference == "first":
            return used[0]
        if reference == "nearest":
            # the eq 5.5 range decreases with RSSI: the nearest is the strongest
            return used[int(np.argmin(ranges[used]))]
        if reference == "mean":
            return "mean"
        raise InvalidArgumentError(
            "reference", f"must be 'first', 'nearest', 'mean' or an index, got {reference!r}"
        )
    j = as_int(reference, "reference")
    if j not in used:
        raise InvalidArgumentError("reference", f"beacon {j} is not among the usable beacons")
    return j


def _check_geometry(p: FloatArray, used: list[int], dims: int) -> tuple[tuple[int, int], ...]:
    need = dims + 1
    if len(used) < need:
        raise DegenerateGeometryError(
            "beacons",
            f"{len(used)} usable beacons; a {dims}D fix needs at least {need} "
            f"({need - 1} equations after linearizing)",
        )
    dups = tuple((used[i], used[j]) for i, j in duplicate_pairs(p[used]))
    distinct = len(used) - len({j for _, j in dups})
    if distinct < need:
        raise DegenerateGeometryError(
            "beacons",
            f"only {distinct} distinct beacon positions (duplicates {list(dups)}); "
            f"a {dims}D fix needs {need}",
        )
    return dups


def _rank_error(rank: int, dims: int, cond: float) -> DegenerateGeometryError:
    if dims == 3 and rank == 2:
        what = "coplanar: the height is unobservable; pass known_height for a 2D fix"
    elif dims == 3:
        what = "collinear"
    else:
        what = "collinear in the horizontal plane"
    return DegenerateGeometryError(
        "beacons", f"{what} (rank {rank} < {dims}, condition number {cond:.3g})"
    )


def trilaterate_lls(
    beacons: ArrayLike,
    ranges: ArrayLike,
    *,
    usable: ArrayLike | None = None,
    reference: Reference = "first",
    known_height: float | None = None,
    solver: Literal["normal", "pinv"] = "normal",
) -> TrilaterationResult:
    """Linear least-squares trilateration of one epoch (eqs 5.9-5.20).

    Parameters
    ----------
    beacons, ranges:
        ``(N, 3)`` beacon positions and ``(N,)`` positive ranges, metres.
    usable:
        ``(N,)`` boolean mask of the beacons to use (the RSSI cut-off,
        :func:`agvloc.reference.rssi.usable_transmitters`); all by default.
    reference:
        ``"first"`` usable beacon (Listing B.2), ``"nearest"`` (smallest
        range, i.e. strongest RSSI), ``"mean"`` (all references averaged, see
        :func:`linearize`) or a beacon index.
    known_height:
        Receiver world z; solves for x, y only (needed for coplanar beacons).
    solver:
        ``"normal"`` for eq 5.18, ``"pinv"`` for eq 5.19; the same answer once
        the rank has been checked.

    Raises
    ------
    DegenerateGeometryError
        Too few usable or distinct beacons, or collinear / coplanar geometry.
    """
    p = _beacons(beacons)
    r = _ranges(ranges, (p.shape[0],))
    mask = _mask(usable, (p.shape[0],))
    dims = _dims(known_height)
    used = [int(i) for i in np.flatnonzero(mask)]
    dups = _check_geometry(p, used, dims)
    ref = _pick_reference(reference, used, r)
    local_ref: int | Literal["mean"] = "mean" if ref == "mean" else used.index(int(ref))
    system = linearize(p[used], r[used], local_ref, known_height=known_height)
    rank, cond = rank_and_condition(system.A)
    if rank < dims:
        raise _rank_error(rank, dims, cond)
    if solver == "normal":
        rho = solve_normal_equations(system.A, system.b)  # eq 5.18
    elif solver == "pinv":
        rho = solve_pseudo_inverse(system.A, system.b)  # eq 5.19
    else:
        raise InvalidArgumentError("solver", f"must be 'normal' or 'pinv', got {solver!r}")
    position = system.origin.copy()
    position[:dims] += rho  # eq 5.20: P = rho + B_0
    if known_height is not None:
        position[2] = float(known_height)
    return TrilaterationResult(
        position=position,
        used=tuple(used),
        reference=None if ref == "mean" else int(ref),
        dims=dims,
        rank=rank,
        condition_number=cond,
        duplicates=dups,
    )


# --------------------------------------------------------------------------
# receiver to vehicle (eq 5.21)


def receiver_to_vehicle(p_receiver: ArrayLike, R_v_w: ArrayLike, t_r_v: ArrayLike) -> FloatArray:
    """Vehicle origin in the world from the receiver fix (eq 5.21, corrected).

    The receiver sits at ``t_r_v`` in the vehicle frame (REP-103: x forward,
    y left, z up), so ``p_r^w = R_v^w t_r_v + p_v^w`` and::

        p_v^w = p_r^w - R_v^w t_r_v

    The thesis prints ``V = P - T_r^v``, which is right only when the vehicle
    is aligned with the world. Batched: ``p_receiver (..., 3)``, ``R_v_w
    (..., 3, 3)`` (proper rotations), ``t_r_v (3,)`` or ``(..., 3)``.
    """
    p = as_array(p_receiver, "p_receiver", (..., 3))
    R = as_rotation(R_v_w, "R_v_w")
    t = as_array(t_r_v, "t_r_v", (..., 3))
    try:
        return np.asarray(p - np.einsum("...ij,...j->...i", R, t), dtype=np.float64)
    except ValueError:
        raise ShapeError(
            "R_v_w", f"batch shape {R.shape[:-2]} does not match p_receiver {p.shape[:-1]}"
        ) from None


# --------------------------------------------------------------------------
# Cramer-Rao bound


def crlb(
    beacons: ArrayLike,
    position: ArrayLike,
    exponent: float,
    sigma_db: float,
    *,
    known_height: bool = False,
) -> FloatArray:
    """Cramer-Rao lower bound on the position covariance (Patwari et al. 2003).

    For log-distance path loss with exponent ``n_p`` and per-link log-normal
    shadowing of ``sigma_db`` (one independent draw per link), the Fisher
    information of the position ``p`` is::

        F = b sum_i (p - B_i)(p - B_i)^T / d_i^4,   b = (10 n_p / (sigma_db ln 10))^2

    and any unbiased estimator has covariance ``>= F^-1``. With
    ``known_height`` the height is not estimated: the bound is the ``2 x 2``
    one on (x, y), still with the 3D distances ``d_i``.

    The thesis's Listing B.2 shares one draw across all links per epoch: a
    common-mode error this bound does not describe.

    Raises
    ------
    DegenerateGeometryError
        ``F`` singular (e.g. receiver and beacons on one line).
    InvalidArgumentError
        Non-positive exponent or sigma, ``position`` on a beacon.
    """
    known_height = as_bool(known_height, "known_height")
    p = _beacons(beacons)
    x = _bounded(as_array(position, "position", (3,)), "position")
    a = as_positive(exponent, "exponent")
    s = as_positive(sigma_db, "sigma_db")
    diff = x - p
    d2 = np.sum(diff**2, axis=1)
    if np.any(d2 <= DUPLICATE_TOLERANCE**2):
        raise InvalidArgumentError("position", "coincides with a beacon (infinite information)")
    k = 2 if known_height else 3
    g = diff[:, :k] / d2[:, None]
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported just below
        fisher = np.float64(10.0 * a / (s * math.log(10.0))) ** 2 * (g.T @ g)
    rank, cond = rank_and_condition(g)
    if rank < k:
        raise DegenerateGeometryError(
            "beacons", f"Fisher information is singular (rank {rank} < {k}, cond {cond:.3g})"
        )
    try:
        bound = np.asarray(np.linalg.inv(fisher), dtype=np.float64)
    except np.linalg.LinAlgError:
        bound = np.full((k, k), np.nan)
    # An extreme exponent or sigma (1e300, a subnormal) over- or underflows the information.
    finite_result(bound, "sigma_db", "the Cramer-Rao bound")
    return bound


def crlb_rmse(
    beacons: ArrayLike,
    position: ArrayLike,
    exponent: float,
    sigma_db: float,
    *,
    known_height: bool = False,
) -> float:
    """``sqrt(trace(CRLB))``: the smallest RMS position error, metres (see :func:`crlb`).

    Not from the thesis: Patwari et al. 2003, the bound trilateration is measured against.
    """
    known_height = as_bool(known_height, "known_height")
    return float(
        math.sqrt(np.trace(crlb(beacons, position, exponent, sigma_db, known_height=known_height)))
    )


# --------------------------------------------------------------------------
# batched solvers


@dataclass(frozen=True)
class BatchResult:
    """Fixes of E epochs solved in one call.

    Attributes
    ----------
    positions:
        ``(E, 3)`` world positions; NaN exactly where ``status`` is neither
        OK nor NOT_CONVERGED (the status says why).
    status:
        ``(E,)`` :class:`Status` codes (int8).
    used:
        ``(E, N)`` mask of the beacons each epoch used.
    reference:
        ``(E,)`` reference beacon index, -1 for the centroid.
    rank, condition_number:
        ``(E,)`` of ``A`` (LLS) or of the Jacobian at the solution (ML).
    dims:
        3, or 2 with a known height.
    iterations:
        ``(E,)`` maximum-likelihood iterations (zeros for LLS).
    """

    positions: FloatArray
    status: NDArray[np.int8]
    used: NDArray[np.bool_]
    reference: NDArray[np.intp]
    rank: NDArray[np.intp]
    condition_number: FloatArray
    dims: int
    iterations: NDArray[np.intp]

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Mask of the epochs with status OK."""
        return np.asarray(self.status == Status.OK)

    def status_names(self) -> list[str]:
        """The status of each epoch by name."""
        return [Status(int(s)).name for s in self.status]


def _batch_inputs(
    beacons: ArrayLike,
    ranges: ArrayLike,
    usable: ArrayLike | None,
    known_height: ArrayLike | None,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray | None]:
    p = _beacons(beacons)
    r = as_array(ranges, "ranges", (None, p.shape[0]), finite=False)
    mask = _mask(usable, r.shape)
    # only usable ranges must be valid: a missing reading may be NaN if it is masked out
    if not np.all(np.isfinite(r[mask])):
        raise NonFiniteError("ranges", "a usable range is NaN or infinite")
    if np.any((r <= 0) & mask):
        raise InvalidArgumentError("ranges", "every usable range must be positive (metres)")
    r = _bounded(np.where(mask, r, 1.0), "ranges")
    h = None
    if known_height is not None:
        h_arr = as_array(known_height, "known_height")
        if h_arr.shape not in ((), (r.shape[0],)):
            raise ShapeError(
                "known_height",
                f"expected a scalar or shape ({r.shape[0]},), got {h_arr.shape}",
            )
        h = _bounded(np.broadcast_to(h_arr, (r.shape[0],)).copy(), "known_height")
    return p, r, mask, h


def _rowsum(a: FloatArray) -> FloatArray:
    """Sum over the last axis of an (E, N) array (einsum is ~4x faster than sum here)."""
    return np.asarray(np.einsum("ij->i", a))


def _wdot(a: FloatArray, v: FloatArray) -> FloatArray:
    """``a @ v`` for (E, N) by (N,), without BLAS threads."""
    return np.asarray(np.einsum("ij,j->i", a, v))


def _wsum(*factors: FloatArray) -> FloatArray:
    """Row sums of the elementwise product of (E, N) arrays, without temporaries."""
    spec = ",".join(["ij"] * len(factors)) + "->i"
    return np.asarray(np.einsum(spec, *factors))


def _sym_eig_extremes(H: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Largest, middle and smallest eigenvalues of stacked symmetric PSD 2x2 / 3x3.

    Closed form (no per-matrix LAPACK call). The largest comes from the
    trigonometric solution (Smith 1961), which is accurate at the top; the
    smallest from ``det`` and the sum of the others, which keeps it accurate
    near zero (exactly zero for an exactly singular matrix).
    """
    k = H.shape[-1]
    if k == 2:
        a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]
        lmax = 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)
        det = a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            lmin = np.where(lmax > 0, det / lmax, 0.0)
        return lmax, lmax, np.maximum(lmin, 0.0)
    a00, a11, a22 = H[:, 0, 0], H[:, 1, 1], H[:, 2, 2]
    a01, a02, a12 = H[:, 0, 1], H[:, 0, 2], H[:, 1, 2]
    tr = a00 + a11 + a22
    q = tr / 3.0
    p1 = a01**2 + a02**2 + a12**2
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    det = (
        a00 * (a11 * a22 - a12 * a12)
        - a01 * (a01 * a22 - a12 * a02)
        + a02 * (a01 * a12 - a11 * a02)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
        b01, b02, b12 = a01 / p, a02 / p, a12 / p
        detb = (
            b00 * (b11 * b22 - b12 * b12)
            - b01 * (b01 * b22 - b12 * b02)
            + b02 * (b01 * b12 - b11 * b02)
        )
        phi = np.arccos(np.clip(0.5 * detb, -1.0, 1.0)) / 3.0
        lmax = np.where(p > 0, q + 2.0 * p * np.cos(phi), q)
        s = tr - lmax
        prod = np.where(lmax > 0, det / lmax, 0.0)
        lmid = 0.5 * (s + np.sqrt(np.maximum(s * s - 4.0 * prod, 0.0)))
        lmin = np.where(lmid > 0, prod / lmid, 0.0)
    return lmax, lmid, np.maximum(lmin, 0.0)


def _rank_cond_from_normal(H: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
    """Rank and condition number of ``A`` from ``A^T A`` (singular values squared)."""
    lmax, lmid, lmin = _sym_eig_extremes(H)
    tol = RANK_TOLERANCE**2 * lmax
    k = H.shape[-1]
    rank = (lmax > 0).astype(np.intp) + (lmin > tol).astype(np.intp)
    if k == 3:
        rank = rank + (lmid > tol).astype(np.intp)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(lmin > 0, np.sqrt(lmax / lmin), np.inf)
    return rank, cond


def _sym_solve(H: FloatArray, g: FloatArray) -> FloatArray:
    """Solve stacked symmetric 2x2 / 3x3 systems ``H x = g`` by the adjugate."""
    if H.shape[-1] == 2:
        a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]
        det = a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.stack(
                [(c * g[:, 0] - b * g[:, 1]) / det, (a * g[:, 1] - b * g[:, 0]) / det], axis=1
            )
    a00, a11, a22 = H[:, 0, 0], H[:, 1, 1], H[:, 2, 2]
    a01, a02, a12 = H[:, 0, 1], H[:, 0, 2], H[:, 1, 2]
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    g0, g1, g2 = g[:, 0], g[:, 1], g[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack(
            [
                (c00 * g0 + c01 * g1 + c02 * g2) / det,
                (c01 * g0 + c11 * g1 + c12 * g2) / det,
                (c02 * g0 + c12 * g1 + c22 * g2) / det,
            ],
            axis=1,
        )


def _count_status(
    p: FloatArray, w: NDArray[np.bool_], dims: int
) -> tuple[NDArray[np.int8], FloatArray]:
    """Per-epoch TOO_FEW / DUPLICATE status and the usable count."""
    m = _rowsum(w.astype(np.float64))
    status = np.zeros(w.shape[0], dtype=np.int8)
    dup_upper = np.zeros((p.shape[0], p.shape[0]))
    for i, j in duplicate_pairs(p):
        dup_upper[i, j] = 1.0
    if dup_upper.any():
        wf = w.astype(np.float64)
        twin_of_earlier = (np.einsum("en,nm->em", wf, dup_upper) > 0) & w
        distinct = m - twin_of_earlier.sum(axis=1)
        status[distinct < dims + 1] = Status.DUPLICATE_BEACONS
    status[m < dims + 1] = Status.TOO_FEW_BEACONS
    return status, m


def _reference_index(
    reference: Reference, r: FloatArray, w: NDArray[np.bool_], status: NDArray[np.int8]
) -> NDArray[np.intp]:
    n_epochs, n = r.shape
    if isinstance(reference, str):
        if reference == "first":
            return np.argmax(w, axis=1).astype(np.intp)
        if reference == "nearest":
            return np.argmin(np.where(w, r, np.inf), axis=1).astype(np.intp)
        if reference == "mean":
            return np.full(n_epochs, -1, dtype=np.intp)
        raise InvalidArgumentError(
            "reference", f"must be 'first', 'nearest', 'mean' or an index, got {reference!r}"
        )
    j = as_int(reference, "reference")
    if not 0 <= j < n:
        raise InvalidArgumentError("reference", f"index {j} is not a beacon (0..{n - 1})")
    status[(status == Status.OK) & ~w[:, j]] = Status.REFERENCE_NOT_USABLE
    return np.full(n_epochs, j, dtype=np.intp)


def trilaterate_lls_batch(
    beacons: ArrayLike,
    ranges: ArrayLike,
    usable: ArrayLike | None = None,
    *,
    reference: Reference = "first",
    known_height: ArrayLike | None = None,
    weights: ArrayLike | None = None,
) -> BatchResult:
    """Linear least-squares trilateration of E epochs at once (eqs 5.9-5.20).

    The same answer as :func:`trilaterate_lls` epoch by epoch, computed with
    no Python loop over epochs: the normal equations of every epoch are summed
    from per-beacon terms with matrix products, ``A^T A = sum_i w_i (B_i - o)
    (B_i - o)^T`` and ``A^T b = sum_i w_i (B_i - o) b_i`` (the row of the
    reference itself is zero), and the 2x2 / 3x3 systems are solved in closed
    form. Coordinates are centred on the layout's centroid first, which the
    linearization is equivariant to, to keep the sums well scaled.

    Parameters
    ----------
    beacons:
        ``(N, 3)`` beacon positions.
    ranges:
        ``(E, N)`` ranges; only usable ones must be finite and positive (a
        missing reading may be NaN when its ``usable`` entry is False).
    usable:
        ``(E, N)`` boolean mask (each epoch its own cut-off set); all if None.
    reference, known_height:
        As :func:`trilaterate_lls`; ``known_height`` scalar or ``(E,)``.
    weights:
        ``(E, N)`` non-negative row weights for a weighted least-squares
        solve (an extension: the thesis solves unweighted, Guvenc et al. 2007
        weight by the equations' variances); with ``reference="mean"`` the
        centroid is the weighted one. None is unweighted. Status, rank and
        condition number then refer to the weighted system.

    Epochs that cannot be solved get a :class:`Status` other than OK and NaN
    positions; the others are solved regardless.
    """
    p_world, r, w, h_world = _batch_inputs(beacons, ranges, usable, known_height)
    wts = None
    if weights is not None:
        wts = as_array(weights, "weights", r.shape, finite=False)
        if not np.all(np.isfinite(wts[w])) or np.any(wts[w] < 0):
            raise InvalidArgumentError("weights", "usable weights must be finite and >= 0")
        wts = np.where(w, wts, 0.0)
    return _lls_batch_core(p_world, r, w, h_world, reference, wts)


def _lls_batch_core(
    p_world: FloatArray,
    r: FloatArray,
    w: NDArray[np.bool_],
    h_world: FloatArray | None,
    reference: Reference,
    weights: FloatArray | None,
) -> BatchResult:
    """The batched LLS on validated input; ``weights`` (E, N) weight the rows (WLS)."""
    dims = _dims(h_world)
    n_epochs = r.shape[0]
    centre = p_world.mean(axis=0) if p_world.shape[0] else np.zeros(3)
    p = p_world - centre
    status, m = _count_status(p, w, dims)
    ref = _reference_index(reference, r, w, status)
    wf = w.astype(np.float64)
    if weights is not None:
        wf *= weights
        m = _rowsum(wf)
    d2 = np.where(w, r, 0.0)
    d2 *= d2

    # Work on per-axis (E,) and (E, N) arrays: numpy is slow on stacks with a
    # trailing axis of length 2 or 3, and a threaded BLAS on (E, N) @ (N, 3)
    # products is slow on a loaded machine.
    pc = [np.ascontiguousarray(p[:, c]) for c in range(3)]

    # origin o of each epoch's linearization and the constant kappa of
    # b_i = (|B_i - o|^2 - r_i^2 + kappa) / 2
    if isinstance(reference, str) and reference == "mean":
        with np.errstate(divide="ignore", invalid="ignore"):
            oc = [_wdot(wf, pc[c]) / m for c in range(3)]
        q2 = np.zeros_like(d2)  # |B_i - o|^2, summed axis by axis
        for c in range(3):
            dc = pc[c][None, :] - oc[c][:, None]
            dc *= dc
            q2 += dc
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = (_rowsum(wf * d2) - _wsum(wf, q2)) / m
    else:
        oc = [pc[c][ref] for c in range(3)]
        # |B_i - B_ref|^2 from the layout's own distance table (eq 5.12 squared)
        q2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)[ref]
        kappa = d2[np.arange(n_epochs), ref]
    beta = q2 - d2
    beta += kappa[:, None]
    beta *= 0.5
    if h_world is not None:
        # the known height moves the z term to the right-hand side
        h = h_world - centre[2]
        dz = pc[2][None, :] - oc[2][:, None]
        dz *= (h - oc[2])[:, None]
        beta -= dz

    # A^T b = sum_i w_i (B_i - o) b_i and A^T A = sum_i w_i (B_i - o)(B_i - o)^T
    wb = wf * beta
    sum_wb = _rowsum(wb)
    atb = np.empty((n_epochs, dims))
    ata = np.empty((n_epochs, dims, dims))
    s1 = [_wdot(wf, pc[c]) for c in range(dims)]
    for a_ in range(dims):
        atb[:, a_] = _wdot(wb, pc[a_]) - oc[a_] * sum_wb
        for b_ in range(a_, dims):
            s2 = _wdot(wf, pc[a_] * pc[b_])
            ata[:, a_, b_] = ata[:, b_, a_] = (
                s2 - oc[a_] * s1[b_] - s1[a_] * oc[b_] + m * oc[a_] * oc[b_]
            )
    rank, cond = _rank_cond_from_normal(ata)
    deficient = (status == Status.OK) & (rank < dims)
    if dims == 3:
        status[deficient & (rank == 2)] = Status.COPLANAR
        status[deficient & (rank < 2)] = Status.COLLINEAR
    else:
        status[deficient] = Status.COLLINEAR
    rho = _sym_solve(ata, atb)
    positions = np.full((n_epochs, 3), np.nan)
    good = status == Status.OK
    origin = np.stack(oc[:dims], axis=1)
    positions[good, :dims] = (origin + rho)[good] + centre[:dims]
    if h_world is not None:
        positions[good, 2] = h_world[good]
    return BatchResult(
        positions=positions,
        status=status,
        used=w.copy(),
        reference=ref,
        rank=rank,
        condition_number=cond,
        dims=dims,
        iterations=np.zeros(n_epochs, dtype=np.intp),
    )


@dataclass(frozen=True)
class _MLTerms:
    """Residuals and derivatives of the ML cost at the current points."""

    res: FloatArray  # (E, N) y - f(x)
    jac: list[FloatArray]  # k arrays (E, N): d f / d x_c
    gg_coef: FloatArray  # (E, N) Newton weight of g g^T
    iso: FloatArray  # (E, N) Newton weight of -I
    cost: FloatArray  # (E,) sum_i w_i res_i^2


def _ml_terms(
    x: FloatArray,
    p: FloatArray,
    y: FloatArray,
    wf: FloatArray,
    dz2: FloatArray | None,
    noise: NoiseModel,
) -> _MLTerms:
    """Residuals ``y - f(x)``, gradients of ``f`` and Newton weights, per epoch.

    ``log_normal``: ``y = ln r_i``, ``f = ln |x - B_i|`` (ML for log-normal
    shadowing: the RSSI residual divided by ``10 a / ln 10``), ``grad f = g =
    (x - B_i) / d^2`` and ``hess f = I / d^2 - 2 g g^T``.
    ``gaussian``: ``y = r_i``, ``f = |x - B_i|`` (ML for Gaussian range noise),
    ``g = (x - B_i) / d`` and ``hess f = (I - g g^T) / d``.
    The Newton Hessian ``sum w (g g^T - res hess f)`` is then
    ``sum w gg_coef g g^T - (sum w iso) I``.
    """
    k = x.shape[1]
    # in-place arithmetic: these (E, N) temporaries dominate the run time
    diffs = [x[:, c : c + 1] - p[None, :, c] for c in range(k)]
    d2 = diffs[0] * diffs[0]
    for c in range(1, k):
        d2 += diffs[c] * diffs[c]
    if dz2 is not None:
        d2 += dz2
    np.maximum(d2, 1e-300, out=d2)
    if noise == "log_normal":
        res = np.log(d2)
        res *= -0.5
        res += y
        scale = np.divide(1.0, d2, out=d2)
        gg_coef = 2.0 * res
        gg_coef += 1.0
        iso = res * scale
    else:
        scale = np.sqrt(d2, out=d2)
        np.divide(1.0, scale, out=scale)
        res = np.divide(-1.0, scale)
        res += y
        iso = res * scale
        gg_coef = iso + 1.0
    jac = []
    for dc in diffs:
        dc *= scale
        jac.append(dc)
    cost = _wsum(wf, res, res)
    return _MLTerms(res, jac, gg_coef, iso, cost)


def _ml_cost(
    x: FloatArray,
    p: FloatArray,
    y: FloatArray,
    wf: FloatArray,
    dz2: FloatArray | None,
    noise: NoiseModel,
) -> FloatArray:
    k = x.shape[1]
    d2 = x[:, 0:1] - p[None, :, 0]
    d2 *= d2
    for c in range(1, k):
        dc = x[:, c : c + 1] - p[None, :, c]
        dc *= dc
        d2 += dc
    if dz2 is not None:
        d2 += dz2
    np.maximum(d2, 1e-300, out=d2)
    if noise == "log_normal":
        res = np.log(d2, out=d2)
        res *= -0.5
    else:
        res = np.sqrt(d2, out=d2)
        res *= -1.0
    res += y
    return _wsum(wf, res, res)
    return _rowsum(wf * res * res)


def _gauss_newton_matrix(t: _MLTerms, wf: FloatArray) -> FloatArray:
    k = len(t.jac)
    H = np.empty((wf.shape[0], k, k))
    for a in range(k):
        for b in range(a, k):
            H[:, a, b] = H[:, b, a] = _wsum(wf, t.jac[a], t.jac[b])
    return H


def _positive_definite(H: FloatArray) -> NDArray[np.bool_]:
    """Sylvester's criterion on stacked 2x2 / 3x3 symmetric matrices."""
    m1 = H[:, 0, 0]
    m2 = H[:, 0, 0] * H[:, 1, 1] - H[:, 0, 1] ** 2
    pd = (m1 > 0) & (m2 > 0)
    if H.shape[-1] == 3:
        pd &= np.linalg.det(H) > 0
    return np.asarray(pd)


def ml_start_weights(ranges: ArrayLike, usable: ArrayLike | None = None) -> FloatArray:
    """Row weights ``r_i^-4`` (scaled to at most 1 per epoch) for the ML start.

    With multiplicative (log-normal) range noise the variance of ``r_i^2``,
    and so of the row ``b_i`` of eq 5.11, grows as ``r_i^4``; weighting by its
    inverse gives the weighted centroid LLS fix :func:`trilaterate_ml_batch`
    starts from. Unusable entries get weight 0.
    """
    r = as_array(ranges, "ranges", (None, None), finite=False)
    w = _mask(usable, r.shape)
    if np.any(w & ~(np.isfinite(r) & (r > 0))):
        raise InvalidArgumentError("ranges", "usable ranges must be finite and positive")
    rw = np.where(w, r, np.inf)
    # (r_min / r)^4 rather than r^-4 / r_min^-4: the same weights without overflowing
    # for tiny (subnormal) ranges.
    with np.errstate(invalid="ignore", divide="ignore"):
        rmin = np.min(rw, axis=1, keepdims=True)
        return np.where(np.isfinite(rmin), (rmin / rw) ** 4, 0.0)


def trilaterate_ml_batch(
    beacons: ArrayLike,
    ranges: ArrayLike,
    usable: ArrayLike | None = None,
    *,
    known_height: ArrayLike | None = None,
    noise: NoiseModel = "log_normal",
    initial: ArrayLike | None = None,
    max_iterations: int = 50,
    xtol: float = 1e-8,
) -> BatchResult:
    """Maximum-likelihood trilateration of E epochs (batched Levenberg-Marquardt).

    Minimises ``sum_i w_i (y_i - f_i(x))^2`` per epoch (see the noise models
    below), starting from :func:`trilaterate_lls_batch` with
    ``reference="mean"`` and the weights :func:`ml_start_weights` unless
    ``initial`` ``(E, 3)`` is given. Each
    iteration solves ``(J^T J + lambda diag(J^T J)) delta = J^T res`` in closed
    form for every epoch still running, with Newton's Hessian in place of
    ``J^T J`` wherever it is positive definite (quadratic convergence near the
    minimum even with large residuals); a step is kept if it does not raise
    the cost (then lambda /= 3, down to 1e-9; else lambda = max(10 lambda, 0.01), so a
    few rejections reach a useful damping). An epoch has converged when its
    proposed step is below ``xtol * (1 + |x|)``; epochs that have not after
    ``max_iterations`` keep their last accepted point with status
    NOT_CONVERGED.

    ``noise="log_normal"`` (default) is the ML estimator for the shadowing
    model of eq 5.4: RSSI error Gaussian in dB means ``ln r_i`` Gaussian, so
    the residual is ``ln r_i - ln |x - B_i|`` (the RSSI residual up to the
    constant factor ``10 a / ln 10``; minimising it is fitting the RSSI
    directly). ``noise="gaussian"`` fits the ranges themselves.

    The rank and condition number reported are those of the Jacobian at the
    solution (what the :func:`crlb` inverts).
    """
    if noise not in ("log_normal", "gaussian"):
        raise InvalidArgumentError("noise", f"must be 'log_normal' or 'gaussian', got {noise!r}")
    max_iterations = as_int(max_iterations, "max_iterations", minimum=1, maximum=MAX_SIZE)
    tol = as_positive(xtol, "xtol")
    p_world, r, w, h_world = _batch_inputs(beacons, ranges, usable, known_height)
    dims = _dims(h_world)
    n_epochs = r.shape[0]
    centre = p_world.mean(axis=0) if p_world.shape[0] else np.zeros(3)
    p = p_world - centre
    if initial is None:
        # weighted centroid LLS: with multiplicative range noise the variance of
        # r_i^2 grows as r_i^4, so weight the rows by r_i^-4 (a closer start)
        start = trilaterate_lls_batch(
            p_world, r, w, reference="mean", known_height=h_world, weights=ml_start_weights(r, w)
        )
        status = start.status.copy()
        ref = start.reference
        x0 = start.positions
    else:
        x0 = as_array(initial, "initial", (n_epochs, 3))
        status, _ = _count_status(p, w, dims)
        ref = np.full(n_epochs, -1, dtype=np.intp)
    x_all = x0[:, :dims] - centre[:dims]
    wf_all = w.astype(np.float64)
    y_all = np.log(np.where(w, r, 1.0)) if noise == "log_normal" else np.where(w, r, 0.0)
    dz2_all = None
    if h_world is not None:
        dz2_all = (h_world - centre[2])[:, None] - p[None, :, 2]
        dz2_all = dz2_all * dz2_all

    iterations = np.zeros(n_epochs, dtype=np.intp)
    active = np.flatnonzero(status == Status.OK)
    x = x_all[active].copy()
    wf, y = wf_all[active], y_all[active]
    dz2 = None if dz2_all is None else dz2_all[active]
    lam = np.full(active.size, 1e-3)
    diag = np.arange(dims)
    for it in range(1, int(max_iterations) + 1):
        if active.size == 0:
            break
        t = _ml_terms(x, p, y, wf, dz2, noise)
        g = np.stack([_wsum(wf, t.res, jc) for jc in t.jac], axis=1)
        # Newton's Hessian converges quadratically where it is positive
        # definite; elsewhere fall back to Gauss-Newton's J^T J.
        H = np.empty((active.size, dims, dims))
        wc = wf * t.gg_coef
        for a_ in range(dims):
            for b_ in range(a_, dims):
                H[:, a_, b_] = H[:, b_, a_] = _wsum(wc, t.jac[a_], t.jac[b_])
        H[:, diag, diag] -= _wsum(wf, t.iso)[:, None]
        npd = ~_positive_definite(H)
        if np.any(npd):
            sub = _MLTerms(
                t.res[npd], [jc[npd] for jc in t.jac], t.gg_coef[npd], t.iso[npd], t.cost[npd]
            )
            H[npd] = _gauss_newton_matrix(sub, wf[npd])
        H[:, diag, diag] *= 1.0 + lam[:, None]
        step = _sym_solve(H, g)
        step = np.where(np.isfinite(step), step, 0.0)
        x_new = x + step
        cost_new = _ml_cost(x_new, p, y, wf, dz2, noise)
        accept = cost_new <= t.cost
        x = np.where(accept[:, None], x_new, x)
        lam = np.where(accept, np.maximum(lam / 3.0, 1e-9), np.maximum(lam * 10.0, 1e-2))
        iterations[active] = it
        done = np.linalg.norm(step, axis=1) <= tol * (1.0 + np.linalg.norm(x, axis=1))
        if np.any(done):
            x_all[active[done]] = x[done]
            keep = ~done
            active, x, wf, y, lam = active[keep], x[keep], wf[keep], y[keep], lam[keep]
            dz2 = None if dz2 is None else dz2[keep]
    x_all[active] = x
    status[active] = Status.NOT_CONVERGED

    solved = (status == Status.OK) | (status == Status.NOT_CONVERGED)
    positions = np.full((n_epochs, 3), np.nan)
    positions[solved, :dims] = x_all[solved] + centre[:dims]
    if h_world is not None:
        positions[solved, 2] = h_world[solved]
    rank = np.zeros(n_epochs, dtype=np.intp)
    cond = np.full(n_epochs, np.inf)
    if np.any(solved):
        sel = np.flatnonzero(solved)
        t = _ml_terms(
            x_all[sel], p, y_all[sel], wf_all[sel], None if dz2_all is None else dz2_all[sel], noise
        )
        rank[sel], cond[sel] = _rank_cond_from_normal(_gauss_newton_matrix(t, wf_all[sel]))
    return BatchResult(
        positions=positions,
        status=status,
        used=w.copy(),
        reference=ref,
        rank=rank,
        condition_number=cond,
        dims=dims,
        iterations=iterations,
    )


def trilaterate_ml(
    beacons: ArrayLike,
    ranges: ArrayLike,
    *,
    usable: ArrayLike | None = None,
    known_height: float | None = None,
    noise: NoiseModel = "log_normal",
    initial: ArrayLike | None = None,
    max_iterations: int = 50,
) -> TrilaterationResult:
    """Maximum-likelihood fix of one epoch (see :func:`trilaterate_ml_batch`).

    Raises :class:`~agvloc.reference.errors.DegenerateGeometryError` where the batch
    would report a failed status, including NOT_CONVERGED.
    """
    p = _beacons(beacons)
    r = _ranges(ranges, (p.shape[0],))
    mask = _mask(usable, (p.shape[0],))
    dims = _dims(known_height)
    used = [int(i) for i in np.flatnonzero(mask)]
    dups = _check_geometry(p, used, dims)
    if initial is None:
        # raises for the geometry the linear start cannot solve (coplanar in 3D...)
        trilaterate_lls(p, r, usable=mask, reference="mean", known_height=known_height)
        x0 = None
    else:
        x0 = as_array(initial, "initial", (3,))[None, :]
    res = trilaterate_ml_batch(
        p,
        r[None, :],
        mask[None, :],
        known_height=known_height,
        noise=noise,
        initial=x0,
        max_iterations=max_iterations,
    )
    status = Status(int(res.status[0]))
    if status == Status.NOT_CONVERGED:
        raise DegenerateGeometryError(
            "ranges", f"maximum-likelihood iteration did not converge in {max_iterations} steps"
        )
    if int(res.rank[0]) < dims:
        raise _rank_error(int(res.rank[0]), dims, float(res.condition_number[0]))
    return TrilaterationResult(
        position=res.positions[0],
        used=tuple(used),
        reference=None,
        dims=dims,
        rank=int(res.rank[0]),
        condition_number=float(res.condition_number[0]),
        duplicates=dups,
        iterations=int(res.iterations[0]),
    )
