"""Tests of agvloc.reference.ekf (thesis ch. 6, robot_localization's model).

Independent references: scipy's Rotation (rotations, Euler-angle kinematics), central
finite differences (the Jacobian), filterpy's ExtendedKalmanFilter (one update on the same
matrices), hand-worked numbers and robot_localization's own test case (estimation notes).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ekf_cases import (
    assert_covariances_close,
    assert_states_close,
    assert_step_matches,
    batch_cases,
    reference_step,
)
from filterpy.kalman import ExtendedKalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agvloc.reference import ekf, frames
from agvloc.reference.errors import (
    DegenerateGeometryError,
    InvalidArgumentError,
    LocalizationError,
    NonFiniteError,
    ShapeError,
)

RNG_SEED = 20200


def random_state(rng: np.random.Generator, n: int | None = None, pitch_max: float = 1.3):
    shape = (15,) if n is None else (n, 15)
    x = rng.normal(0.0, 1.0, shape)
    x[..., 0:3] *= 20.0
    x[..., 3] = rng.uniform(-np.pi, np.pi, shape[:-1])
    x[..., 4] = rng.uniform(-pitch_max, pitch_max, shape[:-1])
    x[..., 5] = rng.uniform(-np.pi, np.pi, shape[:-1])
    return x


def random_covariance(rng: np.random.Generator, n: int = 15, scale: float = 0.1) -> np.ndarray:
    A = rng.normal(0.0, 1.0, (n, n))
    return scale * (A @ A.T / n + 0.1 * np.eye(n))


def selection(indices) -> np.ndarray:
    H = np.zeros((len(indices), 15))
    H[np.arange(len(indices)), list(indices)] = 1.0
    return H


# ------------------------------------------------------------------------ rotations


def test_wrap_angle_interval_and_endpoints():
    a = np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, 2 * np.pi, 7.0, -7.0])
    w = ekf.wrap_angle(a)
    np.testing.assert_allclose(w[:4], np.pi)  # (-pi, pi]: -pi maps to pi
    np.testing.assert_allclose(w[4:6], 0.0, atol=1e-15)
    np.testing.assert_allclose(w[6:], [7.0 - 2 * np.pi, -7.0 + 2 * np.pi])
    # just above pi, where numpy's mod rounds to 2 pi
    assert ekf.wrap_angle(np.nextafter(np.pi, 4.0)) > -np.pi
    rng = np.random.default_rng(RNG_SEED)
    b = rng.uniform(-50, 50, 1000)
    wb = ekf.wrap_angle(b)
    assert np.all((wb > -np.pi) & (wb <= np.pi))
    np.testing.assert_allclose(np.cos(wb), np.cos(b), atol=1e-12)
    np.testing.assert_allclose(np.sin(wb), np.sin(b), atol=1e-12)


def test_the_ekf_rotation_and_wrap_are_the_frames_ones():
    """One owner each: the wrap agvloc.reference.ekf re-exports is agvloc.reference.frames', the
    rotation
    builder has one name (frames.rpy_to_matrix), and the rotation of eq 6.11 is body to
    world, Rz(yaw) Ry(pitch) Rx(roll)."""
    assert not hasattr(ekf, "body_to_world_rotation")
    assert ekf.wrap_angle is frames.wrap_angle
    rng = np.random.default_rng(RNG_SEED)
    rpy = rng.uniform(-np.pi, np.pi, (50, 3))
    expected = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
    np.testing.assert_allclose(frames.rpy_to_matrix(rpy), expected, atol=1e-14)
    # body x axis of a vehicle yawed +90 deg points along world +y (REP-103)
    np.testing.assert_allclose(
        frames.rpy_to_matrix([0.0, 0.0, np.pi / 2]) @ [1, 0, 0], [0, 1, 0], atol=1e-15
    )


def test_euler_rate_matrix_matches_scipy_kinematics():
    """d(rpy)/dt = E omega, with omega the body rate: R(t + h) = R(t) exp(h [omega]x)."""
    rng = np.random.default_rng(RNG_SEED + 1)
    h = 1e-6
    for _ in range(20):
        rpy = rng.uniform([-3, -1.3, -3], [3, 1.3, 3])
        omega = rng.normal(0, 1, 3)
        R0 = Rotation.from_euler("xyz", rpy)
        plus = (R0 * Rotation.from_rotvec(h * omega)).as_euler("xyz")
        minus = (R0 * Rotation.from_rotvec(-h * omega)).as_euler("xyz")
        rate = ekf.wrap_angle(plus - minus) / (2 * h)
        np.testing.assert_allclose(ekf.euler_rate_matrix(rpy) @ omega, rate, atol=1e-6)


def test_euler_rate_matrix_is_not_a_rotation_and_singular_at_gimbal_lock():
    E = ekf.euler_rate_matrix([0.3, 1.0, 0.2])
    assert abs(np.linalg.det(E) - 1.0) > 0.5  # det E = 1/cos(pitch)
    np.testing.assert_allclose(np.linalg.det(E), 1.0 / math.cos(1.0))
    with pytest.raises(DegenerateGeometryError) as err:
        ekf.euler_rate_matrix([0.0, np.pi / 2, 0.0])
    assert err.value.argument == "rpy"


# ----------------------------------------------------------------- transition (6.11)


def test_robot_localization_reference_case():
    """robot_localization's own test: vx = 1, vroll = pi/4 for 1 s -> x = 1, roll = pi/4."""
    x = np.zeros(15)
    x[6] = 1.0
    x[9] = np.pi / 4
    out = ekf.transition(x, 1.0)
    expected = np.zeros(15)
    expected[0] = 1.0
    expected[3] = np.pi / 4
    expected[6] = 1.0
    expected[9] = np.pi / 4
    np.testing.assert_allclose(out, expected, atol=1e-15)


def test_transition_hand_worked_motion():
    """Yaw 90 deg, body vx = 2, ax = 1 for 0.5 s: world y += 2*0.5 + 0.5*1*0.25 = 1.125."""
    x = np.zeros(15)
    x[5] = np.pi / 2
    x[6] = 2.0
    x[12] = 1.0
    out = ekf.transition(x, 0.5)
    np.testing.assert_allclose(out[0:3], [0.0, 1.125, 0.0], atol=1e-15)
    assert out[6] == pytest.approx(2.5)  # v += a dt
    assert out[12] == 1.0  # held


def test_transition_against_scipy_rotation():
    rng = np.random.default_rng(RNG_SEED + 2)
    x = random_state(rng, 40)
    dt = 0.07
    out = ekf.transition(x, dt)
    R = Rotation.from_euler("xyz", x[:, 3:6]).as_matrix()
    u = x[:, 6:9] * dt + 0.5 * dt**2 * x[:, 12:15]
    np.testing.assert_allclose(out[:, 0:3], x[:, 0:3] + np.einsum("nij,nj->ni", R, u), atol=1e-12)
    np.testing.assert_array_equal(out[:, 9:15], x[:, 9:15])


def test_transition_wraps_yaw_across_pi():
    x = np.zeros(15)
    x[5] = np.pi - 0.01
    x[11] = 0.1  # vyaw
    out = ekf.transition(x, 0.2)
    assert out[5] == pytest.approx(-np.pi + 0.01, abs=1e-12)


def test_single_and_batched_paths_agree():
    rng = np.random.default_rng(RNG_SEED + 3)
    xs = random_state(rng, 30)
    for dt in (0.0, 1 / 15, 0.8):
        Fb = ekf.transition_jacobian(xs, dt)
        xb = ekf.transition(xs, dt)
        for i in range(len(xs)):
            np.testing.assert_allclose(ekf.transition_jacobian(xs[i], dt), Fb[i], atol=1e-13)
            np.testing.assert_allclose(ekf.transition(xs[i], dt), xb[i], atol=1e-13)


def finite_difference_jacobian(x: np.ndarray, dt: float, eps: float = 1e-6) -> np.ndarray:
    J = np.zeros((15, 15))
    for j in range(15):
        e = np.zeros(15)
        e[j] = eps
        d = ekf.transition(x[None] + e, dt)[0] - ekf.transition(x[None] - e, dt)[0]
        d[3:6] = ekf.wrap_angle(d[3:6])  # differences across the wrap
        J[:, j] = d / (2 * eps)
    return J


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dt=st.floats(0.0, 1.0))
def test_jacobian_matches_finite_differences(seed, dt):
    rng = np.random.default_rng(seed)
    x = random_state(rng, pitch_max=1.2)
    J = ekf.transition_jacobian(x, dt)
    J_fd = finite_difference_jacobian(x, dt)
    scale = max(1.0, float(np.max(np.abs(J))))
    np.testing.assert_allclose(J, J_fd, atol=2e-6 * scale)


def test_jacobian_structure_pins_euler_rate_block():
    """drpy/domega is E dt, not R dt (the printed 6.11's 'rotation matrix')."""
    x = np.zeros(15)
    x[3:6] = [0.4, 0.6, -1.0]
    dt = 0.1
    F = ekf.transition_jacobian(x, dt)
    np.testing.assert_allclose(F[3:6, 9:12], ekf.euler_rate_matrix(x[3:6]) * dt, atol=1e-15)
    R = frames.rpy_to_matrix(x[3:6])
    assert np.max(np.abs(F[3:6, 9:12] - R * dt)) > 1e-2


def test_pitch_singularity_is_a_typed_error():
    x = np.zeros(15)
    x[4] = np.pi / 2
    for fn in (ekf.transition, ekf.transition_jacobian):
        with pytest.raises(DegenerateGeometryError):
            fn(x, 0.1)
        with pytest.raises(DegenerateGeometryError):
            fn(x[None], 0.1)
    x[4] = np.pi / 2 - 1e-3  # near, not at, the singularity: finite
    assert np.all(np.isfinite(ekf.transition_jacobian(x, 0.1)))


# ----------------------------------------------------------------- predict (6.5-6.6)


def test_predict_is_F_P_Ft_plus_Q_in_both_conventions():
    rng = np.random.default_rng(RNG_SEED + 4)
    x = random_state(rng)
    P = random_covariance(rng)
    Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    dt = 0.2
    F = ekf.transition_jacobian(x, dt)
    xp, Pp = ekf.predict(x, P, dt, Q, q_convention="per_step")
    np.testing.assert_allclose(xp, ekf.transition(x, dt))
    np.testing.assert_allclose(Pp, F @ P @ F.T + Q, atol=1e-12)
    _, Pr = ekf.predict(x, P, dt, Q, q_convention="rate")
    np.testing.assert_allclose(Pr, F @ P @ F.T + dt * Q, atol=1e-12)
    # the two conventions differ, so a case pins which one is used
    assert np.max(np.abs(Pp - Pr)) > 0.01


def test_predict_batched_matches_single():
    rng = np.random.default_rng(RNG_SEED + 5)
    xs = random_state(rng, 12)
    Ps = np.stack([random_covariance(rng) for _ in range(12)])
    Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    xb, Pb = ekf.predict(xs, Ps, 0.3, Q, q_convention="rate")
    for i in range(12):
        xi, Pi = ekf.predict(xs[i], Ps[i], 0.3, Q, q_convention="rate")
        np.testing.assert_allclose(xb[i], xi, atol=1e-13)
        np.testing.assert_allclose(Pb[i], Pi, atol=1e-13)


def test_predict_dt_zero():
    rng = np.random.default_rng(RNG_SEED + 6)
    x = random_state(rng)
    P = random_covariance(rng)
    Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    xr, Pr = ekf.predict(x, P, 0.0, Q, q_convention="rate")
    np.testing.assert_allclose(xr, x, atol=1e-15)
    np.testing.assert_allclose(Pr, P, atol=1e-15)
    _, Ps = ekf.predict(x, P, 0.0, Q, q_convention="per_step")
    np.testing.assert_allclose(Ps, P + Q, atol=1e-15)


def test_zero_velocities_leave_pose_unchanged():
    rng = np.random.default_rng(RNG_SEED + 7)
    x = random_state(rng, 20)
    x[:, 6:15] = 0.0
    xp, _ = ekf.predict(x, np.eye(15), 2.5, np.zeros((15, 15)), q_convention="per_step")
    np.testing.assert_allclose(xp, x, atol=1e-14)


def test_covariance_grows_without_measurements():
    """robot_localization's behaviour users report: prediction alone inflates the variances.

    A vehicle at rest with the default P0 and Q: every diagonal variance grows each step,
    and the position variance after 2 s exceeds the integrated rate 0.05 m^2/s * 2 s.
    """
    x = np.zeros(15)
    P = ekf.DEFAULT_INITIAL_COVARIANCE.copy()
    for _ in range(30):
        x, P_next = ekf.predict(
            x, P, 1 / 15, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, q_convention="rate"
        )
        assert np.all(np.diag(P_next) > np.diag(P))
        P = P_next
    assert P[0, 0] > 0.1


def test_predict_requires_a_valid_convention():
    with pytest.raises(InvalidArgumentError) as err:
        ekf.predict(np.zeros(15), np.eye(15), 0.1, np.eye(15), q_convention="continuous")  # type: ignore[arg-type]
    assert err.value.argument == "q_convention"


# ------------------------------------------------------------------ update (6.7-6.9)


@pytest.mark.parametrize("kind", sorted(ekf.MEASUREMENT_INDICES))
def test_update_matches_filterpy(kind):
    rng = np.random.default_rng(RNG_SEED + 8)
    idx = ekf.MEASUREMENT_INDICES[kind]
    x = random_state(rng)
    x[3:6] = [0.1, -0.2, 0.5]  # away from the wrap: filterpy subtracts plainly
    P = random_covariance(rng)
    m = len(idx)
    R = random_covariance(rng, m, 0.05)
    z = x[list(idx)] + rng.normal(0, 0.1, m)
    res = ekf.update(x, P, z, R, idx)

    H = selection(idx)
    kf = ExtendedKalmanFilter(dim_x=15, dim_z=m)
    kf.x = x.copy()[:, None]
    kf.P = P.copy()
    kf.update(z[:, None], lambda s: H, lambda s: H @ s, R=R)
    np.testing.assert_allclose(res.x, kf.x[:, 0], atol=1e-12)
    np.testing.assert_allclose(res.P, kf.P, atol=1e-12)
    np.testing.assert_allclose(res.innovation, kf.y[:, 0], atol=1e-12)
    np.testing.assert_allclose(res.S, kf.S, atol=1e-12)
    assert res.nis == pytest.approx(kf.mahalanobis**2, rel=1e-10)
    assert bool(res.accepted)


def test_update_hand_worked_scalar():
    """One position entry: P = 4, R = 1: gain 0.8, x = 0 + 0.8 * 5 = 4, P = 0.8."""
    P = np.eye(15)
    P[0, 0] = 4.0
    res = ekf.update(np.zeros(15), P, [5.0], [[1.0]], [0])
    assert res.x[0] == pytest.approx(4.0)
    assert res.P[0, 0] == pytest.approx(0.8)
    assert res.nis == pytest.approx(25.0 / 5.0)
    # Exactly zero on any processor: P is diagonal, so every other row of the gain is 0 * x.
    np.testing.assert_array_equal(res.x[1:], 0.0)


def test_update_wraps_the_angle_innovation():
    P = 0.1 * np.eye(15)
    x = np.zeros(15)
    x[5] = np.pi - 0.01
    res = ekf.update(x, P, [-np.pi + 0.01], [[0.1]], [5])
    assert res.innovation[0] == pytest.approx(0.02, abs=1e-12)
    assert res.x[5] == pytest.approx(ekf.wrap_angle(np.pi - 0.01 + 0.01), abs=1e-12)
    assert res.nis == pytest.approx(0.02**2 / 0.2)


def test_update_joseph_form_equals_standard_form_for_optimal_gain():
    rng = np.random.default_rng(RNG_SEED + 9)
    x = random_state(rng)
    P = random_covariance(rng)
    idx = ekf.MEASUREMENT_INDICES["marker_pose"]
    R = random_covariance(rng, 6, 0.02)
    res = ekf.update(x, P, x[list(idx)] + 0.01, R, idx)
    H = selection(idx)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    np.testing.assert_allclose(res.P, (np.eye(15) - K @ H) @ P, atol=1e-12)


def test_update_never_increases_covariance():
    rng = np.random.default_rng(RNG_SEED + 10)
    for kind, idx in ekf.MEASUREMENT_INDICES.items():
        x = random_state(rng)
        P = random_covariance(rng)
        R = random_covariance(rng, len(idx), 0.3)
        res = ekf.update(x, P, x[list(idx)], R, idx)
        assert np.min(np.linalg.eigvalsh(P - res.P)) > -1e-12, kind


def test_huge_measurement_variance_changes_almost_nothing():
    rng = np.random.default_rng(RNG_SEED + 11)
    x = random_state(rng)
    P = random_covariance(rng)
    res = ekf.update(x, P, x[:3] + 5.0, 1e12 * np.eye(3), (0, 1, 2))
    np.testing.assert_allclose(res.x, x, atol=1e-9)
    np.testing.assert_allclose(res.P, P, atol=1e-10)


def test_update_gate_rejects_and_reports():
    P = np.eye(15)
    x = np.zeros(15)
    near = ekf.update(x, P, [1.0], [[1.0]], [0], gate=2.0)  # nis = 0.5 < 4
    far = ekf.update(x, P, [10.0], [[1.0]], [0], gate=2.0)  # nis = 50 >= 4
    assert bool(near.accepted) and not bool(far.accepted)
    assert far.nis == pytest.approx(50.0)
    np.testing.assert_array_equal(far.x, x)
    np.testing.assert_array_equal(far.P, P)
    # batched: per filter
    xs = np.zeros((2, 15))
    both = ekf.update(xs, P, [[1.0], [10.0]], [[1.0]], [0], gate=2.0)
    np.testing.assert_array_equal(both.accepted, [True, False])
    assert both.x[0, 0] == pytest.approx(0.5) and both.x[1, 0] == 0.0


def test_update_batched_matches_single():
    rng = np.random.default_rng(RNG_SEED + 12)
    idx = (0, 1, 2, 5, 11)
    n = 9
    xs = random_state(rng, n)
    Ps = np.stack([random_covariance(rng) for _ in range(n)])
    zs = xs[:, list(idx)] + rng.normal(0, 0.3, (n, len(idx)))
    R = random_covariance(rng, len(idx), 0.1)
    b = ekf.update(xs, Ps, zs, R, idx)
    for i in range(n):
        s = ekf.update(xs[i], Ps[i], zs[i], R, idx)
        np.testing.assert_allclose(b.x[i], s.x, atol=1e-12)
        np.testing.assert_allclose(b.P[i], s.P, atol=1e-12)
        np.testing.assert_allclose(b.innovation[i], s.innovation, atol=1e-12)
        assert b.nis[i] == pytest.approx(float(s.nis), rel=1e-10)


def test_huge_and_tiny_covariances_stay_finite():
    x = np.zeros(15)
    for scale in (1e-12, 1e12):
        P = scale * np.eye(15)
        xp, Pp = ekf.predict(x, P, 0.1, 1e-9 * np.eye(15), q_convention="rate")
        res = ekf.update(xp, Pp, [1.0, 2.0, 3.0], 0.01 * np.eye(3), (0, 1, 2))
        assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.P))
        assert np.min(np.linalg.eigvalsh(res.P)) > -1e-9 * np.max(np.abs(res.P))


# -------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("dt", [-0.1, float("nan"), float("inf")])
def test_bad_dt(dt):
    with pytest.raises(InvalidArgumentError) as err:
        ekf.predict(np.zeros(15), np.eye(15), dt, np.eye(15), q_convention="rate")
    assert err.value.argument == "dt"
    with pytest.raises(InvalidArgumentError):
        ekf.transition(np.zeros(15), dt)


def test_bad_covariances():
    asym = np.eye(15)
    asym[0, 1] = 0.5
    negative = np.eye(15)
    negative[3, 3] = -1.0
    for bad in (asym, negative):
        with pytest.raises(InvalidArgumentError) as err:
            ekf.predict(np.zeros(15), bad, 0.1, np.eye(15), q_convention="rate")
        assert err.value.argument == "P"
        with pytest.raises(InvalidArgumentError) as err:
            ekf.predict(np.zeros(15), np.eye(15), 0.1, bad, q_convention="rate")
        assert err.value.argument == "Q"
    with pytest.raises(InvalidArgumentError) as err:
        ekf.update(np.zeros(15), np.eye(15), [0.0, 0.0], [[1.0, 2.0], [2.0, 1.0]], [0, 1])
    assert err.value.argument == "R"
    # semi-definite (a zero variance) is valid
    semi = np.eye(15)
    semi[14, 14] = 0.0
    ekf.predict(np.zeros(15), semi, 0.1, semi, q_convention="rate")


def test_bad_shapes():
    with pytest.raises(ShapeError) as err:
        ekf.transition(np.zeros(14), 0.1)
    assert err.value.argument == "x"
    with pytest.raises(ShapeError) as err:
        ekf.predict(np.zeros(15), np.eye(14), 0.1, np.eye(15), q_convention="rate")
    assert err.value.argument == "P"
    with pytest.raises(ShapeError) as err:
        ekf.update(np.zeros(15), np.eye(15), [0.0, 0.0], np.eye(3), [0, 1, 2])
    assert err.value.argument == "z"
    with pytest.raises(ShapeError) as err:
        ekf.update(np.zeros((3, 15)), np.eye(15), np.zeros((2, 1)), np.eye(1), [0])
    assert err.value.argument == "z"


def test_nan_in_measurement_is_rejected_by_update():
    with pytest.raises(NonFiniteError) as err:
        ekf.update(np.zeros(15), np.eye(15), [np.nan], [[1.0]], [0])
    assert err.value.argument == "z"
    with pytest.raises(NonFiniteError) as err:
        ekf.update([np.nan] + [0.0] * 14, np.eye(15), [0.0], [[1.0]], [0])
    assert err.value.argument == "x"


@pytest.mark.parametrize("indices", [[15], [-1], [0, 0], [0.5], [], [[0, 1]]])
def test_bad_indices(indices):
    m = max(1, len(np.ravel(indices)))
    with pytest.raises(InvalidArgumentError) as err:
        ekf.update(np.zeros(15), np.eye(15), np.zeros(m), np.eye(m), indices)
    assert err.value.argument == "indices"


def test_singular_innovation_covariance_is_degenerate():
    P = np.eye(15)
    P[0, 0] = 0.0
    with pytest.raises(DegenerateGeometryError) as err:
        ekf.update(np.zeros(15), P, [1.0], [[0.0]], [0])
    assert err.value.argument == "R"
    with pytest.raises(DegenerateGeometryError):
        ekf.update(np.zeros((2, 15)), P, [[1.0], [1.0]], [[0.0]], [0])


def test_errors_are_value_errors():
    with pytest.raises(ValueError):
        ekf.transition(np.zeros(3), 0.1)
    assert issubclass(ShapeError, LocalizationError)


# ---------------------------------------------------------------- initialization, 2D


def test_initialize_from_measurement_copies_entries():
    P = 1e-9 * np.eye(15)
    P[0, 7] = P[7, 0] = 1e-10
    z = [1.0, 2.0, 3.0, 0.1, 0.2, 4.0]
    R = np.diag([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    x, P2 = ekf.initialize_from_measurement(np.zeros(15), P, z, R, range(6))
    np.testing.assert_allclose(x[:6], [1.0, 2.0, 3.0, 0.1, 0.2, 4.0 - 2 * np.pi])
    np.testing.assert_array_equal(P2[:6, :6], R)
    assert P2[0, 7] == 0.0 and P2[8, 8] == 1e-9


def test_two_d_pseudo_measurement():
    z, R, idx = ekf.two_d_pseudo_measurement()
    names = [ekf.STATE_NAMES[i] for i in idx]
    assert names == ["z", "roll", "pitch", "vz", "vroll", "vpitch", "az"]
    np.testing.assert_array_equal(z, 0.0)
    np.testing.assert_array_equal(np.diag(R), ekf.TWO_D_VARIANCE)


# ---------------------------------------------------------------------- Filter over time


def make_filter(**kw) -> ekf.Filter:
    defaults = dict(
        x0=np.zeros(15),
        P0=np.eye(15),
        Q=ekf.ROBOT_LOCALIZATION_PROCESS_NOISE,
        q_convention="rate",
    )
    defaults.update(kw)
    return ekf.Filter(**defaults)  # type: ignore[arg-type]


def test_filter_equals_manual_predict_update():
    f = make_filter(t0=0.0)
    m1 = ekf.Measurement.of_kind("wifi_position", 0.5, [1.0, 2.0, 0.3], 0.5 * np.eye(3))
    m2 = ekf.Measurement.of_kind("imu", 0.6, [0.0, 0.0, 0.1, 0.2, 0.0, 0.0], 0.01 * np.eye(6))
    f.run([m1, m2])
    x, P = ekf.predict(
        np.zeros(15), np.eye(15), 0.5, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, q_convention="rate"
    )
    r = ekf.update(x, P, [1.0, 2.0, 0.3], 0.5 * np.eye(3), (0, 1, 2))
    x, P = ekf.predict(r.x, r.P, 0.1, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, q_convention="rate")
    r = ekf.update(x, P, [0.0, 0.0, 0.1, 0.2, 0.0, 0.0], 0.01 * np.eye(6), range(9, 15))
    np.testing.assert_allclose(f.x, r.x, atol=1e-14)
    np.testing.assert_allclose(f.P, r.P, atol=1e-14)
    assert [h.kind for h in f.history] == ["wifi_position", "imu"]
    assert [h.time for h in f.history] == [0.5, 0.6]


def test_filter_rejects_out_of_order_beyond_tolerance():
    f = make_filter(time_tolerance=0.01)
    f.process(ekf.Measurement.of_kind("wifi_position", 1.0, [0, 0, 0], np.eye(3)))
    f.process(ekf.Measurement.of_kind("wifi_position", 0.995, [0, 0, 0], np.eye(3)))
    assert f.time == 1.0  # fused at the filter time
    with pytest.raises(InvalidArgumentError) as err:
        f.process(ekf.Measurement.of_kind("wifi_position", 0.9, [0, 0, 0], np.eye(3)))
    assert err.value.argument == "measurement.time"
    assert "out of order" in str(err.value)
    assert len(f.history) == 2


def test_filter_drops_nan_entries():
    f = make_filter(t0=0.0)
    f.process(ekf.Measurement.of_kind("wifi_position", 0.0, [1.0, np.nan, 2.0], np.eye(3)))
    g = make_filter(t0=0.0)
    g.process(ekf.Measurement.create(0.0, [1.0, 2.0], np.eye(2), (0, 2)))
    np.testing.assert_allclose(f.x, g.x)
    np.testing.assert_allclose(f.P, g.P)
    h = make_filter(t0=0.0)
    rec = h.process(ekf.Measurement.create(0.0, [np.nan], [[1.0]], (0,)))
    assert not rec.accepted
    np.testing.assert_array_equal(h.x, 0.0)


def test_filter_initializes_from_first_measurement():
    f = make_filter(P0=ekf.DEFAULT_INITIAL_COVARIANCE, initialize_from_first_measurement=True)
    z = [65.0, 13.0, 0.35, 0.0, 0.0, 0.1]  # thesis eq 8.1, yaw 0.1
    R = 0.04 * np.eye(6)
    f.process(ekf.Measurement.of_kind("marker_pose", 2.0, z, R))
    np.testing.assert_allclose(f.x[:6], z)
    np.testing.assert_allclose(f.P[:6, :6], R)
    assert f.time == 2.0


def test_filter_two_d_mode_keeps_the_vehicle_planar():
    f = make_filter(two_d_mode=True, t0=0.0)
    rng = np.random.default_rng(RNG_SEED + 13)
    for k in range(1, 60):
        z = np.array([10.0, 5.0, 3.0, 0.4, -0.3, 1.0]) + rng.normal(0, 0.05, 6)
        f.process(ekf.Measurement.of_kind("marker_pose", k / 15, z, 0.01 * np.eye(6)))
    assert abs(f.x[2]) < 1e-3 and abs(f.x[3]) < 1e-3 and abs(f.x[4]) < 1e-3
    assert f.x[0] == pytest.approx(10.0, abs=0.1) and f.x[5] == pytest.approx(1.0, abs=0.1)


def test_filter_settling_time_flags_history():
    f = make_filter(settling_time=2.5)
    for k in range(60):
        f.process(ekf.Measurement.of_kind("wifi_position", k / 15, [0, 0, 0], np.eye(3)))
    settled = f.settled_history()
    assert settled and all(r.time - f.history[0].time >= 2.5 for r in settled)
    assert len(settled) < len(f.history)
    t, X, P = f.history_arrays(settled_only=True)
    assert t.shape == (len(settled),) and X.shape == (len(settled), 15)
    assert P.shape == (len(settled), 15, 15) and t[0] >= 2.5
    np.testing.assert_array_equal(X[-1], f.x)


def test_filter_bad_arguments():
    err: pytest.ExceptionInfo[LocalizationError]
    with pytest.raises(ShapeError) as err:
        make_filter(x0=np.zeros((2, 15)))
    assert err.value.argument == "x0"
    with pytest.raises(InvalidArgumentError) as err:
        make_filter(q_convention="both")
    assert err.value.argument == "q_convention"
    with pytest.raises(InvalidArgumentError) as err:
        ekf.Measurement.of_kind("lidar", 0.0, [0.0], [[1.0]])
    assert err.value.argument == "kind"
    with pytest.raises(NonFiniteError) as err:
        ekf.Measurement.create(0.0, [np.inf], [[1.0]], (0,))
    assert err.value.argument == "z"
    with pytest.raises(InvalidArgumentError) as err:
        make_filter().process("not a measurement")  # type: ignore[arg-type]
    assert err.value.argument == "measurement"


# ------------------------------------------------------------------------- long runs


@pytest.mark.slow
def test_a_million_filter_steps_keep_covariance_symmetric_psd():
    """1000 filters x 1000 predict/update steps, random dt and measurement kinds."""
    rng = np.random.default_rng(RNG_SEED + 14)
    n = 1000
    x = random_state(rng, n, pitch_max=1.0)
    x[:, 6:] *= 0.2
    P = np.broadcast_to(ekf.DEFAULT_INITIAL_COVARIANCE, (n, 15, 15)).copy()
    Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    kinds = list(ekf.MEASUREMENT_INDICES.values())
    for k in range(1000):
        dt = float(rng.choice([0.0, 1 / 15, 0.5]))
        x, P = ekf.predict(x, P, dt, Q, q_convention="rate", validate=False)
        idx = kinds[k % 3]
        var = float(rng.choice([1e-9, 1e-3, 1.0, 1e6]))
        z = x[:, list(idx)] + rng.normal(0.0, math.sqrt(var), (n, len(idx)))
        res = ekf.update(x, P, z, var * np.eye(len(idx)), idx, validate=False)
        x, P = res.x, res.P
        x[:, 4] = np.clip(x[:, 4], -1.2, 1.2)  # keep clear of gimbal lock
    np.testing.assert_array_equal(P, np.swapaxes(P, -1, -2))
    eig = np.linalg.eigvalsh(P)
    assert np.all(eig[:, 0] >= -1e-9 * eig[:, -1])
    assert np.all(np.isfinite(x))


# ------------------------------------------------------- BatchFilter (the fast path)


@st.composite
def chunked_batch_cases(draw):
    """:func:`ekf_cases.batch_cases` (a random batch, model step and measurement) with a
    chunk size for the numpy fast path."""
    case = draw(batch_cases())
    n = case[0].shape[0]
    return (*case, draw(st.integers(1, n + 3)))


@settings(max_examples=60, deadline=None)
@given(case=chunked_batch_cases())
def test_batch_filter_step_matches_predict_and_update(case):
    *step_case, chunk = case
    x, P, dt, Q, q_convention, z, R, idx, gate = step_case
    xp, Pp, expected = reference_step(tuple(step_case))
    bank = ekf.BatchFilter(x, P, chunk=chunk, backend="numpy")
    got = bank.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
    assert_step_matches(bank, got, expected, innovation_modulo_2pi=True)

    # the same through separate predict and update calls
    bank = ekf.BatchFilter(x, P, chunk=chunk, backend="numpy")
    bank.predict(dt, Q, q_convention=q_convention)
    assert_states_close(bank.x, xp)
    assert_covariances_close(bank.P, Pp)
    np.testing.assert_array_equal(bank.P, np.swapaxes(bank.P, -1, -2))
    got2 = bank.update(z, R, idx, gate=gate)
    np.testing.assert_array_equal(got2.accepted, expected.accepted)
    assert_states_close(bank.x, expected.x)
    assert_covariances_close(bank.P, expected.P)


def test_batch_filter_rejected_filters_keep_the_prediction():
    rng = np.random.default_rng(RNG_SEED + 20)
    n = 6
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    idx = ekf.MEASUREMENT_INDICES["wifi_position"]
    z = x[:, list(idx)].copy()
    z[::2] += 100.0  # every other measurement is far outside a 3-sigma gate
    bank = ekf.BatchFilter(x, P, chunk=4, backend="numpy")
    res = bank.step(
        0.1,
        ekf.ROBOT_LOCALIZATION_PROCESS_NOISE,
        z,
        0.01 * np.eye(3),
        idx,
        q_convention="rate",
        gate=3.0,
    )
    np.testing.assert_array_equal(res.accepted, [False, True] * 3)
    xp, Pp = ekf.predict(x, P, 0.1, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, q_convention="rate")
    assert_states_close(bank.x[::2], xp[::2])
    assert_covariances_close(bank.P[::2], Pp[::2])
    assert np.all(np.abs(bank.x[1::2, 0:3] - z[1::2]) < np.abs(xp[1::2, 0:3] - z[1::2]) + 1e-12)


def test_batch_filter_chunking_does_not_change_results():
    rng = np.random.default_rng(RNG_SEED + 22)
    n = 37
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    idx = (5, 0, 1, 11)
    z = x[:, list(idx)] + rng.normal(0, 0.1, (n, 4))
    R = 0.02 * np.eye(4)
    results = []
    for chunk in (1, 5, 36, 37, 1000):
        bank = ekf.BatchFilter(x, P, chunk=chunk, backend="numpy")
        bank.step(0.1, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, z, R, idx, q_convention="rate")
        results.append((bank.x.copy(), bank.P.copy()))
    for xs, Ps in results[1:]:
        assert_states_close(xs, results[0][0], 1e-14)
        assert_covariances_close(Ps, results[0][1], 1e-14)


def test_batch_filter_single_state_and_covariance_broadcast():
    x = np.zeros(15)
    bank = ekf.BatchFilter(x, np.eye(15), size=4)
    assert bank.size == 4 and bank.x.shape == (4, 15) and bank.P.shape == (4, 15, 15)
    with pytest.raises(ValueError):
        bank.x[0, 0] = 1.0  # read-only view of the internal buffer
    # one measurement shared by every filter equals it repeated per filter
    z, R, idx = np.array([1.0, -2.0, 0.5]), 0.1 * np.eye(3), (0, 1, 5)
    shared = bank.update(z, R, idx)
    other = ekf.BatchFilter(x, np.eye(15), size=4)
    repeated = other.update(np.tile(z, (4, 1)), np.stack([R] * 4), idx)
    np.testing.assert_allclose(bank.x, other.x, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(shared.nis, repeated.nis, rtol=1e-14)
    np.testing.assert_allclose(bank.x[:, 5], 0.5 / 1.1)  # z P / (P + R), hand-worked


def test_batch_filter_errors_leave_the_filters_unchanged():
    rng = np.random.default_rng(RNG_SEED + 23)
    n = 5
    x = random_state(rng, n, pitch_max=1.0)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    bank = ekf.BatchFilter(x, P, chunk=2, backend="numpy")
    x0, P0 = bank.x.copy(), bank.P.copy()
    Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
    idx = (0, 1, 2)
    z = x[:, :3]

    with pytest.raises(NonFiniteError) as e1:
        bank.step(
            0.1,
            Q,
            np.where(np.eye(n, 3, dtype=bool), np.nan, z),
            np.eye(3),
            idx,
            q_convention="rate",
        )
    assert e1.value.argument == "z"
    with pytest.raises(InvalidArgumentError) as e2:
        bank.step(0.1, Q, z, -np.eye(3), idx, q_convention="rate")
    assert e2.value.argument == "R"
    with pytest.raises(InvalidArgumentError) as e3:
        bank.step(-0.1, Q, z, np.eye(3), idx, q_convention="rate")
    assert e3.value.argument == "dt"
    with pytest.raises(InvalidArgumentError) as e4:
        bank.predict(0.1, Q, q_convention="per_second")  # type: ignore[arg-type]
    assert e4.value.argument == "q_convention"
    with pytest.raises(ShapeError) as e5:
        bank.update(z[:3], np.eye(3), idx)
    assert e5.value.argument == "z"
    with pytest.raises(InvalidArgumentError) as e6:
        bank.update(z, np.eye(3), (0, 1, 15))
    assert e6.value.argument == "indices"

    # a singular S in the last chunk: H P H^T + R = 0 for that filter
    P_bad = P.copy()
    P_bad[-1] = np.diag([0.0] * 3 + [1.0] * 12)
    singular = ekf.BatchFilter(x, P_bad, chunk=2, backend="numpy")
    with pytest.raises(DegenerateGeometryError) as e7:
        singular.update(z, np.zeros((3, 3)), idx)
    assert e7.value.argument == "R"
    np.testing.assert_array_equal(singular.P, P_bad)

    # gimbal lock in the last chunk
    x_lock = x.copy()
    x_lock[-1, 4] = np.pi / 2
    locked = ekf.BatchFilter(x_lock, P, chunk=2, backend="numpy")
    with pytest.raises(DegenerateGeometryError) as e8:
        locked.step(0.1, Q, z, np.eye(3), idx, q_convention="rate")
    assert e8.value.argument == "x"
    np.testing.assert_array_equal(locked.x, ekf.BatchFilter(x_lock, P).x)
    np.testing.assert_array_equal(bank.x, x0)
    np.testing.assert_array_equal(bank.P, P0)


def test_batch_filter_bad_construction():
    with pytest.raises(ShapeError) as e9:
        ekf.BatchFilter(np.zeros((3, 14)), np.eye(15))
    assert e9.value.argument == "x"
    with pytest.raises(ShapeError):
        ekf.BatchFilter(np.zeros((3, 15)), np.stack([np.eye(15)] * 4))
    with pytest.raises(ShapeError):
        ekf.BatchFilter(np.zeros(15), np.eye(15))  # no batch size anywhere
    with pytest.raises(InvalidArgumentError) as e10:
        ekf.BatchFilter(np.zeros((3, 15)), -np.eye(15))
    assert e10.value.argument == "P"
    with pytest.raises(InvalidArgumentError) as e11:
        ekf.BatchFilter(np.zeros((3, 15)), np.eye(15), chunk=0, backend="numpy")
    assert e11.value.argument == "chunk"
    with pytest.raises(NonFiniteError):
        ekf.BatchFilter(np.full((3, 15), np.nan), np.eye(15))
    for bad in (0, 2.5, True):
        with pytest.raises(InvalidArgumentError):
            ekf.BatchFilter(np.zeros(15), np.eye(15), size=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("prior", [1e10, 1e13, 1e16])
def test_joseph_form_keeps_its_digits_under_a_huge_prior(prior: float) -> None:
    """A measurement of variance r on a prior of variance p leaves p r / (p + r) (hand-worked).

    The Joseph form expanded into A P - (P H^T - L S) L^T subtracts numbers of the prior's
    size: at 1e16 it returns 0 instead of r. The factored form keeps the digits.
    """
    r = 0.05
    want = prior * r / (prior + r)
    x = np.zeros(15)
    P = np.eye(15) * prior
    z = np.array([1.0, 2.0, 3.0])
    single = ekf.update(x, P, z, np.eye(3) * r, [0, 1, 2])
    batch = ekf.update(np.stack([x, x]), np.stack([P, P]), z, np.eye(3) * r, [0, 1, 2])
    fast = ekf.BatchFilter(np.stack([x, x]), np.stack([P, P]))
    fast.update(z, np.eye(3) * r, [0, 1, 2])
    for got in (single.P[0, 0], batch.P[1, 2, 2], fast.P[0, 1, 1]):
        assert got == pytest.approx(want, rel=1e-12, abs=0)
    assert single.P[3, 3] == prior  # unmeasured entries untouched


# ------------------------------------------------------------------ package layering


def _ekf_imports() -> dict[str, set[str]]:
    """Module -> the agvloc modules it imports (at any depth of its code)."""
    import ast
    import pathlib

    root = pathlib.Path(ekf.__file__).parent
    out: dict[str, set[str]] = {}
    for path in root.rglob("*.py"):
        rel = path.relative_to(root.parent.parent).with_suffix("")
        name = ".".join(("agvloc", *rel.parts)).removesuffix(".__init__")
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
        out[name] = {m for m in found if m.startswith("agvloc.")}
    return out


def test_the_ekf_package_imports_one_way():
    """No cycle and no upward import: the engines import the model, the state and the
    interface, never BatchFilter or the registry; only the registry imports the engines;
    nothing of reference imports fixtures."""
    imports = _ekf_imports()
    assert "agvloc.reference.ekf.single" in imports["agvloc.reference.ekf.stream"]  # not vacuous
    engines = {
        f"agvloc.reference.ekf.batch.{e}" for e in ("numpy_engine", "numba_engine", "native_engine")
    }
    for module, deps in imports.items():
        assert not any(d.startswith("agvloc.fixtures") for d in deps), module
        if module in engines | {"agvloc.reference.ekf.batch.interface"}:
            assert not deps & {
                "agvloc.reference.ekf.batch.batch_filter",
                "agvloc.reference.ekf.batch.registry",
                "agvloc.reference.ekf.stream",
                "agvloc.reference.ekf.filter",
            }, module
        if module not in (
            "agvloc.reference.ekf.batch.registry",
            "agvloc.reference.ekf.batch",
            "agvloc.reference.ekf.batch.batch_filter",
        ):
            assert not deps & (engines - {"agvloc.reference.ekf.batch.numpy_engine"}), module
    # and the modules of the package form no import cycle
    graph = {m: {d for d in deps if d in imports and d != m} for m, deps in imports.items()}
    graph = {
        m: {d for d in deps if not m.startswith(d + ".") and d != "agvloc.reference.ekf"}
        for m, deps in graph.items()
    }  # a submodule's parent package is not a cycle
    state: dict[str, int] = {}

    def visit(m: str) -> None:
        state[m] = 1
        for d in graph[m]:
            assert state.get(d) != 1, f"import cycle through {m} -> {d}"
            if d not in state:
                visit(d)
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m)
