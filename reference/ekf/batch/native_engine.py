"""The batched EKF step compiled from C++: ``BatchFilter(..., backend="native")``, the
engine that ``backend="auto"`` (the default) picks when a C++ compiler works.

The same filter as :func:`agvloc.reference.ekf.predict` and :func:`agvloc.reference.ekf.update`
(thesis ch. 6, eqs 6.5-6.11, with the departures documented in :mod:`agvloc.reference.ekf.filter`
and :mod:`agvloc.reference.ekf.model`), in the struct-of-arrays layout of
:mod:`agvloc.reference.ekf.batch.interface`, from the C++17 source ``ekf_soa.cpp`` beside this
module. It is the numba struct-of-arrays kernel of :mod:`agvloc.reference.ekf.batch.numba_engine`
(``backend="numba-soa"``) written with explicit vectors of filters (GCC/Clang vector extensions; as
many filters per vector as one register of the target holds: 8 with AVX-512, 4 with AVX2, 2
otherwise): the same operations in the same order per filter, no fused multiply-adds, so the results
equal the numba kernels' bit for bit (tested). How fast it is, how long it takes to build, and why
it is written so: ``docs/performance.md``.

Built on first use with the machine's C++ compiler (``$CXX``, else ``g++``, else
``clang++``) and ``-O3 -march=native`` into a cache directory (``$AGVLOC_CACHE_DIR``, else
``$XDG_CACHE_HOME/agvloc``, else ``~/.cache/agvloc``), under a name that hashes the source,
the compiler, the flags and the processor, so a changed source or another machine builds
afresh (a few seconds). Without a compiler, asking for the backend raises ``ImportError``.
The library is called through :mod:`ctypes`, which releases the GIL during the call.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

from agvloc.reference.ekf.batch.interface import (
    GIMBAL_LOCK,
    NOT_POSITIVE_DEFINITE,
    OK,
    PARALLEL_MINIMUM,
    BatchUpdate,
    PredictInputs,
    StateBuffers,
    UpdateInputs,
    prepare,
    raise_status,
    soa_layout,
)
from agvloc.reference.ekf.state import PITCH_SINGULARITY_TOLERANCE

__all__ = [
    "GIMBAL_LOCK",
    "NOT_POSITIVE_DEFINITE",
    "OK",
    "PARALLEL_MINIMUM",
    "SOURCE",
    "NativeEngine",
    "available_threads",
    "build",
    "library",
    "run_soa",
    "soa_layout",
]

#: The C++ source of the kernel.
SOURCE = Path(__file__).with_name("ekf_soa.cpp")
#: The interface version the library must report (``agvloc_ekf_soa_version``).
INTERFACE_VERSION = 1
#: Compiler flags. ``-ffp-contract=off``: no fused multiply-add, each operation rounded as
#: IEEE says (as the numba kernels' ``fastmath=False``). ``-fno-math-errno``: lets sqrt be
#: vectorized; it changes no result.
FLAGS = (
    "-std=c++17",
    "-O3",
    "-march=native",
    "-ffp-contract=off",
    "-fno-math-errno",
    "-fPIC",
    "-shared",
    "-pthread",
)

_lock = threading.Lock()
_library: ctypes.CDLL | None = None
_workspaces = threading.local()


def _compiler() -> str:
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("clang++")
    if not cxx:
        raise ImportError(
            "BatchFilter(backend='native') needs a C++17 compiler (g++ or clang++, or $CXX) "
            "to build reference/ekf/batch/ekf_soa.cpp; backend='numpy' works without one"
        )
    return cxx


def _cache_dir() -> Path:
    if os.environ.get("AGVLOC_CACHE_DIR"):
        return Path(os.environ["AGVLOC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "agvloc"


def _processor() -> str:
    """What ``-march=native`` depends on: the processor's model and feature flags."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() + platform.machine()
    keep = [ln for ln in info.splitlines() if ln.startswith(("model name", "flags"))]
    return "\n".join(sorted(set(keep))) + platform.machine()


def build(
    cxx: str | None = None, cache_dir: Path | None = None, source: Path | None = None
) -> Path:
    """Compile ``source`` (default :data:`SOURCE`) with :data:`FLAGS`, if it is not already
    in the cache, and return the library's path. The cache key hashes the source's text,
    the compiler's ``--version``, the flags and the processor (:func:`_processor`).

    Raises ``ImportError`` (no compiler, or the compilation failed, with its output).
    Not from the thesis: the build of the engine."""
    cxx = cxx or _compiler()
    source = SOURCE if source is None else Path(source)
    try:
        version = subprocess.run(
            [cxx, "--version"], capture_output=True, text=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        raise ImportError(f"the C++ compiler {cxx!r} does not run: {exc}") from exc
    text = source.read_bytes()
    key = hashlib.sha256(
        b"\0".join([text, version.encode(), " ".join(FLAGS).encode(), _processor().encode()])
    ).hexdigest()[:16]
    directory = cache_dir or _cache_dir()
    target = directory / f"{source.stem}-{key}.so"
    if target.exists():
        return target
    directory.mkdir(parents=True, exist_ok=True)
    # compile beside the target and rename: concurrent builds never see a partial file
    fd, partial = tempfile.mkstemp(prefix=f"{source.stem}-", suffix=".so.partial", dir=directory)
    os.close(fd)
    try:
        try:
            out = subprocess.run(
                [cxx, *FLAGS, "-o", partial, str(source)],
                capture_output=True,
                text=True,
                check=False,
                timeout=600,
            )
        except (OSError, subprocess.SubprocessError) as exc:
            raise ImportError(f"building {source.name} with {cxx} failed: {exc}") from exc
        if out.returncode != 0:
            raise ImportError(f"building {source.name} with {cxx} failed:\n{out.stderr}")
        os.replace(partial, target)
    finally:
        if os.path.exists(partial):
            os.unlink(partial)
    return target


def _declare(lib: ctypes.CDLL) -> None:
    p, i64, i32, f64 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_int, ctypes.c_double
    lib.agvloc_ekf_soa_version.restype = i32
    lib.agvloc_ekf_soa_lanes.restype = i32
    lib.agvloc_ekf_soa_tile.restype = i32
    lib.agvloc_ekf_soa_workspace_bytes.restype = i64
    lib.agvloc_ekf_soa_step.restype = None
    lib.agvloc_ekf_soa_step.argtypes = [
        i64,
        p,
        p,
        p,
        p,  # n, x, P, x_out, P_out
        i32,
        f64,
        f64,
        p,
        i32,
        f64,  # do_predict, dt, pitch tolerance, Q, per_q, q_scale
        i32,
        i32,
        p,
        p,
        i32,
        p,
        i32,  # do_update, m, idx, z, per_z, R, per_r
        i32,
        f64,  # has_gate, gate^2
        p,
        p,
        p,
        p,
        p,  # nu, S, nis, accepted, status
        i32,
        p,  # threads, workspaces
    ]


def library() -> ctypes.CDLL:
    """The compiled kernel, built and loaded once per process (not from the thesis)."""
    global _library
    with _lock:
        if _library is None:
            path = build()
            try:
                lib = ctypes.CDLL(str(path))
                _declare(lib)
            except (OSError, AttributeError) as exc:  # not loadable, or not this engine
                raise ImportError(f"{path} does not load as the EKF engine: {exc}") from exc
            if lib.agvloc_ekf_soa_version() != INTERFACE_VERSION:
                raise ImportError(f"{SOURCE.name}: interface version mismatch")
            _library = lib
        return _library


def available_threads() -> int:
    """The threads a parallel step uses: one per core this process may run on (not from
    the thesis)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _workspace(lib: ctypes.CDLL, threads: int) -> int:
    """The address of ``threads`` 64-byte aligned workspaces, kept per Python thread (a
    fresh allocation per call would fault in new pages every step)."""
    size = int(lib.agvloc_ekf_soa_workspace_bytes())
    buf = getattr(_workspaces, "buffer", None)
    if buf is None or buf.size < threads * size + 64:
        buf = np.zeros(threads * size + 64, dtype=np.uint8)
        _workspaces.buffer = buf
    address = int(buf.ctypes.data)
    return address + (-address) % 64


def run_soa(
    buffers: StateBuffers,
    predict: PredictInputs | None,
    update: UpdateInputs | None,
    *,
    parallel: bool | None = None,
) -> BatchUpdate | None:
    """:func:`agvloc.reference.ekf.batch.numba_engine.run_soa` in C++, eqs 6.5-6.11: predict (when
    ``predict`` is given) and/or update (when ``update`` is given) the N filters of the
    struct-of-arrays views ``buffers.x`` (N, 15), ``buffers.P`` (N, 15, 15) into
    ``buffers.x_out``, ``buffers.P_out`` (from
    :func:`agvloc.reference.ekf.batch.interface.soa_layout`, not overlapping the inputs); the
    arguments of :meth:`agvloc.reference.ekf.batch.interface.Engine.step`.
    Each ``P[n]`` must be exactly symmetric for the prediction
    (it computes one triangle). ``parallel`` splits the filters over one thread per
    available core (default: when N >= :data:`PARALLEL_MINIMUM`); the filters are
    independent, so the result is the same bit for bit.

    Returns the :class:`agvloc.reference.ekf.batch.interface.BatchUpdate` of the measurement
    (transposed views of struct-of-arrays buffers), or ``None`` without one.

    Raises
    ------
    ShapeError, InvalidArgumentError
        A shape, a buffer or an index that does not fit (named).
    DegenerateGeometryError
        Some filter at pitch +-pi/2 (``x`` named) or with ``H P H^T + R`` not positive
        definite (``R`` named); ``x_out, P_out`` are then partly written.
    """
    call = prepare(buffers, predict, update, soa=True)
    lib = library()
    if parallel is None:
        parallel = call.n >= PARALLEL_MINIMUM
    threads = available_threads() if parallel else 1
    arrays = (call.x, call.P, call.x_out, call.P_out, call.Q, call.z, call.R, call.nu, call.S)
    for arr in arrays:  # the C++ side reads them as C-contiguous float64
        assert arr.dtype == np.float64 and arr.flags.c_contiguous
    idx = np.ascontiguousarray(call.idx, dtype=np.int64)
    lib.agvloc_ekf_soa_step(
        call.n,
        call.x.ctypes.data,
        call.P.ctypes.data,
        call.x_out.ctypes.data,
        call.P_out.ctypes.data,
        int(call.do_predict),
        call.dt,
        PITCH_SINGULARITY_TOLERANCE,
        call.Q.ctypes.data,
        int(call.Q.shape[-1] > 1),
        call.q_scale,
        int(call.do_update),
        int(idx.shape[0]),
        idx.ctypes.data,
        call.z.ctypes.data,
        int(call.z.shape[-1] > 1),
        call.R.ctypes.data,
        int(call.R.shape[-1] > 1),
        int(call.has_gate),
        call.gate2,
        call.nu.ctypes.data,
        call.S.ctypes.data,
        call.nis.ctypes.data,
        call.accepted.ctypes.data,
        call.status.ctypes.data,
        threads,
        _workspace(lib, threads),
    )
    raise_status(call.status)
    return call.result


class NativeEngine:
    """The C++ kernel as a :class:`agvloc.reference.ekf.batch.interface.Engine` (``"native"``,
    struct of arrays). Building it (:func:`library`) is what constructing it does, so that
    a missing compiler is reported when the backend is chosen."""

    name = "native"

    def __init__(self) -> None:
        library()

    def layout(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Empty struct-of-arrays buffers of ``n`` filters (:func:`soa_layout`)."""
        return soa_layout(n)

    def step(
        self,
        buffers: StateBuffers,
        predict: PredictInputs | None,
        update: UpdateInputs | None,
    ) -> BatchUpdate | None:
        """:func:`run_soa`."""
        return run_soa(buffers, predict, update)
