"""Consistency of agvloc.reference.ekf on Monte Carlo data where its model is true.

The truth is simulated with the filter's own model, ``x_k = f(x_{k-1}, dt) + w_k`` with
``w_k ~ N(0, Q)`` (thesis eq 6.6, per-step convention), observed by marker poses and the
IMU (thesis ch. 8 indoor experiment) with white noise of covariance R. A consistent filter
then has an average NEES inside the chi-square bounds at about 95% of the steps
(Bar-Shalom et al. 2001, sec. 5.4). A filter that uses the wrong process-noise convention
for the case must fail the same check: that is what shows the check can fail.

Also hand-worked numbers for agvloc.reference.consistency itself (chi-square with 2 degrees of
freedom has the closed form ``ppf(p) = -2 ln(1 - p)``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from agvloc.reference import consistency, ekf
from agvloc.reference.errors import DegenerateGeometryError, InvalidArgumentError, ShapeError

RUNS = 200
STEPS = 120
DT = 1.0 / 15.0  # the thesis's sensor rate (Table 7.5, section 7.3.2)

Q = np.diag(
    [1e-4, 1e-4, 1e-5, 1e-6, 1e-6, 1e-5, 1e-3, 1e-3, 1e-5, 1e-5, 1e-5, 1e-4, 1e-3, 1e-3, 1e-5]
)
POSE = ekf.MEASUREMENT_INDICES["marker_pose"]
IMU = ekf.MEASUREMENT_INDICES["imu"]
R_POSE = np.diag([0.02, 0.02, 0.01, 1e-3, 1e-3, 2e-3])
R_IMU = np.diag([1e-4, 1e-4, 1e-4, 1e-2, 1e-2, 1e-2])


def simulate(
    rng: np.random.Generator,
    Q_filter: np.ndarray,
    q_convention: ekf.QConvention,
    *,
    batch_filter: bool = False,
):
    """Return (truth, estimates, covariances, pose NIS) of shapes (RUNS, STEPS, ...).

    The filter is :func:`agvloc.reference.ekf.predict` and :func:`agvloc.reference.ekf.update`, or
    with ``batch_filter`` the fast path :class:`agvloc.reference.ekf.BatchFilter` on the same draws.
    """
    x0 = np.zeros(15)
    x0[0:2] = [65.0, 13.0]  # thesis eq 8.1
    x0[5] = 3.0  # near +pi, so yaw crosses the wrap in many runs
    x0[6] = 2.0  # about 7 km/h, under the 10 km/h of eq 8.2
    x0[11] = 0.2
    P0 = np.diag(
        [0.1, 0.1, 0.01, 1e-3, 1e-3, 1e-2, 0.1, 0.1, 1e-3, 1e-3, 1e-3, 1e-2, 0.1, 0.1, 1e-3]
    )
    chol_P0, chol_Q = np.linalg.cholesky(P0), np.linalg.cholesky(Q)
    chol_Rp, chol_Ri = np.linalg.cholesky(R_POSE), np.linalg.cholesky(R_IMU)

    truth = x0 + rng.standard_normal((RUNS, 15)) @ chol_P0.T
    truth[:, 3:6] = ekf.wrap_angle(truth[:, 3:6])
    x = np.broadcast_to(x0, (RUNS, 15)).copy()
    P = np.broadcast_to(P0, (RUNS, 15, 15)).copy()
    bank = ekf.BatchFilter(x, P, chunk=64, backend="numpy") if batch_filter else None
    out_t, out_x, out_p, out_nis = [], [], [], []
    for _ in range(STEPS):
        truth = ekf.transition(truth, DT) + rng.standard_normal((RUNS, 15)) @ chol_Q.T
        truth[:, 3:6] = ekf.wrap_angle(truth[:, 3:6])
        z_pose = truth[:, list(POSE)] + rng.standard_normal((RUNS, 6)) @ chol_Rp.T
        z_pose[:, 3:6] = ekf.wrap_angle(z_pose[:, 3:6])
        z_imu = truth[:, list(IMU)] + rng.standard_normal((RUNS, 6)) @ chol_Ri.T

        if bank is None:
            x, P = ekf.predict(x, P, DT, Q_filter, q_convention=q_convention)
            res = ekf.update(x, P, z_pose, R_POSE, POSE)
            res2 = ekf.update(res.x, res.P, z_imu, R_IMU, IMU)
            x, P, nis = res2.x, res2.P, res.nis
        else:
            nis = bank.step(DT, Q_filter, z_pose, R_POSE, POSE, q_convention=q_convention).nis
            bank.update(z_imu, R_IMU, IMU)
            x, P = bank.x.copy(), bank.P.copy()
        out_t.append(truth)
        out_x.append(x)
        out_p.append(P)
        out_nis.append(nis)
    stack = [np.stack(a, axis=1) for a in (out_t, out_x, out_p, out_nis)]
    return tuple(stack)


@pytest.fixture(scope="module")
def consistent_run():
    return simulate(np.random.default_rng(2020), Q, "per_step")


def test_average_nees_inside_95_percent_bounds(consistent_run):
    truth, est, cov, _ = consistent_run
    anees = consistency.average_nees(truth, est, cov)
    lo, hi = consistency.chi_square_bounds(15, RUNS, 0.95)
    inside = consistency.fraction_inside(anees, (lo, hi))
    assert inside >= 0.88, f"average NEES inside [{lo:.2f}, {hi:.2f}] at {inside:.0%} of steps"
    assert 14.0 < float(anees.mean()) < 16.0


def test_average_nis_inside_95_percent_bounds(consistent_run):
    _, _, _, nis = consistent_run
    anis = nis.mean(axis=0)
    lo, hi = consistency.chi_square_bounds(6, RUNS, 0.95)
    assert consistency.fraction_inside(anis, (lo, hi)) >= 0.88
    assert 5.5 < float(anis.mean()) < 6.5


def test_batch_filter_is_consistent_and_equals_the_plain_filter(consistent_run):
    """The fast path on the same draws: the same NEES statistics and the same estimates."""
    truth, est, cov, nis = simulate(np.random.default_rng(2020), Q, "per_step", batch_filter=True)
    np.testing.assert_array_equal(truth, consistent_run[0])  # same draws
    anees = consistency.average_nees(truth, est, cov)
    lo, hi = consistency.chi_square_bounds(15, RUNS, 0.95)
    assert consistency.fraction_inside(anees, (lo, hi)) >= 0.88
    diff = est - consistent_run[1]
    diff[..., 3:6] = ekf.wrap_angle(diff[..., 3:6])
    assert float(np.abs(diff).max()) < 1e-11  # positions are ~65 m
    scale = np.abs(consistent_run[2]).max(axis=(-2, -1), keepdims=True)
    assert float((np.abs(cov - consistent_run[2]) / scale).max()) < 1e-12
    np.testing.assert_allclose(nis, consistent_run[3], rtol=1e-10)


def test_wrong_q_convention_is_detected():
    """The filter reads the per-step Q as a rate (Q dt): 15 times too small -> NEES too big."""
    truth, est, cov, _ = simulate(np.random.default_rng(2021), Q, "rate")
    anees = consistency.average_nees(truth, est, cov)
    bounds = consistency.chi_square_bounds(15, RUNS, 0.95)
    assert consistency.fraction_inside(anees, bounds) < 0.5
    assert float(anees[STEPS // 2 :].mean()) > bounds[1]


# ---------------------------------------------------------- the tools, hand-worked


def test_nees_hand_worked():
    assert consistency.nees([2.0, 0.0], [0.0, 0.0], np.diag([4.0, 1.0])) == pytest.approx(1.0)
    # the angle entries of a 15-state error are wrapped: yaw error 2 pi - 0.2 is -0.2
    xt = np.zeros(15)
    xe = np.zeros(15)
    xt[5], xe[5] = np.pi - 0.1, -np.pi + 0.1
    assert consistency.nees(xt, xe, 0.01 * np.eye(15)) == pytest.approx(0.04 / 0.01)


def test_nis_hand_worked():
    S = np.array([[2.0, 1.0], [1.0, 2.0]])  # S^-1 = [[2, -1], [-1, 2]] / 3
    assert consistency.nis([1.0, 1.0], S) == pytest.approx(2.0 / 3.0)


def test_chi_square_bounds_closed_form_two_dof():
    lo, hi = consistency.chi_square_bounds(2, 1, 0.95)
    assert lo == pytest.approx(-2 * math.log(0.975), rel=1e-9)
    assert hi == pytest.approx(-2 * math.log(0.025), rel=1e-9)
    # mean of many runs: bounds shrink around the dof
    lo_n, hi_n = consistency.chi_square_bounds(15, 200, 0.95)
    assert 13.0 < lo_n < 15.0 < hi_n < 17.0


def test_consistency_bad_input():
    with pytest.raises(InvalidArgumentError) as err:
        consistency.chi_square_bounds(0)
    assert err.value.argument == "dof"
    with pytest.raises(InvalidArgumentError) as err:
        consistency.chi_square_bounds(2, 1, 1.5)
    assert err.value.argument == "confidence"
    with pytest.raises(DegenerateGeometryError) as err2:
        consistency.nees([1.0, 0.0], [0.0, 0.0], np.diag([1.0, 0.0]))
    assert err2.value.argument == "P"
    with pytest.raises(ShapeError) as err3:
        consistency.nees([1.0, 0.0], [0.0, 0.0, 0.0], np.eye(2))
    assert err3.value.argument == "x_estimate"
    with pytest.raises(ShapeError):
        consistency.average_nees(np.zeros((3, 2)), np.zeros((3, 2)), np.eye(2))
