"""Random filter banks and closeness checks shared by the tests of BatchFilter's compiled
backends (tests/test_ekf_kernel.py, tests/test_ekf_backends.py, tests/test_ekf_native.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from agvloc.reference import ekf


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


def grow_case(case: tuple, n_extra: int) -> tuple:
    """A :func:`batch_cases` case with ``n_extra`` more filters (copies of the first ones),
    its per-filter arrays grown alike: batches across the engines' blocks and tiles."""
    x, P, dt, Q, q_convention, z, R, idx, gate = case
    n = x.shape[0] + n_extra
    reps = 1 + n // x.shape[0]

    def grow(a: np.ndarray, per_filter_ndim: int) -> np.ndarray:
        if a.ndim != per_filter_ndim:
            return a
        return np.concatenate([a] * reps)[:n]

    return grow(x, 2), grow(P, 3), dt, grow(Q, 3), q_convention, grow(z, 2), grow(R, 3), idx, gate


def reference_step(case: tuple) -> tuple[np.ndarray, np.ndarray, ekf.UpdateResult]:
    """The plain :func:`agvloc.reference.ekf.predict` then :func:`agvloc.reference.ekf.update` of a
    case:
    ``(x_pred, P_pred, result)``. Cases whose NIS lies within rounding of the gate (where
    either side is right) are discarded (hypothesis ``assume``)."""
    x, P, dt, Q, q_convention, z, R, idx, gate = case
    xp, Pp = ekf.predict(x, P, dt, Q, q_convention=q_convention)
    expected = ekf.update(xp, Pp, z, R, idx, gate=gate)
    if gate is not None:
        assume(np.all(np.abs(expected.nis - gate**2) > 1e-9 * gate**2))
    return xp, Pp, expected


def assert_step_matches(
    bank: ekf.BatchFilter,
    got: ekf.BatchUpdate,
    expected: ekf.UpdateResult,
    *,
    innovation_modulo_2pi: bool = False,
) -> None:
    """A bank's step against the reference's: the same gate decisions, states and
    covariances to 1e-12 relative, covariances exactly symmetric, angles in (-pi, pi],
    innovations, ``S`` and NIS. ``innovation_modulo_2pi`` compares the innovations through
    their wrapped difference (an angle at the seam may come out as pi or -pi)."""
    np.testing.assert_array_equal(got.accepted, expected.accepted)
    assert_states_close(bank.x, expected.x)
    assert_covariances_close(bank.P, expected.P)
    np.testing.assert_array_equal(bank.P, np.swapaxes(bank.P, -1, -2))
    assert np.all(np.abs(bank.x[:, 3:6]) <= np.pi)
    diff = got.innovation - expected.innovation
    if innovation_modulo_2pi:
        diff = ekf.wrap_angle(diff)
    scale = max(1.0, float(np.abs(expected.innovation).max()))
    np.testing.assert_allclose(diff, 0.0, rtol=0, atol=1e-12 * scale)
    assert_covariances_close(got.S, expected.S)
    np.testing.assert_allclose(got.nis, expected.nis, rtol=1e-9, atol=1e-12)
