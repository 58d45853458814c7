"""The C++ engine under AddressSanitizer and UndefinedBehaviorSanitizer.

reference/ekf/batch/ekf_soa.cpp is compiled with ``-fsanitize=address,undefined`` and stepped, in a
Python process that preloads the sanitizer runtimes, over the inputs where an engine of blocks,
tiles and threads goes wrong: batch sizes around its vector blocks, its tiles of 128 filters, its
threshold for non-temporal stores and its threshold for threads; every measurement size 1..15 with
shared and per-filter z, R and Q; gates; huge and tiny priors; gimbal lock. Any out-of-bounds
access, use after free or undefined operation aborts the child with the sanitizer's report, which
fails the test. The child also checks every result against the numpy engine, so the sanitized build
computes what the optimized one does.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agvloc.reference.ekf.batch import native_engine as ekf_native

CXX = shutil.which("g++")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(CXX is None, reason="needs g++ and its sanitizer runtimes"),
]

#: The engine's own flags, optimization lowered so that reports point at source lines, and the
#: sanitizers on; no fused multiply-adds, as in the real build.
SANITIZER_FLAGS = [
    "-std=c++17",
    "-O1",
    "-g",
    "-fno-omit-frame-pointer",
    "-march=native",
    "-ffp-contract=off",
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
    "-fPIC",
    "-shared",
    "-pthread",
]

CHILD = r"""
import ctypes, sys
import numpy as np
from agvloc.reference import ekf
from agvloc.reference.ekf.batch import native_engine as ekf_native
from agvloc.reference.errors import DegenerateGeometryError

lib = ctypes.CDLL(sys.argv[1])
ekf_native._declare(lib)
ekf_native._library = lib  # every native step below runs the sanitized build

rng = np.random.default_rng(20261217)
Q = ekf.ROBOT_LOCALIZATION_PROCESS_NOISE
lanes = int(lib.agvloc_ekf_soa_lanes())
tile = int(lib.agvloc_ekf_soa_tile())
sizes = sorted({1, 2, lanes - 1, lanes, lanes + 1, 2 * lanes + 1, tile - 1, tile, tile + 1,
                2 * tile + 3, ekf_native.PARALLEL_MINIMUM + 1, 4097} - {0})

def state(n, pitch=1.3):
    x = rng.normal(0.0, 1.0, (n, 15))
    x[:, 0:3] *= 20.0
    x[:, 3] = rng.uniform(-np.pi, np.pi, n)
    x[:, 4] = rng.uniform(-pitch, pitch, n)
    x[:, 5] = rng.uniform(-np.pi, np.pi, n)
    return x

def covariance(n, scale=0.1):
    A = rng.normal(0.0, 1.0, (n, 15, 15))
    return scale * (A @ A.transpose(0, 2, 1) / 15 + 0.1 * np.eye(15))

def both(x, P, action):
    native = ekf.BatchFilter(x, P, backend="native")
    plain = ekf.BatchFilter(x, P, backend="numpy")
    out = [action(native), action(plain)]
    for a, b in ((native.x, plain.x), (native.P, plain.P)):
        scale = max(1.0, float(np.max(np.abs(b))))
        assert np.max(np.abs(a - b)) <= 1e-9 * scale, np.max(np.abs(a - b))
    return out

steps = 0
for n in sizes:
    for m in (1, 3, 6, 15) if n > 300 else range(1, 16):
        idx = sorted(rng.choice(15, m, replace=False).tolist())
        per_filter = bool(rng.integers(2))
        z = rng.normal(0.0, 1.0, (n, m) if per_filter else (m,))
        R = 0.01 * np.eye(m) + np.zeros((n, m, m) if per_filter else (m, m))
        Qn = Q + np.zeros((n, 15, 15)) if rng.integers(2) else Q
        gate = [None, 3.0][int(rng.integers(2))]
        x, P = state(n), covariance(n)
        both(x, P, lambda b: b.step(0.05, Qn, z, R, idx, q_convention="rate", gate=gate))
        both(x, P, lambda b: b.predict(0.05, Q, q_convention="per_step"))
        both(x, P, lambda b: b.update(z, R, idx, gate=gate))
        steps += 3
# Priors far from unit scale: huge (1e16) and tiny (1e-300).
for scale in (1e16, 1e-300):
    n = 2 * tile + 3
    x, P = state(n), covariance(n, scale)
    both(x, P, lambda b: b.step(0.05, Q, np.zeros(6), 0.01 * np.eye(6), [0, 1, 2, 3, 4, 5],
                                q_convention="rate"))
    steps += 1
# Gimbal lock in the last, partial block: a typed error, not a wild write.
x, P = state(2 * lanes + 1), covariance(2 * lanes + 1)
x[-1, 4] = np.pi / 2
try:
    ekf.BatchFilter(x, P, backend="native").predict(0.05, Q, q_convention="rate")
except DegenerateGeometryError:
    pass
else:
    raise AssertionError("gimbal lock was not reported")
print(f"sanitized steps: {steps}, sizes {sizes}")
"""


def _runtime(name: str) -> str:
    assert CXX is not None
    path = subprocess.run(
        [CXX, f"-print-file-name={name}"], capture_output=True, text=True, check=True
    ).stdout.strip()
    if not os.path.isabs(path) or not os.path.exists(path):
        pytest.skip(f"{name} is not installed with {CXX}")
    return os.path.realpath(path)


def test_engine_is_clean_under_address_and_undefined_behaviour_sanitizers(tmp_path: Path) -> None:
    assert CXX is not None
    lib = tmp_path / "ekf_soa_sanitized.so"
    build = subprocess.run(
        [CXX, *SANITIZER_FLAGS, "-o", str(lib), str(ekf_native.SOURCE)],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    env = dict(os.environ)
    env["LD_PRELOAD"] = f"{_runtime('libasan.so')}:{_runtime('libubsan.so')}"
    # Python itself is not instrumented: its allocations at exit are not leaks of the engine.
    env["ASAN_OPTIONS"] = "detect_leaks=0:abort_on_error=1"
    env["UBSAN_OPTIONS"] = "print_stacktrace=1:halt_on_error=1"
    env["OPENBLAS_NUM_THREADS"] = "1"
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(lib)],
        capture_output=True,
        text=True,
        timeout=1200,
        env=env,
        check=False,
    )
    report = out.stderr[-6000:]
    assert "AddressSanitizer" not in out.stderr and "runtime error" not in out.stderr, report
    assert out.returncode == 0, report
    assert "sanitized steps:" in out.stdout, out.stdout[-2000:]
