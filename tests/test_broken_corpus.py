"""The suite rejects every broken implementation, naming the equation it breaks.

Each entry of the corpus (``conformance.broken``) is run through the whole
suite, restricted to its capability, once in process and once as a separate
program speaking the JSON-lines protocol (``python -m conformance.serve``, or
the standalone programs under ``conformance/broken/programs/``). The JSON
report must say "not conformant" and list a failure labelled with one of the
equations the entry names.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import shlex
import sys
from pathlib import Path

import pytest

import conformance
from conformance.broken import Broken, corpus

# pytester's in-process runs restore sys.modules afterwards, and scipy does not
# survive being imported twice: load everything the suite imports up front.
for _module in pkgutil.walk_packages(conformance.__path__, "conformance."):
    importlib.import_module(_module.name)

SUITE = Path(__file__).resolve().parents[1] / "conformance" / "suite"
PROGRAMS = Path(__file__).resolve().parents[1] / "conformance" / "broken" / "programs"
CORPUS = corpus()


def run_suite(pytester: pytest.Pytester, *args: str) -> dict:
    report = pytester.path / "report.json"
    pytester.runpytest_inprocess(
        str(SUITE),
        "-p",
        "no:cacheprovider",
        "-q",
        "--tb=no",
        "--hypothesis-profile",
        "ci",
        "--conformance-report",
        str(report),
        *args,
    )
    return json.loads(report.read_text())


def _assert_rejected(report: dict, broken: Broken) -> None:
    assert report["verdict"].startswith("not conformant"), (
        f"{broken.spec} ({broken.description}) was accepted by the suite"
    )
    named = {f["equation"] for f in report["failures"]}
    assert named & set(broken.equations), (
        f"{broken.spec} was rejected, but no failure names eq {broken.equations}: {named}"
    )


def _command(broken: Broken) -> str:
    if broken.program:
        return f"{shlex.quote(sys.executable)} {shlex.quote(str(PROGRAMS / broken.spec))}"
    return f"{shlex.quote(sys.executable)} -m conformance.serve --impl {broken.spec}"


def test_corpus_is_not_empty() -> None:
    assert len(CORPUS) >= 12
    assert {b.capability for b in CORPUS} >= {"camera", "frames"}


@pytest.mark.parametrize(
    "broken", [b for b in CORPUS if not b.program], ids=lambda b: b.spec.split(":")[-1]
)
def test_rejected_in_process(pytester: pytest.Pytester, broken: Broken) -> None:
    report = run_suite(pytester, "--impl", broken.spec, "--capability", broken.capability)
    _assert_rejected(report, broken)


@pytest.mark.parametrize("broken", CORPUS, ids=lambda b: b.spec.split(":")[-1])
def test_rejected_through_protocol(pytester: pytest.Pytester, broken: Broken) -> None:
    report = run_suite(pytester, "--impl-cmd", _command(broken), "--capability", broken.capability)
    assert report["implementation"]["kind"] == "program"
    _assert_rejected(report, broken)


def test_reference_passes_through_protocol(pytester: pytest.Pytester) -> None:
    """The control: the reference served over the protocol is conformant, like in process."""
    cmd = f"{shlex.quote(sys.executable)} -m conformance.serve"
    report = run_suite(pytester, "--impl-cmd", cmd)
    assert report["verdict"] == "conformant", report["failures"][:3]
    in_process = run_suite(pytester)
    assert in_process["verdict"] == "conformant"
    assert report["totals"] == in_process["totals"]
