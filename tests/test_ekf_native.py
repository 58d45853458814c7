"""The C++ engine (``BatchFilter(..., backend="native")``, reference/ekf_native.py and
reference/ekf_soa.cpp): what is particular to it. What every compiled backend must do
(against the reference, filterpy and hand-worked cases) is in tests/test_ekf_backends.py.

Its results must equal the numba struct-of-arrays kernel's bit for bit (the same operations
in the same order, no fused multiply-adds), at every batch size around its blocks of 8
and tiles of 128 filters, and for every measurement size (one compiled update per size).
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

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

from reference import ekf, ekf_native
from reference.errors import InvalidArgumentError

Q_RL = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE

try:
    ekf_native.library()
    NO_NATIVE = ""
except ImportError as _exc:
    NO_NATIVE = str(_exc)
needs_native = pytest.mark.skipif(bool(NO_NATIVE), reason=NO_NATIVE or "-")

try:
    import numba  # noqa: F401

    HAS_NUMBA = True
except ImportError:
    HAS_NUMBA = False


@needs_native
@settings(max_examples=40, deadline=None)
@given(case=batch_cases(), n_extra=st.sampled_from([0, 7, 8, 121, 127, 130, 300]))
def test_native_step_matches_the_reference_and_numba_bit_for_bit(case, n_extra):
    case = grow_case(case, n_extra)
    x, P, dt, Q, q_convention, z, R, idx, gate = case
    *_, expected = reference_step(case)
    native = ekf.BatchFilter(x, P, backend="native")
    got = native.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
    assert_step_matches(native, got, expected)
    if HAS_NUMBA:
        soa = ekf.BatchFilter(x, P, backend="numba-soa")
        want = soa.step(dt, Q, z, R, idx, q_convention=q_convention, gate=gate)
        np.testing.assert_array_equal(native.x, soa.x)
        np.testing.assert_array_equal(native.P, soa.P)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)


@needs_native
@pytest.mark.parametrize("m", range(1, 16))
def test_every_measurement_size_matches_the_reference(m):
    """The update is compiled once per measurement size 1..15: each one, on a batch with a
    partial last block and tile, predict + update and update alone."""
    rng = np.random.default_rng(100 + m)
    n = 137
    x = random_state(rng, n)
    P = np.stack([random_covariance(rng) for _ in range(n)])
    idx = tuple(rng.permutation(15)[:m].tolist())
    R = np.stack([random_covariance(rng, m, 0.05) for _ in range(n)])
    z = x[:, list(idx)] + rng.normal(0.0, 0.3, (n, m))
    xp, Pp = ekf.predict(x, P, 0.1, Q_RL, q_convention="rate")
    expected = ekf.update(xp, Pp, z, R, idx)
    bank = ekf.BatchFilter(x, P, backend="native")
    got = bank.step(0.1, Q_RL, z, R, idx, q_convention="rate")
    assert_states_close(bank.x, expected.x)
    assert_covariances_close(bank.P, expected.P)
    assert_covariances_close(got.S, expected.S)
    np.testing.assert_allclose(got.nis, expected.nis, rtol=1e-9)
    alone = ekf.update(x, P, z, R, idx)
    bank = ekf.BatchFilter(x, P, backend="native")
    bank.update(z, R, idx)
    assert_states_close(bank.x, alone.x)
    assert_covariances_close(bank.P, alone.P)


@needs_native
def test_concurrent_python_threads_do_not_share_work_arrays():
    """ctypes releases the GIL during the step: banks stepped from several Python threads
    at once give what they give one after the other (each thread has its workspace)."""
    rng = np.random.default_rng(31)
    cases = []
    for _ in range(4):
        n = 300
        x = random_state(rng, n)
        P = np.stack([random_covariance(rng) for _ in range(n)])
        cases.append((x, P, x[:, :3] + rng.normal(0, 0.1, (n, 3))))

    def run(case: tuple, out: list, k: int) -> None:
        x, P, z = case
        bank = ekf.BatchFilter(x, P, backend="native")
        for _ in range(20):
            bank.step(0.05, Q_RL, z, 0.01 * np.eye(3), (0, 1, 2), q_convention="rate")
        out[k] = (bank.x.copy(), bank.P.copy())

    sequential: list = [None] * 4
    for k, case in enumerate(cases):
        run(case, sequential, k)
    concurrent: list = [None] * 4
    threads = [threading.Thread(target=run, args=(c, concurrent, k)) for k, c in enumerate(cases)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(sequential, concurrent, strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


@needs_native
def test_more_than_fifteen_indices_are_refused_even_without_validation():
    bank = ekf.BatchFilter(np.zeros((3, 15)), np.eye(15), backend="native")
    idx = (*range(15), 0)
    with pytest.raises(InvalidArgumentError) as err:
        bank.update(np.zeros(16), np.eye(16), idx, validate=False)
    assert err.value.argument == "indices"


# ------------------------------------------------------------------- the build


@needs_native
def test_build_is_cached_by_source_compiler_and_processor(tmp_path):
    first = ekf_native.build(cache_dir=tmp_path)
    mtime = first.stat().st_mtime_ns
    again = ekf_native.build(cache_dir=tmp_path)
    assert again == first and again.stat().st_mtime_ns == mtime  # not rebuilt
    assert [p.name for p in tmp_path.iterdir()] == [first.name]  # no partial files left


def _fake_compiler(tmp_path: Path, body: str) -> str:
    path = tmp_path / "fake-c++"
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return str(path)


def test_a_missing_compiler_is_an_import_error_that_says_so(tmp_path):
    with pytest.raises(ImportError, match="does not run"):
        ekf_native.build(cxx=str(tmp_path / "no-such-c++"), cache_dir=tmp_path)
    code = (
        "import numpy as np\n"
        "from reference import ekf\n"
        "try:\n"
        "    ekf.BatchFilter(np.zeros((2, 15)), np.eye(15), backend='native')\n"
        "except ImportError as e:\n"
        "    print('ImportError:', e)\n"
    )
    env = dict(os.environ, PATH="/nonexistent", AGVLOC_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("CXX", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=False)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "ImportError" in out.stdout and "C++17 compiler" in out.stdout, out.stdout


def test_a_failed_compilation_reports_the_compiler_output(tmp_path):
    cxx = _fake_compiler(
        tmp_path,
        'case "$1" in --version) echo "fake 1.0";; *) echo "ekf_soa.cpp:1: error: nope" >&2;'
        " exit 1;; esac\n",
    )
    with pytest.raises(ImportError, match="error: nope"):
        ekf_native.build(cxx=cxx, cache_dir=tmp_path / "cache")
    assert list((tmp_path / "cache").iterdir()) == []  # no partial library left behind
