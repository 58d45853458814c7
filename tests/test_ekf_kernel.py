"""The compiled EKF step (``BatchFilter(..., backend="numba")``, reference/ekf_kernel.py).

Checked against the plain :func:`reference.ekf.predict` / :func:`reference.ekf.update` (the
reference form, itself checked against filterpy, scipy and finite differences in
tests/test_ekf.py), against the numpy fast path of :class:`reference.ekf.BatchFilter`, and
directly against filterpy's EKF over several steps. Skipped when numba is not installed,
except the tests that the package works without it.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from reference import ekf
from reference.errors import DegenerateGeometryError, InvalidArgumentError, ShapeError

Q_RL = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE


def random_state(rng: np.random.Generator, n: int, pitch_max: float = 1.3) -> np.ndarray:
    x = rng.normal(0.0, 1.0, (n, 15))
    x[:, 0:3] *= 20.0
    x[:, 3] = rng.uniform(-np.pi, np.pi, n)
    x[:, 4] = rng.uniform(-pitch_max, pitch_max, n)
    x[:, 5] = rng.uniform(-np.pi, np.pi, n)
    x[:, 6:] *= 0.5
    return x


def random_covariance(rng: np.random.Generator, n: int = 15, scale: float = 0.1) -> np.ndarray:
    A = rng.normal(0.0, 1.0, (n, n))
    return scale * (A @ A.T / n + 0.1 * np.eye(n))


def assert_states_close(actual: np.ndarray, expected: np.ndarray, rtol: float = 1e-12) -> None:
    """Equal to ``rtol`` of the states' scale; angles through their wrapped difference."""
    diff = actual - expected
    diff[..., 3:6] = ekf.wrap_angle(diff[..., 3:6])
    scale = max(1.0, float(np.abs(expected).max()))
    assert float(np.abs(diff).max()) <= rtol * scale, float(np.abs(diff).max())


def assert_covariances_close(actual: np.ndarray, expected: np.ndarray, rtol: float = 1e-12):
    """Equal to ``rtol`` of each matrix's largest entry."""
    scale = np.abs(expected).max(axis=(-2, -1), keepdims=True)
    err = np.abs(actual - expected) / scale
    assert float(err.max()) <= rtol, float(err.max())


# ------------------------------------------------------------ works without numba


def test_reference_ekf_imports_and_runs_without_numba():
    """numba is optional: with it made unimportable, reference.ekf and the numpy backend
    work, and asking for the compiled backend is a clear ImportError."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from reference import ekf\n"
        "bank = ekf.BatchFilter(np.zeros((3, 15)), np.eye(15))\n"
        "bank.step(0.1, ekf.ROBOT_LOCALIZATION_PROCESS_NOISE, np.zeros(3), np.eye(3),"
        " (0, 1, 2), q_convention='rate')\n"
        "try:\n"
        "    ekf.BatchFilter(np.zeros((3, 15)), np.eye(15), backend='numba')\n"
        "except ImportError as e:\n"
        "    assert 'numba' in str(e), e\n"
        "    print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_unknown_backend_is_a_typed_error():
    with pytest.raises(InvalidArgumentError) as err:
        ekf.BatchFilter(np.zeros((2, 15)), np.eye(15), backend="cuda")  # type: ignore[arg-type]
    assert err.value.argument == "backend"


# ------------------------------------------------------------------ compiled backend

numba = pytest.importorskip("numba")
ekf_kernel = pytest.importorskip("reference.ekf_kernel")

#: The compiled backends: one fused scalar kernel per filter, and the struct-of-arrays
#: kernels vectorized across filters.
COMPILED = pytest.mark.parametrize("backend", ["numba", "numba-soa"])


@st.composite
def batch_cases(draw):
    """A random batch, model step and measurement: angles anywhere (wrapping), any subset
    of entries in any order, shared or per-filter Q, z and R, both Q conventions, gates."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, 20))
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng, 15, float(10 ** rng.uniform(-4, 1))) for _ in range(n)])
    dt = draw(st.sampled_from([0.0, 1 / 15, 0.4]))
    q_convention = draw(st.sampled_from(["rate", "per_step"]))
    Q = random_covariance(rng, 15, 0.01)
    if draw(st.booleans()):
        Q = np.stack([random_covariance(rng, 15, 0.01) for _ in range(n)])
    idx = tuple(draw(st.permutations(range(15)))[: draw(st.integers(1, 15))])
    m = len(idx)
    R = random_covariance(rng, m, 0.05)
    if draw(st.booleans()):
        R = np.stack([random_covariance(rng, m, 0.05) for _ in range(n)])
    z = x[:, list(idx)] + rng.normal(0.0, 0.5, (n, m))
    for j, i in enumerate(idx):  # angle measurements across the +-pi seam
        if i in ekf.ANGLE_INDICES:
            z[:, j] = ekf.wrap_angle(z[:, j] + np.pi)
    if draw(st.booleans()):
        z = z[0]  # one measurement shared by every filter
    gate = draw(st.sampled_from([None, 2.0, 5.0]))
    return x, P, dt, Q, q_convention, z, R, idx, gate


@settings(max_examples=60, deadline=None)
@given(case=batch_cases())
def test_compiled_step_matches_predict_and_update(case):
    x, P, dt, Q, q_convention, z, R, idx, gate = case
    xp, Pp = ekf.predict(x, P, dt, Q, q_convention=q_convention)
    expected = ekf.update(xp, Pp, z, R, idx, gate=gate)
    if gate is not None:  # a NIS within rounding of the gate may fall on either side
        assume(np.all(np.abs(expected.nis - gate**2) > 1e-9 * gate**2))

    bank = ekf.BatchFilter(x, P, backend="numba")
    got = bank.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
    np.testing.assert_array_equal(got.accepted, expected.accepted)
    assert_states_close(bank.x, expected.x)
    assert_covariances_close(bank.P, expected.P)
    np.testing.assert_array_equal(bank.P, np.swapaxes(bank.P, -1, -2))
    assert np.all(np.abs(bank.x[:, 3:6]) <= np.pi)
    scale = max(1.0, float(np.abs(expected.innovation).max()))
    np.testing.assert_allclose(got.innovation, expected.innovation, rtol=0, atol=1e-12 * scale)
    assert_covariances_close(got.S, expected.S)
    np.testing.assert_allclose(got.nis, expected.nis, rtol=1e-9, atol=1e-12)

    # the numpy fast path on the same case
    numpy_bank = ekf.BatchFilter(x, P)
    numpy_got = numpy_bank.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
    np.testing.assert_array_equal(got.accepted, numpy_got.accepted)
    assert_states_close(bank.x, numpy_bank.x)
    assert_covariances_close(bank.P, numpy_bank.P)

    # separate predict and update calls
    bank = ekf.BatchFilter(x, P, backend="numba")
    bank.predict(dt, Q, q_convention=q_convention)
    assert_states_close(bank.x, xp)
    assert_covariances_close(bank.P, Pp)
    np.testing.assert_array_equal(bank.P, np.swapaxes(bank.P, -1, -2))
    got2 = bank.update(z, R, idx, gate=gate)
    np.testing.assert_array_equal(got2.accepted, expected.accepted)
    assert_states_close(bank.x, expected.x)
    assert_covariances_close(bank.P, expected.P)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 700))
def test_threaded_kernel_equals_serial_kernel_bit_for_bit(seed, n):
    """The filters are independent: spreading blocks over threads changes nothing."""
    rng = np.random.default_rng(seed)
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(min(n, 7))] * (n // 7 + 1))[:n].copy()
    idx = (5, 0, 1, 11)
    z = x[:, list(idx)] + rng.normal(0.0, 0.3, (n, 4))
    outs = []
    for parallel in (False, True):
        x_out, P_out = np.empty_like(x), np.empty_like(P)
        res = ekf_kernel.run(x, P, x_out, P_out, 0.1, Q_RL, 0.1, (z, 0.02 * np.eye(4), idx, 3.0),
                             parallel=parallel)  # fmt: skip
        outs.append((x_out, P_out, res))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    for a, b in zip(outs[0][2], outs[1][2], strict=True):
        np.testing.assert_array_equal(a, b)


@COMPILED
def test_yaw_seam_innovation_and_state_are_wrapped(backend):
    """Hand-worked: yaw 179 deg measured as -179 deg is a +2 deg innovation, and the
    corrected yaw crosses the seam to (-pi, pi]; equal variances halve it."""
    x = np.zeros((2, 15))
    x[:, 5] = np.deg2rad(179.0)
    P = np.eye(15)
    z = np.array([[np.deg2rad(-179.0)], [np.deg2rad(179.0)]])
    bank = ekf.BatchFilter(x, P, backend=backend)
    res = bank.update(z, np.eye(1), (5,))
    np.testing.assert_allclose(res.innovation[:, 0], [np.deg2rad(2.0), 0.0], atol=1e-15)
    np.testing.assert_allclose(bank.x[0, 5], np.deg2rad(180.0), atol=1e-15)  # 179 + 2/2
    np.testing.assert_allclose(res.nis, [np.deg2rad(2.0) ** 2 / 2.0, 0.0], atol=1e-15)
    # one step further past the seam: -179.x deg, never +180.x deg
    res = bank.update(np.full((2, 1), np.deg2rad(-178.0)), np.eye(1), (5,))
    assert -np.pi < bank.x[0, 5] < -np.deg2rad(179.0)


@COMPILED
def test_rejected_filters_keep_the_prediction(backend):
    rng = np.random.default_rng(7)
    n = 6
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    idx = ekf.MEASUREMENT_INDICES["wifi_position"]
    z = x[:, list(idx)].copy()
    z[::2] += 100.0  # every other measurement far outside a 3-sigma gate
    bank = ekf.BatchFilter(x, P, backend=backend)
    res = bank.step(0.1, Q_RL, z, 0.01 * np.eye(3), idx, q_convention="rate", gate=3.0)
    np.testing.assert_array_equal(res.accepted, [False, True] * 3)
    xp, Pp = ekf.predict(x, P, 0.1, Q_RL, q_convention="rate")
    assert_states_close(bank.x[::2], xp[::2])
    assert_covariances_close(bank.P[::2], Pp[::2])
    assert np.all(res.nis[::2] >= 9.0) and np.all(res.nis[1::2] < 9.0)


@COMPILED
def test_compiled_backend_matches_filterpy_over_steps(backend):
    """Independent check: filterpy's EKF given the same model, five steps, three filters."""
    rng = np.random.default_rng(11)
    n, dt = 3, 1 / 15
    idx = ekf.MEASUREMENT_INDICES["marker_pose"]
    H = np.zeros((6, 15))
    H[np.arange(6), list(idx)] = 1.0
    R = np.diag([0.02, 0.02, 0.01, 1e-3, 1e-3, 2e-3])
    x = random_state(rng, n)
    x[:, 3:6] = rng.uniform(-0.5, 0.5, (n, 3))  # away from the seam: filterpy subtracts plainly
    x[:, 6:] *= 0.4
    P = np.stack([random_covariance(rng) for _ in range(n)])
    bank = ekf.BatchFilter(x, P, backend=backend)
    peers = []
    for i in range(n):
        kf = ExtendedKalmanFilter(dim_x=15, dim_z=6)
        kf.x, kf.P, kf.Q = x[i].copy()[:, None], P[i].copy(), Q_RL * dt
        peers.append(kf)
    for _ in range(5):
        z = bank.x[:, list(idx)] + rng.normal(0, 0.05, (n, 6))
        for i, kf in enumerate(peers):
            kf.F = ekf.transition_jacobian(kf.x[:, 0], dt)
            kf.x = ekf.transition(kf.x[:, 0], dt)[:, None]
            kf.P = kf.F @ kf.P @ kf.F.T + kf.Q
            kf.update(z[i][:, None], lambda s: H, lambda s: H @ s, R=R)
        bank.step(dt, Q_RL, z, R, idx, q_convention="rate")
    for i, kf in enumerate(peers):
        np.testing.assert_allclose(bank.x[i], kf.x[:, 0], atol=1e-10)
        np.testing.assert_allclose(bank.P[i], kf.P, atol=1e-10)


@COMPILED
def test_errors_leave_the_filters_unchanged(backend):
    rng = np.random.default_rng(13)
    n = 5
    x = random_state(rng, n, pitch_max=1.0)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    idx = (0, 1, 2)
    z = x[:, :3]

    # a singular S in the last filter: H P H^T + R = 0 there
    P_bad = P.copy()
    P_bad[-1] = np.diag([0.0] * 3 + [1.0] * 12)
    singular = ekf.BatchFilter(x, P_bad, backend=backend)
    with pytest.raises(DegenerateGeometryError) as e1:
        singular.update(z, np.zeros((3, 3)), idx)
    assert e1.value.argument == "R" and "filter 4" in str(e1.value)
    np.testing.assert_array_equal(singular.P, P_bad)

    # gimbal lock in the last filter
    x_lock = x.copy()
    x_lock[-1, 4] = np.pi / 2
    locked = ekf.BatchFilter(x_lock, P, backend=backend)
    before = locked.x.copy()
    with pytest.raises(DegenerateGeometryError) as e2:
        locked.step(0.1, Q_RL, z, np.eye(3), idx, q_convention="rate")
    assert e2.value.argument == "x"
    np.testing.assert_array_equal(locked.x, before)
    np.testing.assert_array_equal(locked.P, P)
    with pytest.raises(DegenerateGeometryError):
        locked.predict(0.1, Q_RL, q_convention="per_step")

    # validated input errors are those of the numpy backend
    bank = ekf.BatchFilter(x, P, backend=backend)
    with pytest.raises(InvalidArgumentError) as e3:
        bank.step(0.1, Q_RL, z, -np.eye(3), idx, q_convention="rate")
    assert e3.value.argument == "R"
    with pytest.raises(InvalidArgumentError) as e4:
        bank.step(-0.1, Q_RL, z, np.eye(3), idx, q_convention="rate")
    assert e4.value.argument == "dt"
    np.testing.assert_array_equal(bank.x, ekf.BatchFilter(x, P).x)


@COMPILED
def test_shapes_and_indices_are_checked_even_without_validation(backend):
    """The compiled loop does not bounds-check, so validate=False must not reach it with
    arrays that do not fit."""
    rng = np.random.default_rng(17)
    n = 4
    x = random_state(rng, n)
    bank = ekf.BatchFilter(x, np.eye(15), backend=backend)
    idx = (0, 1, 2)
    with pytest.raises(ShapeError) as e1:
        bank.step(0.1, np.eye(14), x[:, :3], np.eye(3), idx, q_convention="rate", validate=False)
    assert e1.value.argument == "Q"
    with pytest.raises(ShapeError) as e2:
        bank.step(0.1, Q_RL, x[:3, :3], np.eye(3), idx, q_convention="rate", validate=False)
    assert e2.value.argument == "z"
    with pytest.raises(ShapeError) as e3:
        bank.step(0.1, Q_RL, x[:, :3], np.eye(2), idx, q_convention="rate", validate=False)
    assert e3.value.argument == "R"
    with pytest.raises(InvalidArgumentError) as e4:
        bank.update(x[:, :3], np.eye(3), (0, 1, 15), validate=False)
    assert e4.value.argument == "indices"
    np.testing.assert_array_equal(bank.x, ekf.BatchFilter(x, np.eye(15)).x)


def test_kernel_refuses_overlapping_output_buffers():
    x, P = np.zeros((2, 15)), np.stack([np.eye(15)] * 2)
    with pytest.raises(InvalidArgumentError) as err:
        ekf_kernel.run(x, P, x, np.empty_like(P), 0.1, Q_RL, 1.0, None)
    assert err.value.argument == "out"


def test_kernel_constants_are_the_reference_constants():
    assert ekf_kernel._N == ekf.STATE_SIZE
    assert ekf_kernel._PITCH_TOLERANCE == ekf.PITCH_SINGULARITY_TOLERANCE
    # the sparsity pattern covers every entry the reference Jacobian can make non-zero
    rng = np.random.default_rng(19)
    F = ekf.transition_jacobian(random_state(rng, 50), 0.3)
    nonzero = np.any(F != 0.0, axis=0)
    for i in range(15):
        cols = set(ekf_kernel._F_COLUMNS[i, : ekf_kernel._F_COUNT[i]].tolist())
        assert set(np.flatnonzero(nonzero[i]).tolist()) <= cols, i


@COMPILED
def test_initial_covariance_is_stored_symmetrized(backend):
    """The compiled prediction computes one triangle of F P F^T, so the bank stores
    (P + P^T)/2; the reference's prediction symmetrizes the same way, so a P symmetric only
    to rounding (validated to 1e-9) gives the reference's step."""
    rng = np.random.default_rng(23)
    n = 4
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    P_skew = P + 1e-11 * rng.normal(size=P.shape)  # accepted: symmetric to 1e-9
    bank = ekf.BatchFilter(x, P_skew, backend=backend)
    np.testing.assert_array_equal(bank.P, np.swapaxes(bank.P, -1, -2))
    np.testing.assert_allclose(bank.P, 0.5 * (P_skew + np.swapaxes(P_skew, -1, -2)), rtol=1e-15)
    bank.predict(0.2, Q_RL, q_convention="rate")
    xp, Pp = ekf.predict(x, P_skew, 0.2, Q_RL, q_convention="rate")
    assert_states_close(bank.x, xp)
    assert_covariances_close(bank.P, Pp)


# ------------------------------------------------------- struct-of-arrays backend


@settings(max_examples=40, deadline=None)
@given(case=batch_cases(), n_extra=st.sampled_from([0, 63, 64, 130]))
def test_soa_step_matches_predict_and_update_and_the_scalar_kernel(case, n_extra):
    """The struct-of-arrays backend against the plain reference (1e-12 relative) and
    against the scalar kernel bit for bit (same operations in the same order per lane).
    ``n_extra`` more filters (copies) make batches of one, several and partial blocks."""
    x, P, dt, Q, q_convention, z, R, idx, gate = case
    if n_extra:
        reps = 1 + n_extra // x.shape[0]
        x, P = np.concatenate([x] * reps)[: x.shape[0] + n_extra], np.concatenate([P] * reps)
        P = P[: x.shape[0]]
        grow = [z, R, Q]
        for k, a in enumerate(grow):
            if a.ndim == (2 if a is z else 3) and a.shape[0] != x.shape[0]:
                grow[k] = np.concatenate([a] * reps)[: x.shape[0]]
        z, R, Q = grow
    xp, Pp = ekf.predict(x, P, dt, Q, q_convention=q_convention)
    expected = ekf.update(xp, Pp, z, R, idx, gate=gate)
    if gate is not None:
        assume(np.all(np.abs(expected.nis - gate**2) > 1e-9 * gate**2))

    soa = ekf.BatchFilter(x, P, backend="numba-soa")
    got = soa.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
    np.testing.assert_array_equal(got.accepted, expected.accepted)
    assert_states_close(soa.x, expected.x)
    assert_covariances_close(soa.P, expected.P)
    np.testing.assert_array_equal(soa.P, np.swapaxes(soa.P, -1, -2))
    assert np.all(np.abs(soa.x[:, 3:6]) <= np.pi)
    scale = max(1.0, float(np.abs(expected.innovation).max()))
    np.testing.assert_allclose(got.innovation, expected.innovation, rtol=0, atol=1e-12 * scale)
    assert_covariances_close(got.S, expected.S)
    np.testing.assert_allclose(got.nis, expected.nis, rtol=1e-9, atol=1e-12)

    scalar = ekf.BatchFilter(x, P, backend="numba")
    want = scalar.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
    np.testing.assert_array_equal(soa.x, scalar.x)
    np.testing.assert_array_equal(soa.P, scalar.P)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)

    # separate predict and update calls
    soa = ekf.BatchFilter(x, P, backend="numba-soa")
    soa.predict(dt, Q, q_convention=q_convention)
    assert_states_close(soa.x, xp)
    assert_covariances_close(soa.P, Pp)
    got2 = soa.update(z, R, idx, gate=gate)
    np.testing.assert_array_equal(got2.accepted, expected.accepted)
    assert_states_close(soa.x, expected.x)
    assert_covariances_close(soa.P, expected.P)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 700))
def test_soa_threaded_kernel_equals_serial_kernel_bit_for_bit(seed, n):
    rng = np.random.default_rng(seed)
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(min(n, 7))] * (n // 7 + 1))[:n]
    idx = (5, 0, 1, 11)
    z = x[:, list(idx)] + rng.normal(0.0, 0.3, (n, 4))
    outs = []
    for parallel in (False, True):
        xi, Pi = ekf_kernel.soa_layout(n)
        xi[:], Pi[:] = x, P
        x_out, P_out = ekf_kernel.soa_layout(n)
        res = ekf_kernel.run_soa(xi, Pi, x_out, P_out, 0.1, Q_RL, 0.1,
                                 (z, 0.02 * np.eye(4), idx, 3.0), parallel=parallel)  # fmt: skip
        outs.append((x_out, P_out, res))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    for a, b in zip(outs[0][2], outs[1][2], strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("prior", [1e10, 1e13, 1e16])
def test_soa_joseph_form_keeps_its_digits_under_a_huge_prior(prior):
    """Hand-worked: a measurement of variance r on a prior of variance p leaves
    p r / (p + r); the expanded Joseph form would return 0 at 1e16."""
    r = 0.05
    want = prior * r / (prior + r)
    n = 130  # a full block of 128 and a partial one
    bank = ekf.BatchFilter(np.zeros((n, 15)), np.eye(15) * prior, backend="numba-soa")
    bank.update(np.array([1.0, 2.0, 3.0]), np.eye(3) * r, [2, 0, 1])
    for i in range(3):
        np.testing.assert_allclose(bank.P[:, i, i], want, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(bank.P[:, 3, 3], prior)  # unmeasured entries untouched
    np.testing.assert_allclose(bank.x[:, 0], 2.0 * prior / (prior + r), rtol=1e-12)


def test_soa_layout_is_struct_of_arrays_with_read_only_views():
    n = 5
    rng = np.random.default_rng(29)
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    bank = ekf.BatchFilter(x, P, backend="numba-soa")
    assert bank.x.T.flags.c_contiguous and bank.x.T.shape == (15, n)
    assert bank.P.transpose(1, 2, 0).flags.c_contiguous
    assert not bank.x.flags.writeable and not bank.P.flags.writeable
    np.testing.assert_array_equal(bank.x, ekf.BatchFilter(x, P, backend="numba").x)
    res = bank.update(x[:, :3], np.eye(3), (0, 1, 2))
    assert res.innovation.shape == (n, 3) and res.S.shape == (n, 3, 3)
    with pytest.raises(ShapeError) as err:  # the engine takes only struct-of-arrays views
        ekf_kernel.run_soa(x, P, *ekf_kernel.soa_layout(n), 0.1, Q_RL, 1.0, None)
    assert err.value.argument == "x"


def test_soa_gimbal_lock_is_reported_before_a_singular_s():
    """A filter both at gimbal lock and with a singular S reports the gimbal lock (as the
    scalar kernel, which stops at the first failure)."""
    x = np.zeros((3, 15))
    x[1, 4] = np.pi / 2
    P = np.stack([np.eye(15)] * 3)
    P[1, :3, :3] = 0.0
    bank = ekf.BatchFilter(x, P, backend="numba-soa")
    with pytest.raises(DegenerateGeometryError) as err:
        bank.step(0.0, np.zeros((15, 15)), np.zeros(3), np.zeros((3, 3)), (0, 1, 2),
                  q_convention="per_step")  # fmt: skip
    assert err.value.argument == "x" and "filter 1" in str(err.value)


_ASM_SCRIPT = """
import re, numpy as np
from reference import ekf, ekf_kernel as k
rng = np.random.default_rng(0)
bank = ekf.BatchFilter(np.zeros((70, 15)), np.eye(15), backend="numba-soa")
bank.step(0.1, np.eye(15), np.zeros(6), np.eye(6), (0, 1, 2, 3, 4, 5), q_convention="rate")
for f in (k._soa_predict_covariance, k._soa_update):
    asm = "\\n".join(f.inspect_asm().values())
    print(f.__name__, len(re.findall(r"v(mul|add|sub)pd\\s[^\\n]*%[yz]mm", asm)))
"""


@pytest.mark.slow
def test_soa_kernels_are_vectorized(tmp_path):
    """The point of the layout: LLVM's loop vectorizer emits packed double instructions on
    ymm/zmm registers for the covariance arithmetic (compiled afresh in a subprocess, as
    numba does not disassemble cached code; ~30 s)."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", _ASM_SCRIPT], capture_output=True, text=True, env=env,
        timeout=600, check=True,
    ).stdout  # fmt: skip
    counts = dict(line.split() for line in out.strip().splitlines())
    # measured with numba 0.68 on AVX-512 hardware (256-bit ymm preferred), B = 64: 416 and 1056
    assert int(counts["_soa_predict_covariance"]) >= 200, out
    assert int(counts["_soa_update"]) >= 500, out
