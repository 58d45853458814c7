"""``python -m conformance``: run the conformance suite and print its report.

    python -m conformance                         # the reference, the main job
    python -m conformance --impl mypkg.adapter:MyImpl
    python -m conformance --impl-cmd "./build/my_localizer --conformance"
    python -m conformance --capability camera --known-failures known.txt

The report is printed at the end and written as JSON to
``reports/conformance.json`` (``--report`` to change). Options after ``--``
go to pytest unchanged. The exit code is pytest's: 0 when conformant, 1 when
not; 2 with a one-line message when an input of the run itself is wrong (an
``--impl`` that cannot be imported, an ``--impl-cmd`` program that does not
exist, a known-failures file that is not a list of the suite's case ids, a
report path that cannot be written), before any case runs.
"""

from __future__ import annotations

import argparse
import os
import pkgutil
import shlex
import shutil
import sys
from pathlib import Path

import pytest

SUITE = Path(__file__).resolve().parent / "suite"
PROG = "python -m conformance"


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0][:300]}" if lines else type(exc).__name__


def _impl_problem(spec: str, label: str) -> str | None:
    try:
        pkgutil.resolve_name(spec)  # imports the module; instantiating is the run's job
    except Exception as exc:  # anything the module raises at import is the user's to fix
        return f"{label} {spec}: cannot load it: {_first_line(exc)}"
    return None


def _command_problem(command: str, label: str) -> str | None:
    try:
        argv = shlex.split(command)
    except ValueError as exc:
        return f"{label} {command!r}: cannot split it into words: {exc}"
    if not argv:
        return f"{label} is empty"
    program = argv[0]
    if os.sep in program:
        if not os.path.exists(program):
            return f"{label}: program {program!r} does not exist"
        if os.path.isdir(program) or not os.access(program, os.X_OK):
            return f"{label}: program {program!r} is not an executable file"
    elif shutil.which(program) is None:
        return f"{label}: program {program!r} not found on PATH"
    return None


def input_problem(options: argparse.Namespace) -> str | None:
    """What is wrong with the run's own inputs (None: nothing), checked before it starts."""
    from conformance.plugin import KnownFailures, KnownFailuresError, suite_case_ids
    from conformance.report import report_path_problem

    if options.impl and options.impl_cmd:
        return "give --impl or --impl-cmd, not both"
    if not options.impl_timeout > 0:
        return f"--impl-timeout {options.impl_timeout}: must be a positive number of seconds"
    # The same precedence as conformance.implementation.load_implementation.
    spec = options.impl or os.environ.get("AGVLOC_IMPL")
    command = options.impl_cmd
    if command is None and not spec:
        command = os.environ.get("AGVLOC_IMPL_CMD") or None
    if command is not None:
        problem = _command_problem(command, "--impl-cmd" if options.impl_cmd else "AGVLOC_IMPL_CMD")
    elif spec:
        problem = _impl_problem(spec, "--impl" if options.impl else "AGVLOC_IMPL")
    else:
        problem = None
    if problem:
        return problem
    problem = report_path_problem(Path(options.report))
    if problem:
        return f"--report {options.report}: {problem}"
    if options.known_failures:
        try:
            KnownFailures(options.known_failures, suite_case_ids())
        except KnownFailuresError as exc:
            return str(exc)
    return None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        extra = argv[argv.index("--") + 1 :]
        argv = argv[: argv.index("--")]
    parser = argparse.ArgumentParser(prog=PROG, description="Run the agvloc conformance suite.")
    parser.add_argument("--impl", help="in-process implementation, module:object")
    parser.add_argument("--impl-cmd", help="separate program speaking the JSON-lines protocol")
    parser.add_argument("--impl-timeout", type=float, default=10.0)
    parser.add_argument("--capability", action="append", help="only this capability")
    parser.add_argument("--known-failures", help="file of case ids expected to fail")
    parser.add_argument("--report", default="reports/conformance.json", help="JSON report path")
    parser.add_argument(
        "--profile",
        default="ci",
        choices=["ci", "dev", "fuzz"],
        help="hypothesis profile (default: ci)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="one line per case")
    options = parser.parse_args(argv)
    problem = input_problem(options)
    if problem:
        print(f"{PROG}: error: {problem}", file=sys.stderr)
        return 2
    # The plugin is imported before pytest starts: its asserts need no rewriting.
    args = [
        str(SUITE),
        "-p",
        "no:cacheprovider",
        "-W",
        "ignore::pytest.PytestAssertRewriteWarning",
        "--hypothesis-profile",
        options.profile,
        "--conformance-report",
        options.report,
        "--impl-timeout",
        str(options.impl_timeout),
        "--tb=no" if not options.verbose else "--tb=short",
        "-q" if not options.verbose else "-v",
        "--rootdir",
        str(SUITE),
    ]
    if options.impl:
        args += ["--impl", options.impl]
    if options.impl_cmd:
        args += ["--impl-cmd", options.impl_cmd]
    for cap in options.capability or []:
        args += ["--capability", cap]
    if options.known_failures:
        args += ["--known-failures", options.known_failures]
    return int(pytest.main(args + extra))


if __name__ == "__main__":
    sys.exit(main())
