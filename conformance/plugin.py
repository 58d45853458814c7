"""The pytest plugin of the conformance suite (registered as ``agvloc_conformance``).

Options (each also read from an environment variable):

``--impl module:object`` (``AGVLOC_IMPL``)
    the in-process implementation under test; default: the reference.
``--impl-cmd "program args"`` (``AGVLOC_IMPL_CMD``)
    a separate program speaking the JSON-lines protocol (``protocol.md``).
``--impl-timeout SECONDS``
    per-request timeout for a program (default 10).
``--known-failures FILE``
    ids expected to fail (one per line, ``#`` comments); a listed id that
    passes fails the run, an id that matches no test is reported.
``--conformance-report FILE``
    where to write the JSON report (the table is always printed).

Suite tests carry ``@pytest.mark.conformance(capability=..., equation=...,
id=...)``; a test whose capability the implementation does not claim is
skipped and reported as such.
"""

from __future__ import annotations

import os
import platform
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, settings

from conformance import __version__
from conformance.implementation import Implementation, load_implementation
from conformance.program import PROTOCOL_VERSION
from conformance.report import Report, write_report

__all__ = ["KnownFailures"]

# ci: deterministic and quick; no shrinking, so a failing run stays fast (use dev to shrink).
settings.register_profile(
    "ci",
    max_examples=25,
    derandomize=True,
    phases=(Phase.explicit, Phase.reuse, Phase.generate),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "dev",
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "fuzz",
    max_examples=5000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("agvloc conformance")
    group.addoption("--impl", default=None, help="implementation under test, module:object")
    group.addoption("--impl-cmd", default=None, help="a program speaking the JSON-lines protocol")
    group.addoption("--impl-timeout", type=float, default=10.0, help="per-request timeout (s)")
    group.addoption("--known-failures", default=None, help="file of ids expected to fail")
    group.addoption("--conformance-report", default=None, help="write the JSON report here")
    group.addoption(
        "--capability",
        action="append",
        default=None,
        help="run only the cases of this capability (repeatable)",
    )


class KnownFailures:
    """Ids an implementation is known to fail, read from a text file."""

    def __init__(self, path: str | None) -> None:
        self.path = path
        self.ids: dict[str, str] = {}
        if path:
            for raw in Path(path).read_text().splitlines():
                line = raw.split("#", 1)[0].strip()
                if line:
                    reason = raw.split("#", 1)[1].strip() if "#" in raw else "known failure"
                    self.ids[line] = reason
        self.matched: set[str] = set()


class _State:
    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.known = KnownFailures(config.getoption("known_failures"))
        self.impl: Implementation | None = None
        self.load_error: str | None = None
        self.loaded = False
        self.report = Report()
        self.results: list[tuple[dict[str, Any], str, str]] = []

    # A hook implementation: this object is registered as a plugin of the run.
    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        props = dict(report.user_properties)
        if "conformance_id" not in props:
            return
        if report.when != "call" and (report.when != "setup" or report.outcome == "passed"):
            return
        message = ""
        if report.failed and report.longrepr is not None:
            crash = getattr(report.longrepr, "reprcrash", None)
            message = crash.message if crash is not None else str(report.longrepr)[-500:]
        if report.skipped and isinstance(report.longrepr, tuple):
            message = str(report.longrepr[2])
        outcome: str = report.outcome
        if hasattr(report, "wasxfail"):
            outcome = "xfailed" if report.skipped else "xpassed"
        elif report.failed and str(report.longrepr).startswith("[XPASS(strict)]"):
            outcome = "xpassed"  # a known failure that passes: the list is stale
        self.results.append((props, outcome, message))

    def implementation(self) -> Implementation:
        if not self.loaded:
            self.loaded = True
            try:
                self.impl = load_implementation(
                    self.config.getoption("impl"),
                    self.config.getoption("impl_cmd"),
                    timeout=self.config.getoption("impl_timeout"),
                )
            except Exception as exc:
                self.load_error = f"{type(exc).__name__}: {exc}"
        if self.impl is None:
            raise RuntimeError(
                f"the implementation under test could not be loaded: {self.load_error}"
            )
        return self.impl


_STATE = pytest.StashKey[_State]()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "conformance(capability, equation, id): a conformance case of the suite",
    )
    if not config.getoption("hypothesis_profile", default=None):
        settings.load_profile("ci" if os.environ.get("CI") else "dev")
    state = _State(config)
    config.stash[_STATE] = state
    config.pluginmanager.register(state, "agvloc-conformance-state")


def _marker(item: pytest.Item) -> pytest.Mark | None:
    return item.get_closest_marker("conformance")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    state = config.stash[_STATE]
    only = config.getoption("capability")
    if only:
        keep = [i for i in items if (m := _marker(i)) is None or m.kwargs["capability"] in only]
        config.hook.pytest_deselected(items=[i for i in items if i not in keep])
        items[:] = keep
    for item in items:
        mark = _marker(item)
        if mark is None:
            continue
        cid = mark.kwargs["id"]
        item.user_properties.append(("conformance_id", cid))
        item.user_properties.append(("capability", mark.kwargs["capability"]))
        item.user_properties.append(("equation", mark.kwargs["equation"]))
        if cid in state.known.ids:
            state.known.matched.add(cid)
            item.add_marker(
                pytest.mark.xfail(reason=f"known failure: {state.known.ids[cid]}", strict=True)
            )


@pytest.fixture(scope="session")
def impl(request: pytest.FixtureRequest) -> Implementation:
    """The implementation under test (loaded once per run)."""
    return request.config.stash[_STATE].implementation()


def pytest_runtest_setup(item: pytest.Item) -> None:
    mark = _marker(item)
    if mark is None:
        return
    state = item.config.stash[_STATE]
    implementation = state.implementation()
    capability = mark.kwargs["capability"]
    if capability not in implementation.capabilities:
        pytest.skip(f"capability {capability!r} not claimed by {implementation.name}")


def _environment(config: pytest.Config) -> dict[str, Any]:
    import hypothesis
    import numpy

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "numpy": numpy.__version__,
        "hypothesis": hypothesis.__version__,
        "hypothesis_profile": settings._current_profile,
        "pytest": pytest.__version__,
    }


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    state = config.stash[_STATE]
    if not state.results and not state.loaded:
        return
    impl = state.impl
    report = state.report
    report.harness = {
        "name": "agvloc-conformance",
        "version": __version__,
        "protocol_version": PROTOCOL_VERSION,
    }
    report.environment = _environment(config)
    if impl is not None:
        argv = getattr(impl, "argv", None)
        report.implementation = {
            "name": impl.name,
            "version": impl.version,
            "capabilities": sorted(impl.capabilities),
            "kind": "program" if argv is not None else "python",
            "spec": " ".join(argv)
            if argv is not None
            else (config.getoption("impl") or os.environ.get("AGVLOC_IMPL") or "reference"),
        }
        restarts = getattr(impl, "restarts", None)
        if restarts is not None:
            report.implementation["restarts"] = restarts
    else:
        report.implementation = {"name": "?", "load_error": state.load_error}
    by_cap: dict[str, dict[str, dict[str, int]]] = defaultdict(
        lambda: defaultdict(
            lambda: {"passed": 0, "failed": 0, "skipped": 0, "xfailed": 0, "xpassed": 0}
        )
    )
    for props, outcome, message in state.results:
        by_cap[props["capability"]][props["equation"]][outcome] += 1
        report.add(
            props["conformance_id"], props["capability"], props["equation"], outcome, message
        )
    report.table = {cap: dict(eqs) for cap, eqs in sorted(by_cap.items())}
    report.known_failures_unmatched = sorted(set(state.known.ids) - state.known.matched)
    for line in report.render_text():
        terminalreporter.write_line(line)
    path = config.getoption("conformance_report")
    if path:
        write_report(report, Path(path))
        terminalreporter.write_line(f"conformance report written to {path}")


def pytest_unconfigure(config: pytest.Config) -> None:
    state = config.stash.get(_STATE, None)
    if state is not None and state.impl is not None:
        state.impl.close()
