"""Vectors of the ``trilateration`` capability (thesis 5.2, eqs 5.9-5.21, and the CRLB).

Expected values are computed with :mod:`reference.trilateration` and checked
here against independent oracles: the true position for noise-free ranges
(exact recovery), ``scipy.linalg.lstsq`` on linear systems written out row by
row from eq 5.11, ``numpy.linalg.cond`` / ``matrix_rank``,
``scipy.optimize.least_squares`` for the maximum-likelihood fix,
``scipy.spatial.transform.Rotation`` for eq 5.21, and a finite-difference
Fisher information of the eq 5.4 RSSI model for the Cramer-Rao bound. The
thesis layouts are Tables A.1-A.4 (``fixtures.thesis``) with the stationary
vehicle of eq 8.3.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from conformance.vectors import ITERATIVE, ITERATIVE_MEANING, VectorFile
from fixtures import thesis
from reference import trilateration as tri

FLAGS = {
    "thesis_layout": "a transmitter layout of Tables A.1-A.4 (all beacons at z = 5 m)",
    "noise_free": "exact ranges: the fix must be the true position",
    "noisy": "ranges with multiplicative (log-normal) noise",
    "random": "random valid input (seeded)",
    "known_height": "2D solve with the receiver height given",
    "n_minus_2": "catches the text's n - 2 equation count (eq 5.15 has n - 1 rows)",
    "minimal": "exactly dims + 1 beacons: one equation fewer is rank deficient",
    "coplanar": "coplanar beacons in 3D: z is unobservable (eq 5.19's pseudo-inverse answers "
    "z = z_0)",
    "collinear": "collinear beacons",
    "too_few": "fewer usable beacons than dims + 1",
    "duplicate": "two beacons at one point (Table A.4's transmitters 0 and 7)",
    "reference_choice": "a reference other than the first beacon",
    "cutoff_mask": "a mask of usable beacons (the RSSI cut-off)",
    "mixed_status": "a batch mixing solvable and unsolvable epochs",
    "rotation": "a rotated vehicle (eq 5.21 must apply R_v_w)",
    "hand_worked": "a case worked out by hand in the comment",
    "invalid_shape": "argument of the wrong shape",
    "non_finite": "NaN or infinity in an argument",
    "non_positive": "a range, exponent or sigma <= 0",
    "not_a_rotation": "a rotation argument that is not orthonormal with det +1",
    "unknown_option": "an option value outside its enumeration",
    ITERATIVE: ITERATIVE_MEANING,
}

RNG_SEED = 52  # section 5.2
VEHICLE = np.array([-37.0, -80.0, 0.35])  # eq 8.3
AXES = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])


def _merge(base: dict[str, Any], extra: Any) -> dict[str, Any]:
    return {**base, **extra}


def _layouts() -> dict[str, np.ndarray]:
    return {k: np.asarray(v.positions) for k, v in thesis.transmitter_layouts().items()}


def _ranges(beacons: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(beacons - x, axis=-1)


def _close(got: np.ndarray, want: np.ndarray, atol: float, what: str) -> None:
    if not np.allclose(got, want, atol=atol, rtol=0.0):
        raise AssertionError(f"reference disagrees with the oracle on {what}: {got} vs {want}")


def _rows_eq_5_11(beacons: np.ndarray, r: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Eqs 5.11-5.15 written out row by row (independent of the reference's code)."""
    rows, rhs = [], []
    for i in range(len(beacons)):
        if i == j:
            continue
        rows.append([beacons[i][c] - beacons[j][c] for c in range(3)])
        d_ij2 = sum((beacons[i][c] - beacons[j][c]) ** 2 for c in range(3))
        rhs.append(0.5 * (r[j] ** 2 - r[i] ** 2 + d_ij2))
    return np.array(rows), np.array(rhs)


def _lls_args(
    beacons: np.ndarray,
    r: np.ndarray,
    *,
    usable: list[bool] | None = None,
    reference: object = "first",
    known_height: float | None = None,
    solver: str = "normal",
) -> dict:
    return {
        "beacons": beacons,
        "ranges": r,
        "usable": usable,
        "reference": reference,
        "known_height": known_height,
        "solver": solver,
    }


def _lls_result(res: tri.TrilaterationResult) -> dict:
    return {
        "position": res.position,
        "used": list(res.used),
        "reference": res.reference,
        "rank": res.rank,
        "condition_number": res.condition_number,
        "dims": res.dims,
    }


def _linearize(v: VectorFile, layouts: dict[str, np.ndarray]) -> None:
    g = v.group(
        "linearize",
        "A rho = b against a reference (n - 1 rows) or the centroid",
        "eq 5.11 written out row by row; A (P - origin) = b for the true P",
        atol=1e-9,
    )
    axes = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
    p = np.array([1.0, 2.0, 3.0])
    sys_ = tri.linearize(axes, _ranges(axes, p), 0)
    _close(sys_.A, 10 * np.eye(3), 1e-12, "hand-worked A")
    _close(sys_.b, np.array([10.0, 20.0, 30.0]), 1e-12, "hand-worked b")
    g.add(
        "beacons on the axes, P = (1, 2, 3): r0^2 = 14, r1^2 = 94, b_1 = (14 - 94 + 100)/2 = 10",
        {"beacons": axes, "ranges": _ranges(axes, p), "reference": 0, "known_height": None},
        flags=["hand_worked", "n_minus_2", "noise_free"],
        result={"A": sys_.A, "b": sys_.b, "origin": sys_.origin},
    )
    for name in ("stationary_4", "stationary_14"):
        b = layouts[name]
        r = _ranges(b, VEHICLE)
        for j in (0, 2):
            s = tri.linearize(b, r, j)
            A, rhs = _rows_eq_5_11(b, r, j)
            _close(s.A, A, 1e-12, "rows of A")
            _close(s.b, rhs, 1e-9, "b")
            _close(s.A @ (VEHICLE - s.origin), s.b, 1e-8, "A rho = b at the truth")
            g.add(
                f"{name} (Table {thesis.transmitter_layouts()[name].table}), reference {j}",
                {"beacons": b, "ranges": r, "reference": j, "known_height": None},
                flags=["thesis_layout", "n_minus_2", "noise_free"]
                + (["reference_choice"] if j else []),
                result={"A": s.A, "b": s.b, "origin": s.origin},
            )
        s = tri.linearize(b, r, "mean")
        _close(s.A @ (VEHICLE - s.origin), s.b, 1e-8, "centroid system at the truth")
        g.add(
            f"{name}, centroid ('mean')",
            {"beacons": b, "ranges": r, "reference": "mean", "known_height": None},
            flags=["thesis_layout", "reference_choice", "noise_free"],
            result={"A": s.A, "b": s.b, "origin": s.origin},
        )
        s = tri.linearize(b, r, 0, known_height=VEHICLE[2])
        _close(s.A @ (VEHICLE[:2] - s.origin[:2]), s.b, 1e-8, "2D system at the truth")
        g.add(
            f"{name}, reference 0, known height 0.35 m (2 columns)",
            {"beacons": b, "ranges": r, "reference": 0, "known_height": VEHICLE[2]},
            flags=["thesis_layout", "known_height", "noise_free"],
            result={"A": s.A, "b": s.b, "origin": s.origin},
        )
    for comment, args, flag, name in [
        ("reference index 4 of 4 beacons", {"reference": 4}, "unknown_option", "reference"),
        (
            "reference 'first' (linearize takes an index or 'mean')",
            {"reference": "first"},
            "unknown_option",
            "reference",
        ),
        ("3 ranges for 4 beacons", {"ranges": [10.0, 20.0, 30.0]}, "invalid_shape", "ranges"),
        ("NaN range", {"ranges": [10.0, math.nan, 30.0, 40.0]}, "non_finite", "ranges"),
        ("negative range", {"ranges": [10.0, -20.0, 30.0, 40.0]}, "non_positive", "ranges"),
    ]:
        base = {"beacons": axes, "ranges": _ranges(axes, p), "reference": 0, "known_height": None}
        g.reject(
            comment,
            _merge(base, args),
            flags=[flag],
            argument=name,
        )


def _lls(v: VectorFile, layouts: dict[str, np.ndarray], rng: np.random.Generator) -> None:
    g = v.group(
        "trilaterate_lls",
        "noise-free ranges: exact recovery",
        "the true position; numpy.linalg.cond and matrix_rank of A",
        atol=1e-6,
        rtol=1e-6,
    )
    for name in ("stationary_4", "stationary_8", "stationary_14", "moving"):
        b = layouts[name]
        x = VEHICLE if name != "moving" else np.array([-36.0, -70.0, 0.35])
        r = _ranges(b, x)
        for ref in ("first", "nearest", "mean"):
            res = tri.trilaterate_lls(b, r, reference=ref, known_height=x[2])
            _close(res.position, x, 1e-8, f"{name} exact")
            j = res.reference
            A = (b - (b[j] if j is not None else b.mean(axis=0)))[:, :2]
            if j is not None:
                A = np.delete(A, j, axis=0)
            if not math.isclose(res.condition_number, np.linalg.cond(A), rel_tol=1e-8):
                raise AssertionError("condition number")
            flags = ["thesis_layout", "noise_free", "known_height"]
            flags += ["reference_choice"] if ref != "first" else []
            flags += ["duplicate"] if name == "moving" else []
            g.add(
                f"{name}, reference {ref}, known height",
                _lls_args(b, r, reference=ref, known_height=x[2]),
                flags=flags,
                result=_lls_result(res),
            )
    for i, n in enumerate((4, 4, 6, 10)):
        b = rng.uniform(-50.0, 50.0, (n, 3))
        x = rng.uniform(-30.0, 30.0, 3)
        r = _ranges(b, x)
        for solver in ("normal", "pinv"):
            res = tri.trilaterate_lls(b, r, solver=solver)
            _close(res.position, x, 1e-7, "3D exact")
            if res.rank != np.linalg.matrix_rank(_rows_eq_5_11(b, r, 0)[0]):
                raise AssertionError("rank")
            g.add(
                f"random 3D layout #{i}, {n} beacons, solver {solver}",
                _lls_args(b, r, solver=solver),
                result=_lls_result(res),
                flags=["random", "noise_free"] + (["minimal", "n_minus_2"] if n == 4 else []),
            )

    g = v.group(
        "trilaterate_lls",
        "noisy ranges: the least-squares solution",
        "scipy.linalg.lstsq on eq 5.11 written out row by row",
        atol=1e-6,
        rtol=1e-6,
    )
    for name in ("stationary_8", "stationary_14"):
        b = layouts[name]
        r = _ranges(b, VEHICLE) * np.exp(rng.normal(0.0, 0.3, len(b)))
        refs: tuple[Any, ...] = ("first", 3)
        for ref in refs:
            res = tri.trilaterate_lls(b, r, reference=ref, known_height=VEHICLE[2])
            j = 0 if ref == "first" else 3
            A, rhs = _rows_eq_5_11(b, r, j)
            rhs = rhs - A[:, 2] * (VEHICLE[2] - b[j, 2])
            want = scipy.linalg.lstsq(A[:, :2], rhs)[0] + b[j, :2]
            _close(res.position[:2], want, 1e-8, "noisy 2D lstsq")
            g.add(
                f"{name}, 30% log-normal range noise, reference {ref}",
                _lls_args(b, r, reference=ref, known_height=VEHICLE[2]),
                flags=["thesis_layout", "noisy", "known_height", "n_minus_2"]
                + (["reference_choice"] if ref != "first" else []),
                result=_lls_result(res),
            )
    b = rng.uniform(-50.0, 50.0, (8, 3))
    r = _ranges(b, rng.uniform(-30, 30, 3)) * np.exp(rng.normal(0.0, 0.1, 8))
    usable = [True, False, True, True, True, False, True, True]
    res = tri.trilaterate_lls(b, r, usable=np.array(usable), reference="first")
    idx = [i for i, u in enumerate(usable) if u]
    A, rhs = _rows_eq_5_11(b[idx], r[idx], 0)
    _close(res.position, scipy.linalg.lstsq(A, rhs)[0] + b[idx[0]], 1e-8, "masked 3D")
    if res.used != tuple(idx):
        raise AssertionError("used")
    g.add(
        "random 3D layout, 10% noise, beacons 1 and 5 not usable",
        _lls_args(b, r, usable=usable),
        flags=["random", "noisy", "cutoff_mask", "n_minus_2"],
        result=_lls_result(res),
    )

    g = v.group(
        "trilaterate_lls",
        "coplanar beacons in 3D are degenerate, never z = z_0",
        "numpy.linalg.matrix_rank(A) = 2 for every Appendix A layout",
        equation="5.19",
        atol=0.0,
    )
    for name in ("stationary_4", "stationary_8", "stationary_14", "moving"):
        b = layouts[name]
        if np.linalg.matrix_rank(_rows_eq_5_11(b, _ranges(b, VEHICLE), 0)[0]) != 2:
            raise AssertionError("thesis layouts are coplanar")
        for solver in ("pinv", "normal"):
            g.reject(
                f"{name} without a known height, solver {solver}",
                _lls_args(b, _ranges(b, VEHICLE), solver=solver),
                flags=["thesis_layout", "coplanar", "noise_free"],
                argument="beacons", kind="degenerate_geometry",
            )

    g = v.group(
        "trilaterate_lls", "degenerate geometry and invalid input", "hand-worked geometry", atol=0.0
    )
    flat = layouts["stationary_4"]
    moving = layouts["moving"]
    line = np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2], [5, 5, 5], [7, 7, 7]])
    flat_line = np.array([[0.0, 0, 5], [10, 5, 5], [20, 10, 5], [30, 15, 5]])
    three = [True, True, True, False]
    a4_dup = [i in (0, 1, 7) for i in range(14)]
    for comment, args, flag in [
        (
            "3 usable beacons for a 3D fix",
            _lls_args(AXES, _ranges(AXES, np.ones(3)), usable=three),
            "too_few",
        ),
        (
            "2 beacons with a known height",
            _lls_args(flat[:2], _ranges(flat[:2], VEHICLE), known_height=0.35),
            "too_few",
        ),
        (
            "beacons on a line in 3D",
            _lls_args(line, _ranges(line, np.array([3.0, -1, 0]))),
            "collinear",
        ),
        (
            "beacons on a line in the plane, known height",
            _lls_args(flat_line, _ranges(flat_line, VEHICLE), known_height=0.35),
            "collinear",
        ),
        (
            "Table A.4: usable 0, 1 and 7 are two distinct points",
            _lls_args(moving, _ranges(moving, VEHICLE), usable=a4_dup, known_height=0.35),
            "duplicate",
        ),
    ]:
        g.reject(
            comment,
            args,
            flags=[flag, "thesis_layout"] if "Table" in comment else [flag],
            argument="beacons", kind="degenerate_geometry",
        )
    b8 = layouts["stationary_8"]
    r8 = _ranges(b8, VEHICLE)
    bad: list[tuple[str, dict[str, Any], str, str]] = [
        ("7 ranges for 8 beacons", {"ranges": r8[:7]}, "invalid_shape", "ranges"),
        ("beacons (8, 2)", {"beacons": b8[:, :2]}, "invalid_shape", "beacons"),
        ("NaN range", {"ranges": np.where(np.arange(8) == 3, np.nan, r8)}, "non_finite", "ranges"),
        (
            "infinite beacon coordinate",
            {"beacons": np.where(np.arange(24).reshape(8, 3) == 4, np.inf, b8)},
            "non_finite",
            "beacons",
        ),
        ("negative range", {"ranges": -r8}, "non_positive", "ranges"),
        ("usable of length 5", {"usable": [True] * 5}, "invalid_shape", "usable"),
        ("reference 'farthest'", {"reference": "farthest"}, "unknown_option", "reference"),
        (
            "integer reference not usable",
            {"reference": 2, "usable": [True, True, False] + [True] * 5},
            "unknown_option",
            "reference",
        ),
        ("solver 'qr'", {"solver": "qr"}, "unknown_option", "solver"),
        ("NaN known height", {"known_height": math.nan}, "non_finite", "known_height"),
    ]
    for comment, args, flag, name in bad:
        base = _lls_args(b8, r8, known_height=0.35)
        g.reject(
            comment,
            _merge(base, args),
            flags=[flag],
            argument=name,
        )


def _batch_result(res: tri.BatchResult) -> dict:
    """Wire form: status codes per epoch, positions of the ok epochs only (no NaN)."""
    return {"status": res.status.astype(int), "rank": res.rank,
            "positions": res.positions[res.ok]}


def _batch(v: VectorFile, layouts: dict[str, np.ndarray], rng: np.random.Generator) -> None:
    g = v.group(
        "trilaterate_lls_batch",
        "E epochs, each with its own usable set",
        "trilaterate_lls epoch by epoch (eqs 5.9-5.20) and the true position",
        atol=1e-6,
        rtol=1e-6,
    )
    b = layouts["stationary_14"]
    epochs = 12
    x = np.column_stack(
        [rng.uniform(-55, -25, epochs), rng.uniform(-100, -60, epochs), np.full(epochs, 0.35)]
    )
    r = _ranges(b[None], x[:, None, :])
    usable = rng.random((epochs, 14)) < 0.5
    usable[3, :] = False
    usable[3, :2] = True  # two beacons
    usable[7, :] = False
    usable[7, [0, 6, 10]] = True  # (-45,-90), (-37,-70), (-37,-110): not collinear
    for ref in ("first", "mean", 0):
        res = tri.trilaterate_lls_batch(b, r, usable, reference=ref, known_height=0.35)
        ok = res.status == tri.Status.OK
        _close(res.positions[ok], x[ok], 1e-7, "batch exact")
        for e in range(epochs):
            try:
                one = tri.trilaterate_lls(
                    b,
                    r[e],
                    usable=usable[e],
                    reference=ref,
                    known_height=0.35,
                )
                _close(res.positions[e], one.position, 1e-9, "batch vs single")
            except (tri.DegenerateGeometryError, tri.InvalidArgumentError):
                if ok[e]:
                    raise AssertionError("batch solved an epoch the single solve refused") from None
        if ok.all() or not ok.any():
            raise AssertionError("the batch must mix statuses")
        g.add(
            f"Table A.3, 12 epochs, random usable sets, reference {ref!r}",
            {"beacons": b, "ranges": r, "usable": usable, "reference": ref, "known_height": 0.35},
            flags=["thesis_layout", "noise_free", "cutoff_mask", "mixed_status", "known_height"]
            + (["reference_choice"] if ref != "first" else []),
            result=_batch_result(res),
        )
    b4 = layouts["moving"]
    r4 = np.tile(_ranges(b4, VEHICLE), (3, 1))
    u4 = np.ones((3, 14), dtype=bool)
    u4[1] = [i in (0, 1, 7) for i in range(14)]
    res = tri.trilaterate_lls_batch(b4, r4, u4, reference="first", known_height=None)
    if res.status_names() != ["COPLANAR", "TOO_FEW_BEACONS", "COPLANAR"]:
        raise AssertionError(res.status_names())
    g.add(
        "Table A.4 in 3D: coplanar, too few, coplanar",
        {"beacons": b4, "ranges": r4, "usable": u4, "reference": "first", "known_height": None},
        flags=["thesis_layout", "coplanar", "too_few", "mixed_status"],
        result=_batch_result(res),
    )
    res = tri.trilaterate_lls_batch(b4, r4, u4, reference="first", known_height=0.35)
    g.add(
        "Table A.4 with a known height: ok, duplicate_beacons, ok",
        {"beacons": b4, "ranges": r4, "usable": u4, "reference": "first", "known_height": 0.35},
        flags=["thesis_layout", "duplicate", "mixed_status", "known_height"],
        result=_batch_result(res),
    )
    g.reject(
        "usable of shape (2, 14) for 3 epochs",
        {"beacons": b4, "ranges": r4, "usable": u4[:2], "reference": "first", "known_height": 0.35},
        flags=["invalid_shape"],
        argument="usable",
    )
    g.reject(
        "ranges of shape (3, 13) for 14 beacons",
        {
            "beacons": b4,
            "ranges": r4[:, :13],
            "usable": None,
            "reference": "first",
            "known_height": 0.35,
        },
        flags=["invalid_shape"],
        argument="ranges",
    )


def _scipy_ml(
    b: np.ndarray, r: np.ndarray, x0: np.ndarray, h: float | None, noise: str
) -> np.ndarray:
    k = 2 if h is not None else 3

    def residual(q: np.ndarray) -> np.ndarray:
        p = np.append(q, h) if h is not None else q
        d = np.linalg.norm(b - p, axis=1)
        return np.log(r) - np.log(d) if noise == "log_normal" else r - d

    sol = least_squares(residual, x0[:k], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return np.append(sol.x, h) if h is not None else np.asarray(sol.x)


def _ml(v: VectorFile, layouts: dict[str, np.ndarray], rng: np.random.Generator) -> None:
    g = v.group(
        "trilaterate_ml",
        "maximum-likelihood fix near the linear one",
        "scipy.optimize.least_squares (method 'lm', tolerances 1e-15) from the LLS "
        "fix and from the truth, agreeing",
        atol=1e-5,
    )
    cases: list[tuple[str, np.ndarray, np.ndarray, float | None, list[str]]] = []
    for name in ("stationary_8", "stationary_14"):
        b = layouts[name]
        r = _ranges(b, VEHICLE) * np.exp(rng.normal(0.0, 0.1, len(b)))
        cases.append(
            (f"{name}, 10% noise, known height", b, r, 0.35, ["thesis_layout", "known_height"])
        )
    b3 = rng.uniform(-40.0, 40.0, (8, 3))
    b3[:, 2] = rng.uniform(0.0, 30.0, 8)
    r3 = _ranges(b3, np.array([3.0, -4.0, 10.0])) * np.exp(rng.normal(0.0, 0.05, 8))
    cases.append(("random 3D layout, 5% noise", b3, r3, None, ["random"]))
    for comment, b, r, h, flags in cases:
        for noise in ("log_normal", "gaussian"):
            res = tri.trilaterate_ml(b, r, known_height=h, noise=noise)
            lls = tri.trilaterate_lls(b, r, reference="mean", known_height=h).position
            truth = VEHICLE if h is not None else np.array([3.0, -4.0, 10.0])
            for start in (lls, truth):
                _close(res.position, _scipy_ml(b, r, start, h, noise), 1e-6, "ML vs scipy")
            g.add(
                f"{comment}, noise {noise}",
                {"beacons": b, "ranges": r, "usable": None, "known_height": h, "noise": noise},
                flags=[*flags, "noisy", ITERATIVE],
                result={"position": res.position},
            )
    b = layouts["stationary_4"]
    g.reject(
        "Table A.1 in 3D: coplanar",
        {
            "beacons": b,
            "ranges": _ranges(b, VEHICLE),
            "usable": None,
            "known_height": None,
            "noise": "log_normal",
        },
        flags=["thesis_layout", "coplanar"],
        argument="beacons", kind="degenerate_geometry",
    )
    g.reject(
        "noise model 'cauchy'",
        {
            "beacons": b,
            "ranges": _ranges(b, VEHICLE),
            "usable": None,
            "known_height": 0.35,
            "noise": "cauchy",
        },
        flags=["unknown_option"],
        argument="noise",
    )


def _vehicle(v: VectorFile, rng: np.random.Generator) -> None:
    g = v.group("receiver_to_vehicle", "p_v = p_r - R_v_w t_r_v", "scipy Rotation.apply", atol=1e-9)
    poses = [
        (
            "yaw 1.57 (eq 8.3), receiver 1 m ahead and 2 m up",
            Rotation.from_euler("z", 1.57),
            np.array([1.0, 0.0, 2.0]),
            ["rotation"],
        ),
        ("identity", Rotation.identity(), np.array([0.5, -0.3, 2.8]), []),
        (
            "yaw -2.5, roll 0.1",
            Rotation.from_euler("xyz", [0.1, 0.0, -2.5]),
            np.array([-1.2, 0.4, 3.0]),
            ["rotation"],
        ),
    ]
    for i in range(2):
        poses.append(
            (
                f"random #{i}",
                Rotation.random(random_state=rng),
                rng.uniform(-3, 3, 3),
                ["rotation", "random"],
            )
        )
    for comment, rot, t, flags in poses:
        p_r = rng.uniform(-100, 100, 3)
        got = tri.receiver_to_vehicle(p_r, rot.as_matrix(), t)
        _close(got, p_r - rot.apply(t), 1e-12, comment)
        g.add(
            comment,
            {"p_receiver": p_r, "R_v_w": rot.as_matrix(), "t_r_v": t},
            flags=flags,
            result={"p_vehicle": got},
        )
    base = {"p_receiver": [1.0, 2.0, 3.0], "R_v_w": np.eye(3), "t_r_v": [0.0, 0.0, 2.0]}
    for comment, args, flag, name in [
        ("a reflection", {"R_v_w": np.diag([1.0, 1.0, -1.0])}, "not_a_rotation", "R_v_w"),
        ("R_v_w 2 x 3", {"R_v_w": np.eye(3)[:2]}, "invalid_shape", "R_v_w"),
        ("t_r_v of length 2", {"t_r_v": [0.0, 1.0]}, "invalid_shape", "t_r_v"),
        ("NaN receiver", {"p_receiver": [math.nan, 0.0, 0.0]}, "non_finite", "p_receiver"),
    ]:
        g.reject(
            comment,
            _merge(base, args),
            flags=[flag],
            argument=name,
        )


def _fd_fisher(b: np.ndarray, p: np.ndarray, a: float, sigma: float, k: int) -> np.ndarray:
    """Fisher information of eq 5.4's RSSI (any radio: the constant cancels), by differences."""

    def rssi(q: np.ndarray) -> np.ndarray:
        x = p.copy()
        x[:k] = q
        return np.array([-10.0 * a * math.log10(math.dist(x, bi)) for bi in b])

    h = 1e-5
    J = np.column_stack([(rssi(p[:k] + h * e) - rssi(p[:k] - h * e)) / (2 * h) for e in np.eye(k)])
    return J.T @ J / sigma**2


def _crlb(v: VectorFile, layouts: dict[str, np.ndarray]) -> None:
    g = v.group(
        "crlb",
        "F^-1 with F = b sum (p - B_i)(p - B_i)^T / d_i^4",
        "inverse of a finite-difference Fisher information of the eq 5.4 RSSI",
        atol=0.0,
        rtol=1e-6,
    )
    d, n, s = 20.0, 3.0, 6.0
    ortho = np.array([[d, 0, 0], [0, d, 0], [0, 0, d]])
    got = tri.crlb(ortho, np.zeros(3), n, s)
    _close(got, (d * math.log(10) / 10 * s / n) ** 2 * np.eye(3), 1e-12, "orthogonal")
    g.add(
        "three beacons 20 m along the axes: (d ln10/10 sigma/n)^2 I = 4.2414 m^2 I",
        {
            "beacons": ortho,
            "position": [0.0, 0.0, 0.0],
            "exponent": n,
            "sigma_db": s,
            "known_height": False,
        },
        flags=["hand_worked"],
        result={"covariance": got},
    )
    for name in ("stationary_4", "stationary_8", "stationary_14"):
        b = layouts[name]
        for a in (2.0, 4.0, 6.0):
            for kh in (True, False):
                k = 2 if kh else 3
                got = tri.crlb(b, VEHICLE, a, 6.0, known_height=kh)
                want = np.linalg.inv(_fd_fisher(b, VEHICLE, a, 6.0, k))
                if not np.allclose(got, want, rtol=1e-6, atol=0):
                    raise AssertionError("crlb vs finite differences")
                g.add(
                    f"{name}, a = {a:g}, sigma 6 dB, known height {kh}",
                    {
                        "beacons": b,
                        "position": VEHICLE,
                        "exponent": a,
                        "sigma_db": 6.0,
                        "known_height": kh,
                    },
                    flags=["thesis_layout"] + (["known_height"] if kh else []),
                    result={"covariance": got},
                )
    line = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0]])
    g.reject(
        "receiver on the line of the beacons",
        {
            "beacons": line,
            "position": [30.0, 0, 0],
            "exponent": 3.0,
            "sigma_db": 6.0,
            "known_height": False,
        },
        flags=["collinear"],
        argument="beacons", kind="degenerate_geometry",
    )
    for comment, args, flag, name in [
        ("position on a beacon", {"position": [20.0, 0.0, 0.0]}, "non_positive", "position"),
        ("zero exponent", {"exponent": 0.0}, "non_positive", "exponent"),
        ("zero sigma", {"sigma_db": 0.0}, "non_positive", "sigma_db"),
        ("position of length 2", {"position": [1.0, 2.0]}, "invalid_shape", "position"),
    ]:
        base = {
            "beacons": ortho,
            "position": [1.0, 2.0, 3.0],
            "exponent": 3.0,
            "sigma_db": 6.0,
            "known_height": False,
        }
        g.reject(
            comment,
            _merge(base, args),
            flags=[flag],
            argument=name,
        )


def generate() -> VectorFile:
    v = VectorFile(
        family="trilateration",
        capability="trilateration",
        flags=FLAGS,
        header=[
            "Trilateration of thesis section 5.2: linearization (5.9-5.15), normal equations "
            "(5.18), pseudo-inverse (5.19), offset back (5.20), receiver to vehicle (5.21), "
            "maximum likelihood, and the Cramer-Rao bound (Patwari et al. 2003).",
            "Thesis layouts: Tables A.1-A.4 (every beacon at z = 5 m); vehicle of eq 8.3 at "
            "(-37, -80, 0.35).",
            "Units: metres. A is rank deficient when s_min < 1e-6 s_max.",
        ],
    )
    rng = np.random.default_rng(RNG_SEED)
    layouts = _layouts()
    _linearize(v, layouts)
    _lls(v, layouts, rng)
    _batch(v, layouts, rng)
    _ml(v, layouts, rng)
    _vehicle(v, rng)
    _crlb(v, layouts)
    return v
