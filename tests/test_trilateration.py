"""Tests of agvloc.reference.trilateration (thesis 5.2, eqs 5.9-5.21).

Independent checks: scipy.linalg.lstsq on the same linear system,
scipy.optimize.least_squares for the maximum-likelihood fix, a hand-worked
linearization, scipy's Rotation for eq 5.21, a finite-difference Fisher
information of the RSSI model for the Cramer-Rao bound, and a seeded Monte
Carlo showing the ML estimator reaches that bound where the geometry is good.
The thesis layouts come from ``agvloc.fixtures.thesis`` (Tables A.1-A.4).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from agvloc.fixtures.thesis import transmitter_layouts
from agvloc.reference.errors import (
    DegenerateGeometryError,
    InvalidArgumentError,
    NonFiniteError,
    NotARotationError,
    ShapeError,
)
from agvloc.reference.rssi import draw_shadowing, received_power_dbm, thesis_radio
from agvloc.reference.trilateration import (
    RANK_TOLERANCE,
    Status,
    crlb,
    crlb_rmse,
    duplicate_pairs,
    linearize,
    rank_and_condition,
    receiver_to_vehicle,
    solve_normal_equations,
    solve_pseudo_inverse,
    trilaterate_lls,
    trilaterate_lls_batch,
    trilaterate_ml,
    trilaterate_ml_batch,
)

LAYOUTS = transmitter_layouts()
STATIONARY = ["stationary_4", "stationary_8", "stationary_14"]
VEHICLE = np.array([-37.0, -80.0, 0.35])  # eq 8.3


def ranges_to(beacons: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(beacons - x, axis=-1)


def random_layout(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-50.0, 50.0, size=(n, 3))


seeds = st.integers(0, 2**32 - 1)


# --------------------------------------------------------------------------
# the linear system


def test_linearize_hand_worked() -> None:
    # beacons on the axes, P = (1, 2, 3): r0^2 = 14, r1^2 = 81 + 4 + 9 = 94,
    # b_1 = (14 - 94 + 100) / 2 = 10, so row 1 reads 10 (x - 0) = 10 -> x = 1
    beacons = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
    p = np.array([1.0, 2.0, 3.0])
    sys = linearize(beacons, ranges_to(beacons, p), 0)
    np.testing.assert_allclose(sys.A, 10 * np.eye(3))
    np.testing.assert_allclose(sys.b, [10.0, 20.0, 30.0])
    assert sys.rows == (1, 2, 3)
    assert sys.reference == 0


@pytest.mark.parametrize("n", [4, 5, 8, 14])
def test_n_beacons_give_n_minus_1_equations(n: int) -> None:
    beacons = random_layout(np.random.default_rng(n), n)
    sys = linearize(beacons, np.full(n, 30.0), 2)
    assert sys.A.shape == (n - 1, 3)
    assert sys.b.shape == (n - 1,)
    assert 2 not in sys.rows
    assert linearize(beacons, np.full(n, 30.0), "mean").A.shape == (n, 3)


@given(seed=seeds)
@settings(max_examples=30, deadline=None)
def test_mean_reference_is_all_references_averaged(seed: int) -> None:
    rng = np.random.default_rng(seed)
    beacons = random_layout(rng, 6)
    r = rng.uniform(5, 80, 6)
    x = rng.normal(size=3) * 20
    mean_sys = linearize(beacons, r, "mean")
    # residual of the centroid equation at any x = average over j of the
    # residuals of the reference-j equations (each extended by a zero row for i = j)
    lhs = mean_sys.A @ (x - mean_sys.origin) - mean_sys.b
    per_ref = []
    for j in range(6):
        s = linearize(beacons, r, j)
        res = np.zeros(6)
        res[list(s.rows)] = s.A @ (x - s.origin) - s.b
        per_ref.append(res)
    np.testing.assert_allclose(lhs, np.mean(per_ref, axis=0), atol=1e-8)


@given(seed=seeds)
@settings(max_examples=30, deadline=None)
def test_solvers_match_scipy_lstsq(seed: int) -> None:
    rng = np.random.default_rng(seed)
    beacons = random_layout(rng, 7)
    r = ranges_to(beacons, rng.uniform(-30, 30, 3)) + rng.normal(0, 1.0, 7)
    r = np.abs(r) + 0.1
    sys = linearize(beacons, r, 0)
    expected = scipy.linalg.lstsq(sys.A, sys.b)[0]
    np.testing.assert_allclose(solve_normal_equations(sys.A, sys.b), expected, atol=1e-7)
    np.testing.assert_allclose(solve_pseudo_inverse(sys.A, sys.b), expected, atol=1e-7)


def test_rank_and_condition_match_numpy() -> None:
    a = np.random.default_rng(0).normal(size=(6, 3))
    rank, cond = rank_and_condition(a)
    assert rank == np.linalg.matrix_rank(a)
    assert cond == pytest.approx(np.linalg.cond(a))


# --------------------------------------------------------------------------
# exact recovery and the properties of the conformance issue


@given(
    seed=seeds,
    n=st.integers(4, 14),
    reference=st.sampled_from(["first", "nearest", "mean"]),
    solver=st.sampled_from(["normal", "pinv"]),
)
@settings(max_examples=60, deadline=None)
def test_exact_recovery_3d(seed: int, n: int, reference: str, solver: str) -> None:
    rng = np.random.default_rng(seed)
    beacons = random_layout(rng, n)
    x = rng.uniform(-40, 40, 3)
    res = trilaterate_lls(
        beacons,
        ranges_to(beacons, x),
        reference=reference,  # type: ignore[arg-type]
        solver=solver,  # type: ignore[arg-type]
    )
    np.testing.assert_allclose(res.position, x, atol=1e-6)
    assert res.rank == 3
    assert res.dims == 3
    assert res.used == tuple(range(n))


@pytest.mark.parametrize("name", [*STATIONARY, "moving"])
@pytest.mark.parametrize("reference", ["first", "nearest", "mean", 3])
def test_exact_recovery_thesis_layouts_with_known_height(name: str, reference: object) -> None:
    beacons = np.asarray(LAYOUTS[name].positions)
    res = trilaterate_lls(
        beacons,
        ranges_to(beacons, VEHICLE),
        known_height=VEHICLE[2],
        reference=reference,  # type: ignore[arg-type]
    )
    np.testing.assert_allclose(res.position, VEHICLE, atol=1e-9)
    assert res.dims == 2
    assert res.rank == 2


@given(seed=seeds, n=st.integers(5, 12))
@settings(max_examples=40, deadline=None)
def test_invariant_to_order_of_non_reference_beacons(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    beacons = random_layout(rng, n)
    r = ranges_to(beacons, rng.uniform(-30, 30, 3)) * np.exp(rng.normal(0, 0.1, n))
    base = trilaterate_lls(beacons, r, reference="first")
    perm = np.concatenate([[0], 1 + rng.permutation(n - 1)])
    moved = trilaterate_lls(beacons[perm], r[perm], reference="first")
    np.testing.assert_allclose(moved.position, base.position, atol=1e-8)
    # the centroid linearization does not depend on any order
    full = rng.permutation(n)
    np.testing.assert_allclose(
        trilaterate_lls(beacons[full], r[full], reference="mean").position,
        trilaterate_lls(beacons, r, reference="mean").position,
        atol=1e-8,
    )


@given(seed=seeds, reference=st.sampled_from(["first", "nearest", "mean"]))
@settings(max_examples=40, deadline=None)
def test_equivariant_under_rigid_motion_of_the_layout(seed: int, reference: str) -> None:
    rng = np.random.default_rng(seed)
    beacons = random_layout(rng, 9)
    r = ranges_to(beacons, rng.uniform(-30, 30, 3)) * np.exp(rng.normal(0, 0.1, 9))
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-1000, 1000, 3)
    base = trilaterate_lls(beacons, r, reference=reference)  # type: ignore[arg-type]
    moved = trilaterate_lls(beacons @ R.T + t, r, reference=reference)  # type: ignore[arg-type]
    np.testing.assert_allclose(moved.position, R @ base.position + t, atol=1e-6)


@given(seed=seeds, yaw=st.floats(-np.pi, np.pi))
@settings(max_examples=30, deadline=None)
def test_2d_equivariant_under_yaw_and_translation(seed: int, yaw: float) -> None:
    rng = np.random.default_rng(seed)
    beacons = np.asarray(LAYOUTS["stationary_8"].positions)
    r = ranges_to(beacons, VEHICLE) * np.exp(rng.normal(0, 0.2, 8))
    R = Rotation.from_euler("z", yaw).as_matrix()
    t = np.array([rng.uniform(-500, 500), rng.uniform(-500, 500), 2.0])
    base = trilaterate_lls(beacons, r, known_height=0.35)
    moved = trilaterate_lls(beacons @ R.T + t, r, known_height=2.35)
    np.testing.assert_allclose(moved.position, R @ base.position + t, atol=1e-7)


# --------------------------------------------------------------------------
# degenerate geometry


@pytest.mark.parametrize("name", [*STATIONARY, "moving"])
def test_thesis_layouts_are_coplanar_in_3d(name: str) -> None:
    beacons = np.asarray(LAYOUTS[name].positions)
    r = ranges_to(beacons, VEHICLE)
    with pytest.raises(DegenerateGeometryError, match="coplanar") as err:
        trilaterate_lls(beacons, r)
    assert err.value.argument == "beacons"
    # the trap of eq 5.19 / Listing B.2: the pseudo-inverse silently answers z = z_0
    sys = linearize(beacons, r, 0)
    rho = solve_pseudo_inverse(sys.A, sys.b)
    assert sys.origin[2] + rho[2] == pytest.approx(5.0, abs=1e-9)
    assert VEHICLE[2] != 5.0
    with pytest.raises(DegenerateGeometryError) as err2:
        solve_normal_equations(sys.A, sys.b)
    assert err2.value.argument == "A"
    batch = trilaterate_lls_batch(beacons, r[None, :])
    assert batch.status[0] == Status.COPLANAR
    assert np.all(np.isnan(batch.positions[0]))


def test_too_few_beacons() -> None:
    beacons = random_layout(np.random.default_rng(1), 5)
    r = ranges_to(beacons, np.zeros(3))
    mask = np.array([True, True, True, False, False])
    with pytest.raises(DegenerateGeometryError, match="at least 4"):
        trilaterate_lls(beacons, r, usable=mask)
    flat = np.asarray(LAYOUTS["stationary_4"].positions)
    with pytest.raises(DegenerateGeometryError, match="at least 3"):
        trilaterate_lls(flat[:2], ranges_to(flat[:2], VEHICLE), known_height=0.35)
    # three beacons are enough with a known height
    res = trilaterate_lls(flat[:3], ranges_to(flat[:3], VEHICLE), known_height=0.35)
    np.testing.assert_allclose(res.position, VEHICLE, atol=1e-9)


def test_collinear_beacons() -> None:
    line = np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2], [5, 5, 5], [7, 7, 7]])
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        trilaterate_lls(line, ranges_to(line, np.array([3.0, -1.0, 0.0])))
    flat_line = np.array([[0.0, 0, 5], [10, 5, 5], [20, 10, 5], [30, 15, 5]])
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        trilaterate_lls(flat_line, ranges_to(flat_line, VEHICLE), known_height=0.35)


def test_nearly_coplanar_is_reported_by_its_condition_number() -> None:
    beacons = np.asarray(LAYOUTS["stationary_14"].positions).copy()
    beacons[::2, 2] += 1.0  # a 1 m height spread makes z observable
    res = trilaterate_lls(beacons, ranges_to(beacons, VEHICLE))
    np.testing.assert_allclose(res.position, VEHICLE, atol=1e-8)
    assert 1.0 < res.condition_number < 1.0 / RANK_TOLERANCE


def test_duplicate_beacons_of_table_a4() -> None:
    moving = np.asarray(LAYOUTS["moving"].positions)
    assert duplicate_pairs(moving) == ((0, 7),)
    x = np.array([-36.0, -70.0, 0.35])
    r = ranges_to(moving, x)
    # with all beacons the duplicate is reported and harmless (its row is zero)
    res = trilaterate_lls(moving, r, known_height=0.35)
    assert res.duplicates == ((0, 7),)
    np.testing.assert_allclose(res.position, x, atol=1e-9)
    # 0, 7 and 1 are three usable beacons but two distinct points
    mask = np.zeros(14, dtype=bool)
    mask[[0, 1, 7]] = True
    with pytest.raises(DegenerateGeometryError, match="distinct"):
        trilaterate_lls(moving, r, usable=mask, known_height=0.35)
    batch = trilaterate_lls_batch(moving, r[None, :], mask[None, :], known_height=0.35)
    assert batch.status[0] == Status.DUPLICATE_BEACONS


# --------------------------------------------------------------------------
# batched solve


@pytest.mark.parametrize("reference", ["first", "nearest", "mean", 2])
@pytest.mark.parametrize("height", [None, 0.35])
def test_batch_matches_single_epoch(reference: object, height: float | None) -> None:
    rng = np.random.default_rng(7)
    beacons = np.asarray(LAYOUTS["stationary_14"].positions).copy()
    if height is None:
        beacons[:, 2] += rng.uniform(-3, 3, 14)
    n_epochs = 300
    x = np.column_stack(
        [rng.uniform(-60, -20, n_epochs), rng.uniform(-105, -55, n_epochs), np.full(n_epochs, 0.35)]
    )
    r = ranges_to(beacons[None], x[:, None, :]) * np.exp(rng.normal(0, 0.2, (n_epochs, 14)))
    usable = rng.random((n_epochs, 14)) < 0.45
    batch = trilaterate_lls_batch(
        beacons,
        r,
        usable,
        reference=reference,  # type: ignore[arg-type]
        known_height=height,
    )
    n_failed = 0
    for e in range(n_epochs):
        try:
            single = trilaterate_lls(
                beacons,
                r[e],
                usable=usable[e],
                reference=reference,  # type: ignore[arg-type]
                known_height=height,
            )
        except (DegenerateGeometryError, InvalidArgumentError):
            n_failed += 1
            assert batch.status[e] != Status.OK
            assert np.all(np.isnan(batch.positions[e]))
            continue
        assert batch.status[e] == Status.OK
        np.testing.assert_allclose(batch.positions[e], single.position, atol=1e-6)
        assert batch.rank[e] == single.rank
        assert batch.condition_number[e] == pytest.approx(single.condition_number, rel=1e-6)
        if single.reference is not None:
            assert batch.reference[e] == single.reference
    # the run mixes solvable and unsolvable epochs and goes on
    assert 0 < n_failed < n_epochs


def test_batch_reports_per_epoch_status() -> None:
    beacons = np.asarray(LAYOUTS["stationary_8"].positions)
    r = np.tile(ranges_to(beacons, VEHICLE), (4, 1))
    usable = np.ones((4, 8), dtype=bool)
    usable[1, 2:] = False  # two beacons
    usable[3, 0] = False  # integer reference 0 not usable
    res = trilaterate_lls_batch(beacons, r, usable, known_height=0.35, reference=0)
    assert res.status_names() == ["OK", "TOO_FEW_BEACONS", "OK", "REFERENCE_NOT_USABLE"]
    np.testing.assert_allclose(res.positions[[0, 2]], [VEHICLE, VEHICLE], atol=1e-9)
    assert np.all(np.isnan(res.positions[[1, 3]]))
    np.testing.assert_array_equal(res.used, usable)


def test_batch_known_height_per_epoch() -> None:
    beacons = np.asarray(LAYOUTS["stationary_8"].positions)
    xs = np.array([[-37.0, -80.0, 0.35], [-40.0, -75.0, 1.5]])
    r = ranges_to(beacons[None], xs[:, None, :])
    res = trilaterate_lls_batch(beacons, r, known_height=xs[:, 2])
    np.testing.assert_allclose(res.positions, xs, atol=1e-9)


# --------------------------------------------------------------------------
# eq 5.21


def test_receiver_to_vehicle_hand_worked() -> None:
    # yaw 90 deg (the thesis vehicle's 1.57 rad): body x is world y
    R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    p_r = np.array([10.0, 20.0, 3.0])
    t_r_v = np.array([1.0, 0.0, 2.0])
    np.testing.assert_allclose(receiver_to_vehicle(p_r, R, t_r_v), [10.0, 19.0, 1.0], atol=1e-12)
    # the printed eq 5.21, P - T_r^v, is off by a metre here
    assert np.linalg.norm((p_r - t_r_v) - np.array([10.0, 19.0, 1.0])) > 1.0


@given(seed=seeds)
@settings(max_examples=30, deadline=None)
def test_receiver_to_vehicle_inverts_the_mounting(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rot = Rotation.random(5, random_state=rng)
    p_v = rng.uniform(-100, 100, (5, 3))
    t_r_v = rng.uniform(-3, 3, 3)
    p_r = rot.apply(t_r_v) + p_v
    np.testing.assert_allclose(receiver_to_vehicle(p_r, rot.as_matrix(), t_r_v), p_v, atol=1e-9)


def test_receiver_to_vehicle_rejects_non_rotation() -> None:
    with pytest.raises(NotARotationError) as err:
        receiver_to_vehicle(np.zeros(3), np.diag([1.0, 1.0, -1.0]), np.ones(3))
    assert err.value.argument == "R_v_w"


# --------------------------------------------------------------------------
# Cramer-Rao bound


def test_crlb_hand_worked_orthogonal_beacons() -> None:
    # three beacons at distance d along the axes: F = b / d^2 I, CRLB = d^2 / b I,
    # b = (10 n / (sigma ln 10))^2; i.e. the single-link std(d)/d = ln10/10 sigma/n
    d, n, sigma = 20.0, 3.0, 6.0
    beacons = np.array([[d, 0, 0], [0, d, 0], [0, 0, d]])
    cov = crlb(beacons, np.zeros(3), n, sigma)
    per_axis = (d * np.log(10) / 10 * sigma / n) ** 2
    np.testing.assert_allclose(cov, per_axis * np.eye(3), rtol=1e-12)


@pytest.mark.parametrize("name", STATIONARY)
@pytest.mark.parametrize("known_height", [False, True])
def test_crlb_matches_finite_difference_fisher_of_the_rssi_model(
    name: str, known_height: bool
) -> None:
    beacons = np.asarray(LAYOUTS[name].positions)
    radio, n, sigma = thesis_radio(), 3.5, 6.0
    k = 2 if known_height else 3

    def rssi(x: np.ndarray) -> np.ndarray:
        p = VEHICLE.copy()
        p[:k] = x
        return np.asarray(received_power_dbm(ranges_to(beacons, p), radio, n))

    h = 1e-5
    J = np.column_stack(
        [(rssi(VEHICLE[:k] + h * e) - rssi(VEHICLE[:k] - h * e)) / (2 * h) for e in np.eye(k)]
    )
    fisher = J.T @ J / sigma**2
    np.testing.assert_allclose(
        crlb(beacons, VEHICLE, n, sigma, known_height=known_height),
        np.linalg.inv(fisher),
        rtol=1e-6,
    )
    assert crlb_rmse(beacons, VEHICLE, n, sigma, known_height=known_height) == pytest.approx(
        np.sqrt(np.trace(np.linalg.inv(fisher))), rel=1e-6
    )


def test_crlb_degenerate_and_bad_input() -> None:
    line = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0]])
    with pytest.raises(DegenerateGeometryError):
        crlb(line, np.array([30.0, 0, 0]), 3.0, 6.0)
    with pytest.raises(InvalidArgumentError) as err:
        crlb(line, np.array([10.0, 0, 0]), 3.0, 6.0)
    assert err.value.argument == "position"
    with pytest.raises(InvalidArgumentError) as err:
        crlb(line, np.array([1.0, 2, 0]), 0.0, 6.0)
    assert err.value.argument == "exponent"
    with pytest.raises(InvalidArgumentError) as err:
        crlb(line, np.array([1.0, 2, 0]), 3.0, 0.0)
    assert err.value.argument == "sigma_db"


# --------------------------------------------------------------------------
# maximum likelihood


def _scipy_ml(
    beacons: np.ndarray, r: np.ndarray, x0: np.ndarray, height: float | None, noise: str
) -> np.ndarray:
    k = 3 if height is None else 2

    def residual(q: np.ndarray) -> np.ndarray:
        p = np.empty(3)
        p[:k] = q
        if height is not None:
            p[2] = height
        d = ranges_to(beacons, p)
        return np.log(r) - np.log(d) if noise == "log_normal" else r - d

    sol = least_squares(residual, x0[:k], method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return np.asarray(sol.x)


@pytest.mark.parametrize("noise", ["log_normal", "gaussian"])
@pytest.mark.parametrize("height", [0.35, None])
def test_ml_matches_scipy_least_squares(noise: str, height: float | None) -> None:
    rng = np.random.default_rng(11)
    beacons = np.asarray(LAYOUTS["stationary_14"].positions).copy()
    if height is None:
        # well away from coplanar: no mirror-image minimum near the truth
        beacons[:, 2] = rng.uniform(0.0, 30.0, 14)
    n_epochs = 40
    x = np.column_stack(
        [rng.uniform(-50, -25, n_epochs), rng.uniform(-95, -60, n_epochs), np.full(n_epochs, 0.35)]
    )
    r = ranges_to(beacons[None], x[:, None, :]) * np.exp(rng.normal(0, 0.1, (n_epochs, 14)))
    res = trilaterate_ml_batch(beacons, r, known_height=height, noise=noise)  # type: ignore[arg-type]
    assert np.all(res.status == Status.OK)
    k = 3 if height is None else 2
    for e in range(n_epochs):
        expected = _scipy_ml(beacons, r[e], res.positions[e], height, noise)
        start = trilaterate_lls(beacons, r[e], reference="mean", known_height=height).position
        from_lls = _scipy_ml(beacons, r[e], start, height, noise)
        np.testing.assert_allclose(res.positions[e, :k], from_lls, atol=1e-5)
        np.testing.assert_allclose(res.positions[e, :k], expected, atol=1e-6)


def test_ml_exact_on_noise_free_ranges_and_single_epoch() -> None:
    beacons = np.asarray(LAYOUTS["stationary_8"].positions)
    r = ranges_to(beacons, VEHICLE)
    res = trilaterate_ml(beacons, r, known_height=0.35)
    np.testing.assert_allclose(res.position, VEHICLE, atol=1e-7)
    assert res.iterations >= 1
    assert res.rank == 2


def test_ml_batch_reports_status_and_goes_on() -> None:
    beacons = np.asarray(LAYOUTS["stationary_8"].positions)
    r = np.tile(ranges_to(beacons, VEHICLE), (3, 1))
    usable = np.ones((3, 8), dtype=bool)
    usable[1, 1:] = False
    res = trilaterate_ml_batch(beacons, r, usable, known_height=0.35)
    assert res.status_names() == ["OK", "TOO_FEW_BEACONS", "OK"]
    assert np.all(np.isnan(res.positions[1]))
    noisy = r * np.exp(np.random.default_rng(3).normal(0, 0.3, r.shape))
    res2 = trilaterate_ml_batch(beacons, noisy, known_height=0.35, max_iterations=1)
    assert np.all(res2.status == Status.NOT_CONVERGED)
    assert np.all(np.isfinite(res2.positions))


def test_ml_reaches_the_bound_where_geometry_allows() -> None:
    # stationary_14, exponent 6, per-link 6 dB: the linearization regime, where
    # an efficient estimator's RMSE is sqrt(trace(CRLB)); LLS is well above it.
    beacons = np.asarray(LAYOUTS["stationary_14"].positions)
    radio, a, sigma = thesis_radio(), 6.0, 6.0
    n_epochs = 3000
    d = np.tile(ranges_to(beacons, VEHICLE), (n_epochs, 1))
    rssi = received_power_dbm(d, radio, a, draw_shadowing(d.shape, sigma, 5, "per_link"))
    from agvloc.reference.rssi import distance_from_rssi

    r = distance_from_rssi(rssi, radio, a, allow_above_reference=True)
    bound = crlb_rmse(beacons, VEHICLE, a, sigma, known_height=True)
    ml = trilaterate_ml_batch(beacons, r, known_height=0.35)
    lls = trilaterate_lls_batch(beacons, r, known_height=0.35)
    rmse_ml = np.sqrt(np.mean(np.sum((ml.positions[:, :2] - VEHICLE[:2]) ** 2, axis=1)))
    rmse_lls = np.sqrt(np.mean(np.sum((lls.positions[:, :2] - VEHICLE[:2]) ** 2, axis=1)))
    # standard error of an RMSE from 3000 draws is ~1.3%: 10% is a real margin
    assert 0.9 < rmse_ml / bound < 1.1
    assert rmse_lls / bound > 1.2


# --------------------------------------------------------------------------
# bad input


_B8 = np.asarray(LAYOUTS["stationary_8"].positions)
_R8 = ranges_to(_B8, VEHICLE)


@pytest.mark.parametrize(
    ("call", "error", "argument"),
    [
        (lambda: trilaterate_lls(_B8, _R8[:5]), ShapeError, "ranges"),
        (lambda: trilaterate_lls(_B8[:, :2], _R8), ShapeError, "beacons"),
        (
            lambda: trilaterate_lls(_B8, np.where(np.arange(8) == 3, np.nan, _R8)),
            NonFiniteError,
            "ranges",
        ),
        (lambda: trilaterate_lls(_B8, -_R8), InvalidArgumentError, "ranges"),
        (lambda: trilaterate_lls(_B8, _R8, usable=np.ones(8)), InvalidArgumentError, "usable"),
        (
            lambda: trilaterate_lls_batch(_B8, _R8[None, :], np.ones((2, 8), dtype=bool)),
            ShapeError,
            "usable",
        ),
        (
            lambda: trilaterate_lls_batch(_B8, _R8[None, :], known_height=np.zeros(3)),
            ShapeError,
            "known_height",
        ),
        (
            lambda: trilaterate_lls(_B8, _R8, reference="farthest"),  # type: ignore[arg-type]
            InvalidArgumentError,
            "reference",
        ),
        (
            lambda: trilaterate_lls(_B8, _R8, reference=9, known_height=0.35),
            InvalidArgumentError,
            "reference",
        ),
        (lambda: trilaterate_lls_batch(_B8, np.full((2, 8), np.inf)), NonFiniteError, "ranges"),
        (
            lambda: trilaterate_ml_batch(_B8, _R8[None, :], noise="cauchy"),  # type: ignore[arg-type]
            InvalidArgumentError,
            "noise",
        ),
        (lambda: trilaterate_ml(_B8, _R8, known_height=np.nan), NonFiniteError, "known_height"),
        (lambda: linearize(_B8, _R8, 8), InvalidArgumentError, "reference"),
        (lambda: receiver_to_vehicle(np.zeros(3), np.eye(3), np.ones(2)), ShapeError, "t_r_v"),
    ],
)
def test_bad_input_names_the_argument(
    call: object, error: type[InvalidArgumentError], argument: str
) -> None:
    with pytest.raises(error) as err:
        call()  # type: ignore[operator]
    assert err.value.argument == argument


def test_batch_accepts_nan_only_where_masked_out() -> None:
    beacons = np.asarray(LAYOUTS["stationary_8"].positions)
    r = np.tile(ranges_to(beacons, VEHICLE), (2, 1))
    usable = np.ones((2, 8), dtype=bool)
    r[0, 5] = np.nan  # a missing reading, masked out
    usable[0, 5] = False
    res = trilaterate_lls_batch(beacons, r, usable, known_height=0.35)
    np.testing.assert_allclose(res.positions, [VEHICLE, VEHICLE], atol=1e-9)
    ml = trilaterate_ml_batch(beacons, r, usable, known_height=0.35)
    np.testing.assert_allclose(ml.positions, [VEHICLE, VEHICLE], atol=1e-7)
    usable[0, 5] = True
    with pytest.raises(NonFiniteError) as err:
        trilaterate_lls_batch(beacons, r, usable, known_height=0.35)
    assert err.value.argument == "ranges"


# --------------------------------------------------------------------------
# fuzzing: any input gives an answer or a typed error, never a numpy crash


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.lists(st.lists(st.floats(-1e200, 1e200), min_size=3, max_size=3), min_size=4, max_size=5),
    st.lists(st.floats(1e-300, 1e200), min_size=4, max_size=5),
    st.lists(st.floats(-1e3, 1e3), max_size=5),
    st.lists(st.lists(st.floats(-100, 100), min_size=3, max_size=3), max_size=6),
    st.lists(st.lists(st.floats(-100, 100), min_size=2, max_size=2), max_size=3),
    st.lists(st.booleans(), max_size=6),
    st.just("x"),
    st.none(),
)


@given(
    beacons=_values,
    ranges=_values,
    usable=_values,
    height=_values,
    reference=st.sampled_from(["first", "nearest", "mean", 0, 2, "bad"]),
)
@settings(max_examples=300, deadline=None)
def test_fuzz_lls_raises_only_typed_errors(
    # Any: the fuzz hands the functions every kind of value, on purpose
    beacons: Any,
    ranges: Any,
    usable: Any,
    height: Any,
    reference: Any,
) -> None:
    from agvloc.reference.errors import LocalizationError

    for call in (
        lambda: trilaterate_lls(
            beacons,
            ranges,
            usable=usable,
            reference=reference,
            known_height=height,
        ),
        lambda: trilaterate_lls_batch(
            beacons,
            ranges,
            usable,
            reference=reference,
            known_height=height,
        ),
        lambda: trilaterate_ml_batch(beacons, ranges, usable, known_height=height),
        lambda: linearize(beacons, ranges, reference if reference != "first" else 0),
        lambda: crlb(beacons, ranges, 3.0, 6.0),
    ):
        try:
            call()
        except LocalizationError:
            pass


@given(seed=seeds, scale=st.sampled_from([1e-6, 1e-3, 1.0, 1e3, 1e6, 1e12, 1e25]))
@settings(max_examples=40, deadline=None)
def test_finite_answer_or_typed_error_at_any_scale(seed: int, scale: float) -> None:
    """No silent NaN: a result is finite, whatever the scale of the layout."""
    rng = np.random.default_rng(seed)
    beacons = random_layout(rng, 6) * scale
    x = rng.uniform(-30, 30, 3) * scale
    r = ranges_to(beacons, x) * np.exp(rng.normal(0, 0.1, 6))
    res = trilaterate_lls(beacons, r)
    assert np.all(np.isfinite(res.position))
    batch = trilaterate_lls_batch(beacons, r[None, :])
    assert batch.status[0] != Status.OK or np.all(np.isfinite(batch.positions[0]))
    ml = trilaterate_ml_batch(beacons, r[None, :])
    assert ml.status[0] not in (Status.OK, Status.NOT_CONVERGED) or np.all(
        np.isfinite(ml.positions[0])
    )


@pytest.mark.parametrize("reference", ["first", "mean"])
def test_weighted_batch_matches_scipy_weighted_lstsq(reference: str) -> None:
    rng = np.random.default_rng(21)
    beacons = random_layout(rng, 7)
    n_epochs = 20
    x = rng.uniform(-30, 30, (n_epochs, 3))
    r = ranges_to(beacons[None], x[:, None, :]) * np.exp(rng.normal(0, 0.1, (n_epochs, 7)))
    wts = rng.uniform(0.1, 2.0, (n_epochs, 7))
    res = trilaterate_lls_batch(
        beacons,
        r,
        reference=reference,  # type: ignore[arg-type]
        weights=wts,
    )
    for e in range(n_epochs):
        w, d = wts[e], r[e]
        if reference == "first":
            o = beacons[0]
            A = beacons[1:] - o
            b = 0.5 * (d[0] ** 2 - d[1:] ** 2 + np.sum(A**2, axis=1))
            sw = np.sqrt(w[1:])
        else:  # weighted centroid: subtract the weighted mean of the sphere equations
            o = np.sum(w[:, None] * beacons, axis=0) / w.sum()
            A = beacons - o
            q2 = np.sum(A**2, axis=1)
            kappa = np.sum(w * (d**2 - q2)) / w.sum()
            b = 0.5 * (q2 - d**2 + kappa)
            sw = np.sqrt(w)
        want = scipy.linalg.lstsq(A * sw[:, None], b * sw)[0] + o
        np.testing.assert_allclose(res.positions[e], want, atol=1e-7)
    # weights of 1 are the unweighted solve
    np.testing.assert_allclose(
        trilaterate_lls_batch(
            beacons,
            r,
            reference=reference,  # type: ignore[arg-type]
            weights=np.ones_like(r),
        ).positions,
        trilaterate_lls_batch(beacons, r, reference=reference).positions,  # type: ignore[arg-type]
        atol=1e-9,
    )
    with pytest.raises(InvalidArgumentError) as err:
        trilaterate_lls_batch(beacons, r, weights=-wts)
    assert err.value.argument == "weights"
