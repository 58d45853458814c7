"""The numba kernels (``BatchFilter(..., backend="numba")`` and ``"numba-soa"``,
reference/ekf/batch/numba_engine.py): what is particular to them. What every compiled backend
must do (against the reference, filterpy and hand-worked cases) is in tests/test_ekf_backends.py.
Skipped when numba is not installed, except the tests that the package works without it.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from ekf_cases import (
    assert_covariances_close,
    assert_states_close,
    assert_step_matches,
    batch_cases,
    grow_case,
    random_covariance,
    random_state,
    reference_step,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from agvloc.reference import ekf
from agvloc.reference.ekf.batch.interface import PredictInputs, StateBuffers
from agvloc.reference.errors import InvalidArgumentError, ShapeError

Q_RL = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE


# ------------------------------------------------------------ works without numba


def test_reference_ekf_imports_and_runs_without_numba():
    """numba is optional: with it made unimportable, agvloc.reference.ekf and the numpy backend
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
ekf_kernel = pytest.importorskip("agvloc.reference.ekf.batch.numba_engine")


def test_kernel_refuses_overlapping_output_buffers():
    x, P = np.zeros((2, 15)), np.stack([np.eye(15)] * 2)
    with pytest.raises(InvalidArgumentError) as err:
        ekf_kernel.run(StateBuffers(x, P, x, np.empty_like(P)), PredictInputs(0.1, Q_RL), None)
    assert err.value.argument == "x_out"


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


# ------------------------------------------------------- struct-of-arrays backend


@settings(max_examples=40, deadline=None)
@given(case=batch_cases(), n_extra=st.sampled_from([0, 63, 64, 130]))
def test_soa_step_matches_predict_and_update_and_the_scalar_kernel(case, n_extra):
    """The struct-of-arrays backend against the plain reference (1e-12 relative) and
    against the scalar kernel bit for bit (same operations in the same order per lane).
    ``n_extra`` more filters (copies) make batches of one, several and partial blocks."""
    case = grow_case(case, n_extra)
    x, P, dt, Q, q_convention, z, R, idx, gate = case
    xp, Pp, expected = reference_step(case)
    soa = ekf.BatchFilter(x, P, backend="numba-soa")
    got = soa.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
    assert_step_matches(soa, got, expected)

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
        buffers = StateBuffers(x, P, *ekf_kernel.soa_layout(n))
        ekf_kernel.run_soa(buffers, PredictInputs(0.1, Q_RL), None)
    assert err.value.argument == "x"


_ASM_SCRIPT = """
import re, numpy as np
from agvloc.reference import ekf
from agvloc.reference.ekf.batch import numba_engine as k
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
        [sys.executable, "-c", _ASM_SCRIPT],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=True,
    ).stdout
    counts = dict(line.split() for line in out.strip().splitlines())
    # measured with numba 0.68 on AVX-512 hardware (256-bit ymm preferred), B = 64: 416 and 1056
    assert int(counts["_soa_predict_covariance"]) >= 200, out
    assert int(counts["_soa_update"]) >= 500, out
