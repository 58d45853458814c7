"""Run a command on numpy's baseline SIMD kernels: ``python tests/simd_baseline.py CMD [ARG ...]``.

numpy picks its kernels at import from the CPU (numpy 2.4 on x86-64: baseline X86_V2, dispatched
X86_V3 = AVX2/FMA, X86_V4 and AVX512_* = AVX-512), so machines of different kinds round some
numpy functions differently. This sets ``NPY_DISABLE_CPU_FEATURES`` to the build's whole dispatch
list, read from numpy itself, which gives the baseline kernels on any machine: naming a dispatched
feature the CPU lacks is accepted (an AVX2 machine with the AVX-512 names), while a name outside
the build's list is only warned about and ignored -- so a fixed list could silently do nothing on
another build. A child process then checks that numpy runs with none of them, and the command is
run with the variable set (``tox -e tests-baseline-simd``, ``.ci/run``).

Not a test module (pytest collects ``test_*.py`` only); BLAS kernels are not affected.
"""

from __future__ import annotations

import os
import subprocess
import sys

VARIABLE = "NPY_DISABLE_CPU_FEATURES"

# numpy.show_runtime() reads the same private lists (numpy.core before numpy 2).
_LISTS = """
try:
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
except ImportError:
    from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
"""

_CHECK = (
    _LISTS
    + """
on = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
if on:
    raise SystemExit(f"simd_baseline: numpy still dispatches {on} with {VARIABLE} set")
"""
)


def dispatched_features() -> list[str]:
    """The CPU features this numpy build dispatches at run time (whether the CPU has them)."""
    names: dict[str, object] = {}
    exec(_LISTS, names)
    return list(names["__cpu_dispatch__"])  # type: ignore[call-overload]


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    env = dict(os.environ)
    env[VARIABLE] = " ".join(dispatched_features())
    # -W error: a name numpy does not know must fail here, not be ignored with a warning.
    check = [
        sys.executable,
        "-W",
        "error::ImportWarning",
        "-c",
        f"VARIABLE = {VARIABLE!r}\n" + _CHECK,
    ]
    if subprocess.run(check, env=env).returncode != 0:
        return 1
    print(f"simd_baseline: {VARIABLE}={env[VARIABLE]!r}", file=sys.stderr, flush=True)
    return subprocess.run(argv, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
