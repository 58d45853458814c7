"""Properties of the ``ekf`` capability (thesis ch. 6, robot_localization's 15-state model).

Each property is checked against something computed here, independently of the
implementation: scipy's rotations and rotation kinematics (the motion model of eq 6.11),
finite differences of the implementation's own transition (its Jacobian), the textbook
EKF correction in numpy (eqs 6.7-6.9), and the invariants every correct EKF keeps
(covariances symmetric positive semi-definite, an update never increasing the covariance,
a measurement of huge variance changing almost nothing, no motion without velocities).

States are (x, y, z, roll, pitch, yaw, vx, vy, vz, vroll, vpitch, vyaw, ax, ay, az): world
position and orientation (REP-103, R = Rz(yaw) Ry(pitch) Rx(roll)), body-frame velocities,
rates and accelerations; SI units.
"""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agvloc.conformance.invoke import call_ok
from agvloc.conformance.marks import expect, property_case

CAP = "ekf"
seeds = st.integers(0, 2**32 - 1)
steps = st.floats(0.0, 0.5)
conventions = st.sampled_from(["per_step", "rate"])
subsets = st.sampled_from(
    [[0, 1, 2, 3, 4, 5], [0, 1, 2], [9, 10, 11, 12, 13, 14], [5], [0, 1, 5], list(range(15))]
)


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a, dtype=float)))


def _state(rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(0.0, 1.0, 15)
    x[0:3] *= 30.0
    x[3], x[4], x[5] = rng.uniform(-3.1, 3.1), rng.uniform(-1.2, 1.2), rng.uniform(-3.1, 3.1)
    return x


def _cov(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    A = rng.normal(0.0, 1.0, (n, n))
    P = scale * (A @ A.T / n + 0.1 * np.eye(n))
    return 0.5 * (P + P.T)


def _psd(P, rel: float = 1e-9) -> bool:
    P = np.asarray(P, dtype=float)
    if not np.allclose(P, P.T, atol=1e-12 * max(1.0, float(np.max(np.abs(P))))):
        return False
    eig = np.linalg.eigvalsh(0.5 * (P + P.T))
    return bool(eig[0] >= -rel * max(1e-300, float(np.max(np.abs(eig)))))


@property_case(CAP, "6.11", "transition_matches_scipy_kinematics")
@given(seed=seeds, dt=steps)
def test_transition_matches_scipy(impl, seed, dt):
    rng = np.random.default_rng(seed)
    x = _state(rng)
    got = np.asarray(call_ok(impl, "ekf_transition", {"x": x, "dt": dt})["x"], dtype=float)
    rot = Rotation.from_euler("xyz", x[3:6])
    p = x[0:3] + rot.apply(x[6:9] * dt + 0.5 * dt * dt * x[12:15])
    h = 1e-6
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plus = (rot * Rotation.from_rotvec(h * x[9:12])).as_euler("xyz")
        minus = (rot * Rotation.from_rotvec(-h * x[9:12])).as_euler("xyz")
    rpy = x[3:6] + _wrap(plus - minus) / (2 * h) * dt
    expect(
        np.allclose(got[0:3], p, atol=1e-8),
        "6.11",
        f"position {got[0:3].tolist()} is not p + R(rpy)(v dt + a dt^2/2) = {p.tolist()}",
    )
    expect(
        np.allclose(_wrap(got[3:6] - rpy), 0.0, atol=1e-5),
        "6.11",
        f"orientation {got[3:6].tolist()} is not rpy + E(rpy) omega dt = {_wrap(rpy).tolist()}"
        " (E is the Euler-rate matrix, not a rotation)",
    )
    expect(
        bool(np.all(np.abs(got[3:6]) <= np.pi + 1e-12)),
        "6.11",
        f"angles {got[3:6].tolist()} not wrapped to (-pi, pi]",
    )
    expect(
        np.allclose(got[6:9], x[6:9] + x[12:15] * dt, atol=1e-9)
        and np.allclose(got[9:15], x[9:15], atol=1e-12),
        "6.11",
        "v must become v + a dt and the rates and accelerations be held",
    )


@property_case(CAP, "6.11", "no_motion_without_velocity")
@given(seed=seeds, dt=st.floats(0.0, 10.0))
def test_zero_velocity_keeps_pose(impl, seed, dt):
    x = _state(np.random.default_rng(seed))
    x[6:15] = 0.0
    got = np.asarray(call_ok(impl, "ekf_transition", {"x": x, "dt": dt})["x"], dtype=float)
    expect(
        np.allclose(got, x, atol=1e-12),
        "6.11",
        f"zero velocities, rates and accelerations moved the pose over {dt} s",
    )


@property_case(CAP, "6.3, 6.11", "jacobian_matches_finite_differences")
@given(seed=seeds, dt=st.floats(0.01, 0.5))
def test_jacobian_finite_differences(impl, seed, dt):
    x = _state(np.random.default_rng(seed))
    F = np.asarray(call_ok(impl, "ekf_transition_jacobian", {"x": x, "dt": dt})["F"], float)
    eps = 1e-6
    fd = np.zeros((15, 15))
    for j in range(15):
        e = np.zeros(15)
        e[j] = eps
        a = np.asarray(call_ok(impl, "ekf_transition", {"x": x + e, "dt": dt})["x"], float)
        b = np.asarray(call_ok(impl, "ekf_transition", {"x": x - e, "dt": dt})["x"], float)
        d = a - b
        d[3:6] = _wrap(d[3:6])
        fd[:, j] = d / (2 * eps)
    scale = max(1.0, float(np.max(np.abs(fd))))
    worst = np.unravel_index(int(np.argmax(np.abs(F - fd))), F.shape)
    expect(
        np.allclose(F, fd, atol=2e-6 * scale),
        "6.3, 6.11",
        f"F{list(worst)} = {F[worst]:.9g}, finite differences of the transition give "
        f"{fd[worst]:.9g}",
    )


@property_case(CAP, "6.5-6.6", "predict_is_congruence_plus_noise")
@given(seed=seeds, dt=steps, conv=conventions)
def test_predict_covariance(impl, seed, dt, conv):
    rng = np.random.default_rng(seed)
    x, P, Q = _state(rng), _cov(rng, 15, 0.1), _cov(rng, 15, 0.01)
    out = call_ok(impl, "ekf_predict", {"x": x, "P": P, "dt": dt, "Q": Q, "q_convention": conv})
    F = np.asarray(call_ok(impl, "ekf_transition_jacobian", {"x": x, "dt": dt})["F"], float)
    xt = np.asarray(call_ok(impl, "ekf_transition", {"x": x, "dt": dt})["x"], float)
    want = F @ P @ F.T + (Q if conv == "per_step" else dt * Q)
    Pp = np.asarray(out["P"], dtype=float)
    expect(
        np.allclose(Pp, want, atol=1e-9, rtol=1e-9),
        "6.5-6.6",
        f"P is not F P F^T + {'Q' if conv == 'per_step' else 'dt Q'} ({conv} convention)",
    )
    expect(_psd(Pp), "6.5-6.6", "the predicted covariance is not symmetric PSD")
    expect(
        np.allclose(np.asarray(out["x"], float), xt, atol=1e-12),
        "6.5-6.6",
        "the predicted state is not the transition of x(k-1|k-1)",
    )


def _textbook(x, P, z, R, idx):
    H = np.zeros((len(idx), 15))
    H[np.arange(len(idx)), idx] = 1.0
    nu = z - H @ x
    ang = [j for j, i in enumerate(idx) if i in (3, 4, 5)]
    nu[ang] = _wrap(nu[ang])
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    A = np.eye(15) - K @ H
    xn = x + K @ nu
    xn[3:6] = _wrap(xn[3:6])
    return xn, A @ P @ A.T + K @ R @ K.T, nu


@property_case(CAP, "6.7-6.9", "update_matches_textbook_joseph_form")
@given(seed=seeds, idx=subsets)
def test_update_textbook(impl, seed, idx):
    rng = np.random.default_rng(seed)
    x, P = _state(rng), _cov(rng, 15, 0.1)
    R = _cov(rng, len(idx), 0.05)
    z = x[idx] + rng.normal(0.0, 0.5, len(idx))
    z[[j for j, i in enumerate(idx) if i in (3, 4, 5)]] += 2 * np.pi * rng.integers(-1, 2)
    z[[j for j, i in enumerate(idx) if i in (3, 4, 5)]] = _wrap(
        z[[j for j, i in enumerate(idx) if i in (3, 4, 5)]]
    )
    got = call_ok(
        impl, "ekf_update", {"x": x, "P": P, "z": z, "R": R, "indices": idx, "gate": None}
    )
    xn, Pn, nu = _textbook(x, P, z, R, idx)
    gx, gP = np.asarray(got["x"], float), np.asarray(got["P"], float)
    expect(
        np.allclose(_wrap(gx[3:6] - xn[3:6]), 0, atol=1e-9)
        and np.allclose(np.delete(gx, [3, 4, 5]), np.delete(xn, [3, 4, 5]), atol=1e-9),
        "6.7-6.9",
        f"x(k|k) differs from x + L nu (L = P H^T S^-1, nu = {nu.tolist()})",
    )
    expect(
        np.allclose(gP, Pn, atol=1e-9),
        "6.7-6.9",
        "P(k|k) differs from the Joseph form (I - L H) P (I - L H)^T + L R L^T",
    )


@property_case(CAP, "6.7-6.9", "update_never_increases_covariance")
@given(seed=seeds, idx=subsets)
def test_update_shrinks(impl, seed, idx):
    rng = np.random.default_rng(seed)
    x, P = _state(rng), _cov(rng, 15, 0.1)
    R = _cov(rng, len(idx), float(10.0 ** rng.uniform(-6, 2)))
    got = call_ok(
        impl, "ekf_update", {"x": x, "P": P, "z": x[idx], "R": R, "indices": idx, "gate": None}
    )
    Pn = np.asarray(got["P"], dtype=float)
    expect(_psd(Pn), "6.7-6.9", "the updated covariance is not symmetric PSD")
    expect(_psd(P - Pn, 1e-7), "6.7-6.9", "P(k|k-1) - P(k|k) is not PSD: the update grew P")


@property_case(CAP, "6.7-6.9", "huge_variance_changes_almost_nothing")
@given(seed=seeds, idx=subsets)
def test_update_huge_variance(impl, seed, idx):
    rng = np.random.default_rng(seed)
    x, P = _state(rng), _cov(rng, 15, 0.1)
    z = x[idx] + 1.0
    got = call_ok(
        impl,
        "ekf_update",
        {"x": x, "P": P, "z": z, "R": 1e12 * np.eye(len(idx)), "indices": idx, "gate": None},
    )
    expect(
        np.allclose(np.asarray(got["x"], float), x, atol=1e-8)
        and np.allclose(np.asarray(got["P"], float), P, atol=1e-9),
        "6.7-6.9",
        "a measurement of variance 1e12 moved the estimate",
    )


@property_case(CAP, "6.5-6.9", "step_innovation_at_predicted_state")
@given(seed=seeds, dt=st.floats(0.05, 0.5), conv=conventions)
def test_step_uses_prediction(impl, seed, dt, conv):
    rng = np.random.default_rng(seed)
    x, P, Q = _state(rng), _cov(rng, 15, 0.1), _cov(rng, 15, 0.01)
    x[6] += 3.0  # moving, so x(k|k-1) differs from x(k-1|k-1)
    idx = [0, 1, 2]
    z = x[idx] + rng.normal(0.0, 1.0, 3)
    R = 0.2 * np.eye(3)
    got = call_ok(
        impl,
        "ekf_step",
        {
            "x": x,
            "P": P,
            "dt": dt,
            "Q": Q,
            "q_convention": conv,
            "z": z,
            "R": R,
            "indices": idx,
            "gate": None,
        },
    )
    pred = call_ok(impl, "ekf_predict", {"x": x, "P": P, "dt": dt, "Q": Q, "q_convention": conv})
    xp, Pp = np.asarray(pred["x"], float), np.asarray(pred["P"], float)
    xn, _, nu = _textbook(xp, Pp, z, R, idx)
    expect(
        np.allclose(np.asarray(got["innovation"], float), nu, atol=1e-9),
        "6.5-6.9",
        f"innovation {got['innovation']} is not z - H x(k|k-1) = {nu.tolist()}",
    )
    expect(
        np.allclose(np.asarray(got["x"], float), xn, atol=1e-8),
        "6.5-6.9",
        "the step is not the update of the prediction",
    )
