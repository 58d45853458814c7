"""The suite rejects every broken implementation, naming the equation it breaks.

Each entry of the corpus (``agvloc.conformance.broken``) is run through the whole
suite, restricted to its capability, once in process and once as a separate
program speaking the JSON-lines protocol (``python -m agvloc.conformance.serve``, or
the standalone programs under ``conformance/broken/programs/``). The JSON
report must say "not conformant" and list a failure labelled with one of the
equations the entry names.
"""

from __future__ import annotations

import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from agvloc.conformance.broken import Broken, corpus

PROGRAMS = Path(__file__).resolve().parents[1] / "conformance" / "broken" / "programs"
CORPUS = corpus()
RunSuite = Callable[..., dict[str, Any]]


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
    return f"{shlex.quote(sys.executable)} -m agvloc.conformance.serve --impl {broken.spec}"


def test_corpus_is_not_empty() -> None:
    assert len(CORPUS) >= 12
    assert {b.capability for b in CORPUS} >= {"camera", "frames"}


@pytest.mark.parametrize(
    "broken", [b for b in CORPUS if not b.program], ids=lambda b: b.spec.split(":")[-1]
)
def test_rejected_in_process(run_suite: RunSuite, broken: Broken) -> None:
    report = run_suite("--impl", broken.spec, "--capability", broken.capability)
    _assert_rejected(report, broken)


@pytest.mark.parametrize("broken", CORPUS, ids=lambda b: b.spec.split(":")[-1])
def test_rejected_through_protocol(run_suite: RunSuite, broken: Broken) -> None:
    report = run_suite("--impl-cmd", _command(broken), "--capability", broken.capability)
    assert report["implementation"]["kind"] == "program"
    _assert_rejected(report, broken)


def test_reference_passes_through_protocol(run_suite: RunSuite) -> None:
    """The control: the reference served over the protocol is conformant, like in process."""
    cmd = f"{shlex.quote(sys.executable)} -m agvloc.conformance.serve"
    report = run_suite("--impl-cmd", cmd)
    assert report["verdict"] == "conformant", report["failures"][:3]
    in_process = run_suite()
    assert in_process["verdict"] == "conformant"
    assert report["totals"] == in_process["totals"]
