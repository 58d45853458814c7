"""``python -m conformance``: run the conformance suite and print its report.

    python -m conformance                         # the reference, the main job
    python -m conformance --impl mypkg.adapter:MyImpl
    python -m conformance --impl-cmd "./build/my_localizer --conformance"
    python -m conformance --capability camera --known-failures known.txt

The report is printed at the end and written as JSON to
``reports/conformance.json`` (``--report`` to change). Options after ``--``
go to pytest unchanged. The exit code is pytest's: 0 when conformant.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

SUITE = Path(__file__).resolve().parent / "suite"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        extra = argv[argv.index("--") + 1 :]
        argv = argv[: argv.index("--")]
    parser = argparse.ArgumentParser(
        prog="python -m conformance", description="Run the agvloc conformance suite."
    )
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
