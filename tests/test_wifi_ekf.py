"""Tests of agvloc.reference.wifi_ekf: RSSI links fused directly in the EKF (not in the thesis).

Independent checks:
- ``h`` against :func:`agvloc.reference.rssi.received_power_dbm` at distances computed here with
  scipy's rotations (the receiver offset turned by the vehicle's attitude, eq 5.21 fixed);
- ``H`` against central differences and against a complex-step derivative of eq 5.4
  re-typed here with complex arithmetic (exact to rounding, shares no code with ``H``);
- the Gauss-Newton fix against ``scipy.optimize.least_squares`` on the RSSI residuals;
- the Fisher information against :func:`agvloc.reference.trilateration.crlb` and a Schur
  complement written out here; the posterior bound against a hand-solved scalar Riccati
  equation, the static limit and a Kalman filter's covariance;
- seeded Monte Carlo runs (NEES / NIS inside ``scipy.stats.chi2`` bounds) with per-link
  and with Listing B.2's shared shadowing, links dropping in and out, an outlier and a
  transmitter at the wrong position.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy import optimize, stats
from scipy.spatial.transform import Rotation

from agvloc.fixtures import thesis
from agvloc.reference import ekf, rssi, trilateration
from agvloc.reference import wifi_ekf as w
from agvloc.reference.errors import (
    DegenerateGeometryError,
    InvalidArgumentError,
    LocalizationError,
    NonFiniteError,
    ShapeError,
)

RADIO = rssi.thesis_radio()
TX = np.asarray(thesis.transmitter_layouts()["moving"].positions)  # Table A.4, 14 antennas
EXPONENT = 3.0  # never printed in the thesis (errata R3): a value inside its 2..6
T_R_V = np.array([0.8, -0.3, 2.1])  # the thesis never prints T_r^v (errata T3)
CUTOFF = rssi.CUTOFF_STATIONARY_DBM


def _state(rng: np.random.Generator, n: int = 15) -> np.ndarray:
    x = np.zeros(n)
    x[0:3] = [rng.uniform(-60, 60), rng.uniform(-80, 40), rng.uniform(0.0, 1.0)]
    x[3:5] = rng.uniform(-0.3, 0.3, 2)
    x[5] = rng.uniform(-3.1, 3.1)
    x[6:15] = rng.normal(0, 0.5, 9)
    if n == 16:
        x[15] = rng.normal(0, 6.0)
    return x


def _independent_h(x: np.ndarray, tx: np.ndarray) -> np.ndarray:
    """Eq 5.4 at the receiver, with scipy's rotation and agvloc.reference.rssi's power."""
    p_r = x[0:3] + Rotation.from_euler("xyz", x[3:6]).apply(T_R_V)
    d = np.linalg.norm(p_r - tx, axis=1)
    b = x[15] if x.shape[0] == 16 else 0.0
    return np.asarray(rssi.received_power_dbm(d, RADIO, EXPONENT, np.full(d.shape, b)))


def _complex_h(x: np.ndarray, tx: np.ndarray) -> np.ndarray:
    """Eq 5.4 re-typed in complex arithmetic, for complex-step differentiation."""
    r, p, y = x[3], x[4], x[5]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])  # fmt: skip
    diff = x[0:3] + R @ T_R_V - tx
    d = np.sqrt(np.sum(diff * diff, axis=1))
    lam = rssi.SPEED_OF_LIGHT / RADIO.frequency
    p0 = (
        RADIO.tx_power_dbm
        + RADIO.tx_gain_dbi
        + RADIO.rx_gain_dbi
        + 20 * math.log10(lam)
        - 20 * math.log10(4 * math.pi)
    )
    b = x[15] if x.shape[0] == 16 else 0.0
    return p0 - 10 * EXPONENT * np.log(d) / math.log(10) - b


# ------------------------------------------------------------------ h and H


@pytest.mark.parametrize("n", [15, 16])
@pytest.mark.parametrize("seed", range(5))
def test_h_matches_received_power_at_the_rotated_receiver(seed: int, n: int) -> None:
    x = _state(np.random.default_rng(seed), n)
    got = w.rssi_measurement(x, TX, RADIO, EXPONENT, T_R_V)
    np.testing.assert_allclose(got, _independent_h(x, TX), atol=1e-10, rtol=0)


def test_h_rows_follow_links() -> None:
    x = _state(np.random.default_rng(7))
    links = [9, 2, 13]
    got = w.rssi_measurement(x, TX, RADIO, EXPONENT, T_R_V, links)
    np.testing.assert_allclose(got, _independent_h(x, TX)[links], atol=1e-10)


def test_offset_turns_with_yaw() -> None:
    """A half turn moves the receiver by -2 (tx, ty) in the plane (eq 5.21 corrected)."""
    x = np.zeros(15)
    x[0:3] = [10.0, 20.0, 0.0]
    a = w.receiver_position(x, T_R_V)
    x[5] = math.pi
    b = w.receiver_position(x, T_R_V)
    np.testing.assert_allclose(a - b, [2 * T_R_V[0], 2 * T_R_V[1], 0.0], atol=1e-12)


@pytest.mark.parametrize("n", [15, 16])
@pytest.mark.parametrize("seed", range(6))
def test_jacobian_matches_complex_step_and_central_differences(seed: int, n: int) -> None:
    x = _state(np.random.default_rng(100 + seed), n)
    H = w.rssi_measurement_jacobian(x, TX, RADIO, EXPONENT, T_R_V)
    cs = np.zeros_like(H)
    fd = np.zeros_like(H)
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-20
        cs[:, j] = np.imag(_complex_h(x + 1j * e, TX)) / 1e-20
        e[j] = 1e-5
        fd[:, j] = (
            w.rssi_measurement(x + e, TX, RADIO, EXPONENT, T_R_V)
            - w.rssi_measurement(x - e, TX, RADIO, EXPONENT, T_R_V)
        ) / 2e-5
    np.testing.assert_allclose(H, cs, atol=1e-12, rtol=1e-10)
    np.testing.assert_allclose(H, fd, atol=1e-6)
    assert np.any(np.abs(H[:, 3:6]) > 1e-3)  # the offset makes the attitude observable
    if n == 16:
        np.testing.assert_array_equal(H[:, 15], -1.0)


def test_usable_links_keep_indices_and_nan_is_not_heard() -> None:
    r = np.array([-60.0, np.nan, -90.0, -85.0, -84.9, -40.0])
    assert w.usable_links(r, -85.0) == (0, 4, 5)


# --------------------------------------------------------------------- fix


@pytest.mark.parametrize("estimate_bias", [False, True])
@pytest.mark.parametrize("seed", range(3))
def test_fix_matches_scipy_least_squares(seed: int, estimate_bias: bool) -> None:
    rng = np.random.default_rng(200 + seed)
    p = np.array([rng.uniform(-50, 50), rng.uniform(-70, 30), 2.0])
    d = np.linalg.norm(p - TX, axis=1)
    mode: Any = "per_epoch" if estimate_bias else "per_link"
    noise = rssi.draw_shadowing(d.shape, 3.0, rng, mode) + rng.normal(0, 1.0, d.shape)
    z = np.asarray(rssi.received_power_dbm(d, RADIO, EXPONENT, noise))
    start = p + np.array([8.0, -6.0, 0.0])
    got = w.rssi_position_fix(
        z,
        TX,
        RADIO,
        EXPONENT,
        start,
        cutoff_dbm=CUTOFF,
        known_height=2.0,
        estimate_bias=estimate_bias,
    )

    def residual(th: np.ndarray) -> np.ndarray:
        q = np.array([th[0], th[1], 2.0])
        b = th[2] if estimate_bias else 0.0
        dd = np.linalg.norm(q - TX, axis=1)
        return z - np.asarray(rssi.received_power_dbm(dd, RADIO, EXPONENT, np.full(dd.shape, b)))

    th0 = np.r_[start[:2], [0.0] if estimate_bias else []]
    ref = optimize.least_squares(residual, th0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    np.testing.assert_allclose(got.position[:2], ref.x[:2], atol=1e-6)
    if estimate_bias:
        assert abs(got.bias_db - ref.x[2]) < 1e-6
    assert got.links == tuple(range(len(TX)))


# ------------------------------------------------------------------ bounds


def test_fisher_information_is_the_inverse_crlb() -> None:
    p = np.array([-20.0, -40.0, 1.0])
    J = w.rssi_fisher_information(TX, p, EXPONENT, 6.0)
    np.testing.assert_allclose(
        np.linalg.inv(J), trilateration.crlb(TX, p, EXPONENT, 6.0), rtol=1e-9
    )


def test_common_mode_information_is_the_schur_complement() -> None:
    """Marginalizing a shared N(0, c^2) offset = the Schur complement of the (p, b) information."""
    p = np.array([5.0, -30.0, 1.0])
    s, c = 2.0, 6.0
    J = w.rssi_fisher_information(TX, p, EXPONENT, s, common_mode_sigma_db=c)
    d2 = np.sum((p - TX) ** 2, axis=1)
    G = -(10 * EXPONENT / math.log(10)) * (p - TX) / d2[:, None]
    Ga = np.column_stack([G, -np.ones(len(TX))])  # (p, b)
    Jpb = Ga.T @ Ga / s**2
    Jpb[3, 3] += 1 / c**2  # the prior on b
    schur = Jpb[:3, :3] - np.outer(Jpb[:3, 3], Jpb[3, :3]) / Jpb[3, 3]
    np.testing.assert_allclose(J, schur, rtol=1e-9, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(w.rssi_fisher_information(TX, p, EXPONENT, s) - J) > -1e-12)


def test_pcrb_scalar_converges_to_the_hand_solved_riccati_fixed_point() -> None:
    # J = j + J / (1 + q J)  =>  q J^2 - q j J - j = 0
    q, j = 0.3, 2.0
    J = w.posterior_crb([[0.1]], [[1.0]], [[q]], np.full((200, 1, 1), j))
    fixed = (q * j + math.sqrt(q * q * j * j + 4 * q * j)) / (2 * q)
    assert abs(J[-1, 0, 0] - fixed) < 1e-9 * fixed
    assert abs(J[0, 0, 0] - (j + 0.1 / (1 + q * 0.1))) < 1e-12


def test_pcrb_static_limit_is_crlb_over_k() -> None:
    p = np.array([-20.0, -40.0, 1.0])
    J1 = w.rssi_fisher_information(TX, p, EXPONENT, 6.0)
    K = 10
    # Q small against the bound (the information form subtracts numbers of size Q^-1)
    J = w.posterior_crb(1e-9 * np.eye(3), np.eye(3), 1e-7 * np.eye(3), np.repeat(J1[None], K, 0))
    np.testing.assert_allclose(
        np.linalg.inv(J[-1]), trilateration.crlb(TX, p, EXPONENT, 6.0) / K, rtol=1e-4
    )


def test_pcrb_equals_the_kalman_covariance_of_a_constant_velocity_track() -> None:
    F, Q = w.constant_velocity_model(1 / 15, 0.5, dims=3)
    positions = np.array([[-40.0 + 0.3 * k, -60.0 + 0.1 * k, 1.0] for k in range(30)])
    Jz = np.zeros((30, 6, 6))
    for k, p in enumerate(positions):
        Jz[k, :3, :3] = w.rssi_fisher_information(TX, p, EXPONENT, 6.0)
    P = np.diag([100.0, 100.0, 100.0, 4.0, 4.0, 4.0])
    J = w.posterior_crb(np.linalg.inv(P), F, Q, Jz)
    for k in range(30):  # covariance-form Kalman recursion with H^T R^-1 H = J_z
        P = F @ P @ F.T + Q
        P = np.linalg.inv(np.linalg.inv(P) + Jz[k])
        np.testing.assert_allclose(np.linalg.inv(J[k]), P, rtol=1e-7, atol=1e-12)


# ----------------------------------------------------------------- the bias


def test_bias_model_limits() -> None:
    sigma = 6.0
    phi, q = w.BiasModel(tau=1e-9, sigma_db=sigma).transition(1 / 15)
    assert phi < 1e-12 and abs(q - sigma**2) < 1e-9  # Listing B.2: a fresh draw per epoch
    phi, q = w.BiasModel(tau=4.0, sigma_db=sigma).transition(0.5)
    assert abs(phi**2 * sigma**2 + q - sigma**2) < 1e-12  # stationary variance kept
    diffusion = 0.2
    tau = 1e9
    _, q_gm = w.BiasModel(tau=tau, sigma_db=math.sqrt(diffusion * tau / 2)).transition(0.5)
    phi, q_rw = w.BiasModel(tau=math.inf, sigma_db=1.0, diffusion_db2_per_s=diffusion).transition(
        0.5
    )
    assert phi == 1.0 and abs(q_gm - q_rw) < 1e-6 * q_rw and abs(q_rw - 0.1) < 1e-15


def test_predict_augmented_is_the_block_congruence() -> None:
    rng = np.random.default_rng(3)
    x = _state(rng, 16)
    A = rng.normal(size=(16, 16))
    P = A @ A.T / 16 + 0.1 * np.eye(16)
    bias = w.BiasModel(tau=3.0, sigma_db=6.0)
    dt = 0.2
    xa, Pa = w.predict_augmented(
        x, P, dt, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, bias, q_convention="rate"
    )
    phi, q = bias.transition(dt)
    F = np.zeros((16, 16))
    F[:15, :15] = ekf.transition_jacobian(x[:15], dt)
    F[15, 15] = phi
    Qa = np.zeros((16, 16))
    Qa[:15, :15] = dt * ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    Qa[15, 15] = q
    np.testing.assert_allclose(Pa, F @ P @ F.T + Qa, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(xa[:15], ekf.transition(x[:15], dt), atol=1e-12)
    assert abs(xa[15] - phi * x[15]) < 1e-12


# ------------------------------------------------------------- Monte Carlo

DT = 1 / 15  # Table 7.5's 15 Hz
Q_SIM = np.diag([1e-3] * 3 + [1e-5] * 3 + [1e-2] * 3 + [1e-5] * 3 + [1e-3] * 3)


def _run(
    shadowing: str,
    draw: str,
    runs: int,
    steps: int,
    seed: int,
    *,
    link_sigma: float,
    common_sigma: float,
    dropout: float = 0.0,
    tx_model: np.ndarray | None = None,
    filter_form: str | None = None,
    start: tuple[float, float] = (-20.0, -40.0),
) -> dict[str, np.ndarray]:
    """Simulate ``runs`` filters on the truth of their own model; NEES per step, NIS."""
    rng = np.random.default_rng(seed)
    form = filter_form or shadowing
    n = 16 if form == "common_mode" else 15
    bias = w.BiasModel(tau=1e-6, sigma_db=max(common_sigma, 1e-3))
    nees = np.zeros((runs, steps))
    errors = np.zeros((runs, steps, 15))
    nis, dof = [], []
    P0 = P0_SIM
    tx_f = TX if tx_model is None else tx_model
    for r in range(runs):
        truth = np.zeros(15)
        truth[0:3] = [start[0], start[1], 0.35]
        truth[5] = 0.4
        truth[6] = 1.0
        x = truth + rng.multivariate_normal(np.zeros(15), P0)
        P = P0.copy()
        if n == 16:
            x, P = w.augment(x, P, bias)
        for k in range(steps):
            truth = ekf.transition(truth, DT) + rng.multivariate_normal(np.zeros(15), DT * Q_SIM)
            if n == 16:
                x, P = w.predict_augmented(x, P, DT, Q_SIM, bias, q_convention="rate")
            else:
                x, P = ekf.predict(x, P, DT, Q_SIM, q_convention="rate")
            d = np.linalg.norm(w.receiver_position(truth, T_R_V) - TX, axis=1)
            shade = rng.normal(0, link_sigma, d.shape)
            if common_sigma > 0:
                shade = shade + rssi.draw_shadowing(d.shape, common_sigma, rng, "per_epoch")
            z = np.asarray(rssi.received_power_dbm(d, RADIO, EXPONENT, shade))
            z[rng.random(d.shape) < dropout] = np.nan
            sigma = link_sigma if form == "common_mode" else math.hypot(link_sigma, common_sigma)
            res = w.wifi_update(
                x,
                P,
                z,
                tx_f,
                RADIO,
                EXPONENT,
                T_R_V,
                cutoff_dbm=CUTOFF,
                link_sigma_db=sigma,
                shadowing=form,  # type: ignore[arg-type]
            )
            x, P = res.x, res.P
            nis.append(res.nis)
            dof.append(len(res.links))
            e = truth - x[:15]
            e[3:6] = ekf.wrap_angle(e[3:6])
            nees[r, k] = e @ np.linalg.solve(P[:15, :15], e)
            errors[r, k] = e
    return {"nees": nees, "nis": np.asarray(nis), "dof": np.asarray(dof), "errors": errors}


P0_SIM = np.diag(
    [4.0, 4.0, 0.01, 1e-4, 1e-4, 0.01, 0.1, 0.1, 0.01, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3, 1e-3]
)


def _nees_ok(nees: np.ndarray) -> None:
    runs = nees.shape[0]
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], runs * 15) / runs
    final = nees[:, -1].mean()
    assert lo < final < hi, (final, lo, hi)
    lo95, hi95 = stats.chi2.ppf([0.025, 0.975], runs * 15) / runs
    inside = np.mean((nees.mean(axis=0) > lo95) & (nees.mean(axis=0) < hi95))
    assert inside > 0.8, inside


def _nis_ok(nis: np.ndarray, dof: np.ndarray) -> None:
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], dof.sum()) / len(nis)
    assert lo < nis.mean() < hi, (nis.mean(), lo, hi)


def _nominal_pcrb(steps: int, sigma: float) -> np.ndarray:
    """The posterior bound along the noise-free trajectory of ``_run``'s start."""
    x = np.zeros(15)
    x[0:3], x[5], x[6] = [-20.0, -40.0, 0.35], 0.4, 1.0
    F, Jz = np.zeros((steps, 15, 15)), np.zeros((steps, 15, 15))
    for k in range(steps):
        F[k] = ekf.transition_jacobian(x, DT)
        x = ekf.transition(x, DT)
        H = w.rssi_measurement_jacobian(x, TX, RADIO, EXPONENT, T_R_V)
        Jz[k] = H.T @ H / sigma**2
    return w.posterior_crb(np.linalg.inv(P0_SIM), F, DT * Q_SIM, Jz)


def test_monte_carlo_per_link_shadowing_is_consistent_and_near_the_pcrb() -> None:
    out = _run("per_link", "per_link", runs=60, steps=15, seed=11, link_sigma=6.0, common_sigma=0.0)
    _nees_ok(out["nees"])
    _nis_ok(out["nis"], out["dof"])
    # the EKF on a near-linear problem is nearly efficient: its horizontal MSE is the bound's
    bound = np.linalg.inv(_nominal_pcrb(15, 6.0)[-1])[:2, :2]
    mse = np.mean(np.sum(out["errors"][:, -1, :2] ** 2, axis=1))
    assert 0.6 < mse / np.trace(bound) < 1.5, (mse, np.trace(bound))


def test_monte_carlo_common_mode_bias_is_consistent_under_listing_b2() -> None:
    out = _run(
        "common_mode", "per_epoch", runs=60, steps=15, seed=12, link_sigma=1.0, common_sigma=6.0
    )
    _nees_ok(out["nees"])
    _nis_ok(out["nis"], out["dof"])


def test_per_link_filter_is_overconfident_under_the_shared_draw() -> None:
    """The control of the test above: ignoring the common mode makes the NEES far too big
    (outside the layout, where a shared draw scales every range alike and moves the fix)."""
    out = _run(
        "per_link",
        "per_epoch",
        runs=30,
        steps=15,
        seed=13,
        link_sigma=1.0,
        common_sigma=6.0,
        start=(-80.0, -40.0),
    )
    ok = _run(
        "common_mode",
        "per_epoch",
        runs=30,
        steps=15,
        seed=13,
        link_sigma=1.0,
        common_sigma=6.0,
        start=(-80.0, -40.0),
    )
    _nees_ok(ok["nees"])
    hi = stats.chi2.ppf(0.9995, 30 * 15) / 30
    assert out["nees"][:, -1].mean() > hi


def test_monte_carlo_with_links_dropping_in_and_out() -> None:
    out = _run(
        "common_mode",
        "per_epoch",
        runs=40,
        steps=15,
        seed=14,
        link_sigma=1.0,
        common_sigma=6.0,
        dropout=0.4,
    )
    assert out["dof"].min() < len(TX) and out["dof"].max() > out["dof"].min()
    _nees_ok(out["nees"])
    _nis_ok(out["nis"], out["dof"])


def _prior(n: int = 15) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    truth = np.zeros(n)
    truth[0:3] = [-20.0, -40.0, 0.35]
    truth[5] = 0.4
    P = np.diag([4.0, 4.0, 0.01, 1e-4, 1e-4, 0.01] + [0.1] * 9 + ([36.0] if n == 16 else []))
    return truth, truth.copy(), P


def test_dropping_a_link_removes_its_row_only() -> None:
    truth, x, P = _prior()
    d = np.linalg.norm(w.receiver_position(truth, T_R_V) - TX, axis=1)
    z = np.asarray(rssi.received_power_dbm(d, RADIO, EXPONENT, np.linspace(-3, 3, len(TX))))
    full = w.wifi_update(
        x,
        P,
        z,
        TX,
        RADIO,
        EXPONENT,
        T_R_V,
        cutoff_dbm=CUTOFF,
        link_sigma_db=6.0,
        shadowing="per_link",
    )
    z2 = z.copy()
    z2[3] = CUTOFF - 1.0  # link 3 drops below the cut-off
    part = w.wifi_update(
        x,
        P,
        z2,
        TX,
        RADIO,
        EXPONENT,
        T_R_V,
        cutoff_dbm=CUTOFF,
        link_sigma_db=6.0,
        shadowing="per_link",
    )
    assert part.links == tuple(i for i in range(len(TX)) if i != 3)
    keep = [full.links.index(i) for i in part.links]
    np.testing.assert_allclose(part.innovation, full.innovation[keep], atol=1e-12)
    np.testing.assert_allclose(part.S, full.S[np.ix_(keep, keep)], atol=1e-9)


def test_outlier_is_rejected_by_the_gate() -> None:
    rng = np.random.default_rng(21)
    truth, x, P = _prior()
    d = np.linalg.norm(w.receiver_position(truth, T_R_V) - TX, axis=1)
    z = np.asarray(rssi.received_power_dbm(d, RADIO, EXPONENT, rng.normal(0, 2.0, d.shape)))
    gate = math.sqrt(stats.chi2.ppf(0.999, len(TX)))
    kw: dict[str, Any] = dict(cutoff_dbm=CUTOFF, link_sigma_db=2.0, shadowing="per_link", gate=gate)
    ok = w.wifi_update(x, P, z, TX, RADIO, EXPONENT, T_R_V, **kw)
    assert ok.accepted
    z[5] += 40.0  # a reflection 40 dB too strong
    bad = w.wifi_update(x, P, z, TX, RADIO, EXPONENT, T_R_V, **kw)
    assert not bad.accepted and bad.nis > gate**2
    np.testing.assert_array_equal(bad.x, x)
    kw["gate"] = None
    taken = w.wifi_update(x, P, z, TX, RADIO, EXPONENT, T_R_V, **kw)
    assert np.linalg.norm(taken.x[:2] - truth[:2]) > np.linalg.norm(ok.x[:2] - truth[:2]) + 0.5


def test_wrong_transmitter_position_is_detected_and_bounded() -> None:
    wrong = TX.copy()
    wrong[4] += [-30.0, 0.0, 0.0]  # 24 m from the vehicle, modelled at 52 m
    good = _run(
        "per_link", "per_link", runs=10, steps=15, seed=31, link_sigma=3.0, common_sigma=0.0
    )
    bad = _run(
        "per_link",
        "per_link",
        runs=10,
        steps=15,
        seed=31,
        link_sigma=3.0,
        common_sigma=0.0,
        tx_model=wrong,
    )
    _, hi = stats.chi2.ppf([0.0005, 0.9995], bad["dof"].sum()) / len(bad["nis"])
    assert bad["nis"].mean() > hi  # the fault shows in the NIS
    assert good["nis"].mean() < hi
    # one wrong antenna of 14 degrades the fix but does not make the filter diverge
    assert np.median(bad["nees"][:, -1]) < 50 * 15


# --------------------------------------------------------------- bad input


def test_bad_input_names_the_argument() -> None:
    x, P = np.zeros(15), np.eye(15)
    z = np.full(len(TX), -50.0)
    kw: dict[str, Any] = dict(cutoff_dbm=CUTOFF, link_sigma_db=6.0, shadowing="per_link")
    cases: list[tuple[dict[str, Any], type[LocalizationError], str]] = [
        ({"x": np.zeros(14)}, ShapeError, "x"),
        ({"x": np.zeros(16)}, ShapeError, "x"),
        ({"P": -np.eye(15)}, InvalidArgumentError, "P"),
        ({"rssi_dbm": z[:-1]}, ShapeError, "rssi_dbm"),
        ({"rssi_dbm": np.r_[z[:-1], np.inf]}, InvalidArgumentError, "rssi_dbm"),
        ({"transmitters": TX[:, :2]}, ShapeError, "transmitters"),
        ({"exponent": 0.0}, InvalidArgumentError, "exponent"),
        ({"t_r_v": [np.nan, 0, 0]}, NonFiniteError, "t_r_v"),
        ({"link_sigma_db": 0.0}, InvalidArgumentError, "link_sigma_db"),
        ({"shadowing": "per_epoch"}, InvalidArgumentError, "shadowing"),
        ({"cutoff_dbm": np.nan}, NonFiniteError, "cutoff_dbm"),
        ({"gate": -1.0}, InvalidArgumentError, "gate"),
    ]
    base: dict[str, Any] = {
        "x": x,
        "P": P,
        "rssi_dbm": z,
        "transmitters": TX,
        "radio": RADIO,
        "exponent": EXPONENT,
        "t_r_v": T_R_V,
        **kw,
    }
    for change, error, name in cases:
        with pytest.raises(error) as info:
            w.wifi_update(**{**base, **change})
        assert info.value.argument == name, change
    with pytest.raises(InvalidArgumentError) as info:
        w.rssi_measurement(x, TX, RADIO, EXPONENT, T_R_V, links=[0, 0])
    assert info.value.argument == "links"
    on_tx = np.zeros(15)
    on_tx[0:3] = TX[2] - T_R_V
    with pytest.raises(DegenerateGeometryError) as degenerate:
        w.rssi_measurement_jacobian(on_tx, TX, RADIO, EXPONENT, T_R_V)
    assert degenerate.value.argument == "x"
    with pytest.raises(InvalidArgumentError) as info:
        w.BiasModel(tau=0.0, sigma_db=6.0)
    assert info.value.argument == "tau"
    with pytest.raises(InvalidArgumentError) as info:
        w.BiasModel(tau=2.0, sigma_db=6.0, diffusion_db2_per_s=1.0)
    assert info.value.argument == "diffusion_db2_per_s"


# ------------------------------------------------------------ the broken corpus's control


def test_broken_engine_without_a_bug_is_conformant(run_suite: Any) -> None:
    """agvloc.conformance.broken.wifi's engine with every switch right passes: the four broken
    classes fail by their one bug, not by the engine (tests/test_broken_corpus.py runs them)."""
    report = run_suite(
        "--impl", "agvloc.conformance.broken.wifi:_Engine", "--capability", "wifi_ekf"
    )
    assert report["verdict"] == "conformant", report["failures"][:3]
    assert report["totals"]["passed"] > 50


def test_bad_input_of_the_fix_and_the_bounds_names_the_argument() -> None:
    p = np.array([-20.0, -40.0, 1.0])
    checks: list[tuple[Any, type[LocalizationError], str]] = [
        (
            lambda: w.posterior_crb(np.eye(2), np.eye(2), np.zeros((2, 2)), np.zeros((3, 2, 2))),
            DegenerateGeometryError,
            "Q",
        ),
        (
            lambda: w.posterior_crb(np.eye(2), np.zeros((2, 2, 2)), np.eye(2), np.zeros((3, 2, 2))),
            ShapeError,
            "F",
        ),
        (
            lambda: w.rssi_fisher_information(TX, TX[3], EXPONENT, 6.0),
            InvalidArgumentError,
            "position",
        ),
        (lambda: w.rssi_fisher_information(TX, p, EXPONENT, 0.0), InvalidArgumentError, "sigma_db"),
        (lambda: w.constant_velocity_model(0.1, 1.0, dims=4), InvalidArgumentError, "dims"),
        (
            lambda: w.rssi_position_fix(
                np.r_[-50.0, np.full(13, np.nan)],
                TX,
                RADIO,
                EXPONENT,
                p,
                cutoff_dbm=CUTOFF,
                known_height=1.0,
            ),
            DegenerateGeometryError,
            "transmitters",
        ),
        (lambda: w.augment(np.zeros(16), np.eye(15), w.BiasModel(1.0, 6.0)), ShapeError, "x"),
    ]
    for call, error, name in checks:
        with pytest.raises(error) as info:
            call()
        assert info.value.argument == name, name
