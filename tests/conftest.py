"""Shared fixtures of the tests: running the conformance suite inside a test."""

from __future__ import annotations

import importlib
import json
import pkgutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from agvloc import conformance

SUITE = Path(conformance.__file__).parent / "suite"  # via agvloc/: agvloc.conformance.suite.*

# pytester's in-process runs restore sys.modules afterwards, and scipy does not survive being
# imported twice: load everything the suite imports before any run.
for _module in pkgutil.walk_packages(conformance.__path__, "agvloc.conformance."):
    importlib.import_module(_module.name)


@pytest.fixture
def run_suite(pytester: pytest.Pytester) -> Callable[..., dict[str, Any]]:
    """Run the conformance suite in process with the CI profile; return its JSON report."""

    def run(*args: str) -> dict[str, Any]:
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

    return run
