"""The public-API fuzzer's outcome table, printed at the end of the run."""

from __future__ import annotations

from collections import Counter

import pytest

_TALLY = pytest.StashKey[Counter[tuple[str, str]]]()

#: Outcome classes in the order the table prints them; the first two are fine.
CLASSES = (
    "ok-typed",
    "ok-finite",
    "other-exception",
    "accepted-invalid",
    "wrong-argument",
    "silent-non-finite",
    "crash",
    "hang",
    "no-example",
    "base-failed",
    "allowed",
)
# "allowed": a bad outcome of the explicit allow-list (a documented decision).


@pytest.fixture(scope="session")
def fuzz_tally(pytestconfig: pytest.Config) -> Counter[tuple[str, str]]:
    """(module, outcome) -> calls, filled by tests/fuzz/test_fuzz_public.py."""
    return pytestconfig.stash.setdefault(_TALLY, Counter())


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    tally = terminalreporter.config.stash.get(_TALLY, None)
    if not tally:
        return
    modules = sorted({m for m, _ in tally})
    used = [c for c in CLASSES if any(tally[m, c] for m in modules)]
    width = max(len(m) for m in [*modules, "module"])
    tw = terminalreporter
    tw.section("public-API fuzz outcomes (calls)")
    tw.line(f"{'module':<{width}} " + " ".join(f"{c:>17}" for c in used))
    for m in [*modules, "total"]:
        counts = [sum(tally[k, c] for k in modules) if m == "total" else tally[m, c] for c in used]
        tw.line(f"{m:<{width}} " + " ".join(f"{n:>17}" for n in counts))
