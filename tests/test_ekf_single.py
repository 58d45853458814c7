"""Tests of agvloc.reference.ekf.single: the one-filter path of predict, update and Filter.

It must compute the textbook functions of agvloc.reference.ekf.filter: the prediction bit for
bit (the textbook body composed from the same public pieces on one filter), the update to
1e-12 relative of the textbook body on a batch of one (the innovation and S bit for bit),
the same gate decisions and the same typed errors. Independent references: a dense
transcription of eqs 6.7-6.9 (explicit H, (I - L H) P (I - L H)^T + L R L^T) and filterpy's
ExtendedKalmanFilter over several steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ekf_cases import assert_covariances_close, assert_states_close, random_covariance
from filterpy.kalman import ExtendedKalmanFilter
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from agvloc.reference import ekf
from agvloc.reference.ekf import linalg, single
from agvloc.reference.errors import DegenerateGeometryError

#: Angles on and around the +-pi seam, where both the state and the innovation wrap.
SEAM = (math.pi, -math.pi, math.pi - 1e-12, -math.pi + 1e-12, math.nextafter(math.pi, 4.0))


@st.composite
def one_filter(draw):
    """One filter, a model step and a measurement: angles anywhere (on the seam too), pitch
    up to 1.5 rad, any subset of entries in any order, both Q conventions, gates."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x = rng.normal(0.0, 1.0, 15)
    x[0:3] *= 20.0
    for i in (3, 5):
        x[i] = draw(st.sampled_from([*SEAM, float(rng.uniform(-math.pi, math.pi))]))
    x[4] = draw(st.floats(-1.5, 1.5))
    x[9:12] *= draw(st.sampled_from([0.1, 1.0, 10.0]))  # rates that wrap within a step
    P = random_covariance(rng, 15, float(10 ** rng.uniform(-4, 2)))
    dt = draw(st.sampled_from([0.0, 1 / 15, 0.4, 2.0]))
    Q = random_covariance(rng, 15, 0.01)
    q_convention = draw(st.sampled_from(["rate", "per_step"]))
    idx = tuple(draw(st.permutations(range(15)))[: draw(st.integers(1, 15))])
    m = len(idx)
    R = random_covariance(rng, m, float(10 ** rng.uniform(-4, 0)))
    z = x[list(idx)] + rng.normal(0.0, 1.0, m) * float(10 ** rng.uniform(-3, 0.5))
    for j, i in enumerate(idx):
        if i in ekf.ANGLE_INDICES and draw(st.booleans()):
            z[j] = -x[i]  # the other side of the seam
    gate = draw(st.sampled_from([None, 1.0, 3.0, 30.0]))
    return x, P, dt, Q, q_convention, z, R, idx, gate


def textbook_predict(x, P, dt, Q, q_convention):
    """The textbook body of ekf.predict on one filter, from the same public pieces."""
    F = ekf.transition_jacobian(x, dt)
    Q_k = Q if q_convention == "per_step" else dt * Q
    return ekf.transition(x, dt), linalg.symmetrize(linalg.sandwich(F, P)) + Q_k


def dense_update(x, P, z, R, idx):
    """Eqs 6.7-6.9 written out with an explicit H, inv(S) and the unfactored Joseph form."""
    H = np.zeros((len(idx), 15))
    H[np.arange(len(idx)), list(idx)] = 1.0
    nu = z - H @ x
    for j, i in enumerate(idx):
        if i in ekf.ANGLE_INDICES:
            nu[j] = ekf.wrap_angle(nu[j])
    S = H @ P @ H.T + R
    L = P @ H.T @ np.linalg.inv(S)
    x_new = x + L @ nu
    x_new[3:6] = ekf.wrap_angle(x_new[3:6])
    A = np.eye(15) - L @ H
    P_new = A @ P @ A.T + L @ R @ L.T
    return x_new, 0.5 * (P_new + P_new.T), nu, S, float(nu @ np.linalg.solve(S, nu))


@settings(max_examples=150, deadline=None)
@given(case=one_filter())
def test_predict_one_is_the_textbook_prediction_bit_for_bit(case):
    x, P, dt, Q, q_convention, *_ = case
    assume(abs(math.cos(x[4])) >= ekf.PITCH_SINGULARITY_TOLERANCE)
    want_x, want_P = textbook_predict(x, P, dt, Q, q_convention)
    got_x, got_P = single.predict_one(x, P, dt, Q, per_step=q_convention == "per_step")
    np.testing.assert_array_equal(got_x, want_x)
    np.testing.assert_array_equal(got_P, want_P)
    # the public function hands one filter to it
    pub_x, pub_P = ekf.predict(x, P, dt, Q, q_convention=q_convention)
    np.testing.assert_array_equal(pub_x, want_x)
    np.testing.assert_array_equal(pub_P, want_P)
    np.testing.assert_array_equal(got_P, got_P.T)
    assert np.all((got_x[3:6] > -math.pi) & (got_x[3:6] <= math.pi))
    # and the batched textbook path agrees to rounding
    bx, bP = ekf.predict(x[None], P[None], dt, Q, q_convention=q_convention)
    assert_states_close(got_x[None], bx)
    assert_covariances_close(got_P[None], bP)


@settings(max_examples=200, deadline=None)
@given(case=one_filter())
def test_update_one_is_the_textbook_update(case):
    x, P, _, _, _, z, R, idx, gate = case
    want = ekf.update(x[None], P[None], z[None], R, idx, gate=gate)  # the textbook body
    if gate is not None:  # either decision is right within rounding of the gate
        assume(abs(float(want.nis[0]) - gate**2) > 1e-9 * gate**2)
    got_x, got_P, innovation, S, nis, accepted = single.update_one(x, P, z, R, idx, gate)
    assert accepted is bool(want.accepted[0])
    np.testing.assert_array_equal(innovation, want.innovation[0])
    np.testing.assert_array_equal(S, want.S[0])
    assert nis == pytest.approx(float(want.nis[0]), rel=1e-12, abs=1e-300)
    assert_states_close(got_x[None], want.x)
    assert_covariances_close(got_P[None], want.P)
    np.testing.assert_array_equal(got_P, got_P.T)
    if accepted:
        assert np.all((got_x[3:6] > -math.pi) & (got_x[3:6] <= math.pi))
    else:  # unchanged (a state given at -pi stays there), and not the caller's arrays
        np.testing.assert_array_equal(got_x, x)
        np.testing.assert_array_equal(got_P, P)
        assert got_x is not x and got_P is not P
    # the public function hands one filter to it, with the textbook's result types
    pub = ekf.update(x, P, z, R, idx, gate=gate)
    for a, b in zip(pub[:4], (got_x, got_P, innovation, S), strict=True):
        np.testing.assert_array_equal(a, b)
    assert pub.nis.shape == () and pub.accepted.shape == () and pub.accepted.dtype == bool
    assert float(pub.nis) == nis and bool(pub.accepted) is accepted


@settings(max_examples=100, deadline=None)
@given(case=one_filter())
def test_update_one_matches_the_dense_equations(case):
    """Against eqs 6.7-6.9 with an explicit H and the unfactored Joseph form (no gate)."""
    x, P, _, _, _, z, R, idx, _ = case
    got_x, got_P, innovation, S, nis, accepted = single.update_one(x, P, z, R, idx, None)
    want_x, want_P, want_nu, want_S, want_nis = dense_update(x, P, z, R, idx)
    assert accepted
    # the dense products round differently; the covariances here have condition numbers
    # up to about 1e6 (a prior 1e-4 to 1e2 against a measurement 1e-4 to 1)
    assert_states_close(got_x, want_x, rtol=1e-9)
    assert_covariances_close(got_P, want_P, rtol=1e-9)
    np.testing.assert_allclose(ekf.wrap_angle(innovation - want_nu), 0.0, atol=1e-12)
    assert_covariances_close(S, want_S, rtol=1e-15)
    assert nis == pytest.approx(want_nis, rel=1e-8)


def test_filter_matches_filterpy_over_a_run():
    """A Filter run of marker poses and IMU readings against filterpy's EKF given the same
    model (filterpy's own predict, F P F^T + Q, and its Joseph-form update), away from the
    angle seam (filterpy subtracts angles plainly)."""
    rng = np.random.default_rng(61)
    dt = 1.0 / 15.0
    Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    x0 = np.zeros(15)
    x0[[0, 1, 5, 6, 11]] = [3.0, -2.0, 0.4, 1.5, 0.2]
    P0 = 0.1 * np.eye(15)
    f = ekf.Filter(x0, P0, Q, q_convention="rate", t0=0.0)
    kf = ExtendedKalmanFilter(dim_x=15, dim_z=6)
    kf.x, kf.P = x0.copy()[:, None], P0.copy()
    truth = x0.copy()
    for k in range(1, 61):
        truth = ekf.transition(truth, dt)
        kind = "imu" if k % 3 else "marker_pose"
        idx = ekf.MEASUREMENT_INDICES[kind]
        R = np.diag(rng.uniform(1e-3, 2e-2, len(idx)))
        z = truth[list(idx)] + rng.normal(0.0, 0.01, len(idx))
        f.process(ekf.Measurement.of_kind(kind, k * dt, z, R))
        kf.F = ekf.transition_jacobian(kf.x[:, 0], dt)
        kf.x = ekf.transition(kf.x[:, 0], dt)[:, None]
        kf.P = kf.F @ kf.P @ kf.F.T + dt * Q
        H = np.zeros((len(idx), 15))
        H[np.arange(len(idx)), list(idx)] = 1.0
        kf.update(z[:, None], lambda s, H=H: H, lambda s, H=H: H @ s, R=R)
        kf.P = 0.5 * (kf.P + kf.P.T)
        np.testing.assert_allclose(f.x, kf.x[:, 0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(f.P, kf.P, rtol=0, atol=1e-10 * float(np.abs(kf.P).max()))
        assert abs(f.history[-1].nis - kf.mahalanobis**2) <= 1e-8 * max(1.0, kf.mahalanobis**2)


def test_filter_steps_by_the_one_filter_path():
    """Filter.process is single.predict_one then single.update_one, bit for bit."""
    rng = np.random.default_rng(62)
    x0 = np.zeros(15)
    x0[[5, 6]] = [math.pi - 0.01, 1.0]
    x0[11] = 0.5  # yaw crosses the seam
    P0 = random_covariance(rng, 15, 0.1)
    Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    f = ekf.Filter(x0, P0, Q, q_convention="per_step", t0=0.0, gate=3.0)
    x, P = f.x.copy(), f.P.copy()
    idx = ekf.MEASUREMENT_INDICES["marker_pose"]
    R = 0.01 * np.eye(6)
    crossed = False
    for k in range(1, 40):
        z = x[list(idx)] + rng.normal(0.0, 0.05, 6)
        z[5] = ekf.wrap_angle(z[5])
        rec = f.process(ekf.Measurement.of_kind("marker_pose", 0.125 * k, z, R))
        x, P = single.predict_one(x, P, 0.125, Q, per_step=True)  # dt exact in binary
        x, P, _, _, nis, accepted = single.update_one(x, P, z, R, idx, 3.0)
        np.testing.assert_array_equal(rec.x, x)
        np.testing.assert_array_equal(rec.P, P)
        assert (rec.nis, rec.accepted) == (nis, accepted)
        crossed |= bool(x[5] < 0)
    assert crossed


def test_angles_wrap_across_the_seam():
    """Yaw just below pi turning left wraps to just above -pi; an innovation across the
    seam is the short way round."""
    x = np.zeros(15)
    x[5], x[11] = math.pi - 1e-3, 0.1
    xp, _ = single.predict_one(x, np.eye(15), 0.1, np.zeros((15, 15)), per_step=True)
    assert xp[5] == pytest.approx(-math.pi + 9e-3, abs=1e-12)
    y = np.zeros(15)
    y[5] = math.pi - 0.01
    _, _, innovation, _, nis, _ = single.update_one(
        y, 0.1 * np.eye(15), np.array([-math.pi + 0.01]), np.array([[0.1]]), (5,), None
    )
    assert innovation[0] == pytest.approx(0.02, abs=1e-12)
    assert nis == pytest.approx(0.02**2 / 0.2)
    # -pi maps to pi, as wrap_angle does
    y[5] = -math.pi
    xp, _ = single.predict_one(y, np.eye(15), 0.0, np.zeros((15, 15)), per_step=True)
    assert xp[5] == math.pi


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2, math.pi / 2 + 1e-12])
def test_gimbal_lock_is_a_typed_error(pitch):
    x = np.zeros(15)
    x[4] = pitch
    for call in (
        lambda: single.predict_one(x, np.eye(15), 0.1, np.eye(15), per_step=True),
        lambda: ekf.predict(x, np.eye(15), 0.1, np.eye(15), q_convention="rate"),
        lambda: ekf.predict(x, np.eye(15), 0.1, np.eye(15), q_convention="rate", validate=False),
    ):
        with pytest.raises(DegenerateGeometryError) as err:
            call()
        assert err.value.argument == "x"


def test_a_singular_innovation_covariance_is_a_typed_error():
    """S = H P H^T + R not positive definite: zero prior and zero noise, or R negative."""
    P = np.eye(15)
    P[0, 0] = 0.0
    cases = [
        (P, np.zeros((1, 1)), (0,)),
        (np.eye(15), -2.0 * np.eye(2), (0, 1)),
        (np.eye(15), np.array([[0.0, 5.0], [5.0, 0.0]]), (3, 4)),
    ]
    for P_k, R, idx in cases:
        z = np.zeros(len(idx))
        with pytest.raises(DegenerateGeometryError) as err:
            single.update_one(np.zeros(15), P_k, z, R, idx, None)
        assert err.value.argument == "R"
        with pytest.raises(DegenerateGeometryError) as err:
            ekf.update(np.zeros(15), P_k, z, R, idx, validate=False)
        assert err.value.argument == "R"


def test_the_gate_rejects_at_its_threshold():
    """``nu^T S^-1 nu >= gate^2`` rejects: S = 0.5 + 0.5 = 1 and nu = 2 give NIS 4 exactly.

    Exact on any processor: every operation on these values (sums with zeros, products by
    one, 2 * 2) is exact in IEEE arithmetic, so the gate's own edge can be probed; the accepted
    case stays 1e-9 below it, far above rounding."""
    P = np.eye(15)
    P[0, 0] = 0.5
    R = np.array([[0.5]])
    for z, accepted in ((2.0, False), (2.0 * (1.0 - 1e-9), True)):
        zz = np.array([z])
        got = single.update_one(np.zeros(15), P, zz, R, (0,), 2.0)
        assert got[4] == pytest.approx(z * z, rel=1e-12) and got[5] is accepted
        assert bool(ekf.update(np.zeros(15), P, zz, R, (0,), gate=2.0).accepted) is accepted
        textbook = ekf.update(np.zeros((1, 15)), P, zz, R, (0,), gate=2.0)
        assert bool(textbook.accepted[0]) is accepted
