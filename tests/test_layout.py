"""The package's shape: one installed name (``agvloc``), and one owner per public name.

The import layers and the absence of cycles are import-linter contracts
(``[tool.importlinter]`` in pyproject.toml, ``lint-imports`` in CI); these tests hold the rest.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import subprocess
import sys
import zipfile
from collections import defaultdict
from pathlib import Path
from types import ModuleType

import pytest

import agvloc
from agvloc.conformance.operations import operations

ROOT = Path(__file__).resolve().parents[1]

#: The repository's package folders, installed as agvloc.<folder>.
FOLDERS = sorted(p.parent.name for p in ROOT.glob("*/__init__.py") if p.parent.name != "agvloc")

#: Names that several modules define on purpose, each for a reason.
SHARED_BY_DESIGN = {
    "main": "each runnable module's command-line entry point (python -m ...)",
    "generate": "each vector family's generator, found by name (agvloc.conformance.vectors)",
    "SCHEMA": "each JSON file format names its own schema id",
    "VERSION": "each JSON file format numbers its own versions",
    "run_soa": "each compiled EKF engine's entry point, one signature (ekf.batch.interface)",
}

#: Modules that re-derive the reference's quantities on purpose, under the reference's names:
#: the vectors' independent oracles (a value checked by a second derivation).
INDEPENDENT = {"agvloc.conformance.vectors.oracles"}


def _modules() -> list[ModuleType]:
    """Every module of the package except entry scripts and the suite's test files."""
    names = [m.name for m in pkgutil.walk_packages(agvloc.__path__, "agvloc.")]
    keep = [
        n
        for n in names
        if not n.endswith(".__main__") and ".suite." not in n and n not in INDEPENDENT
    ]
    return [importlib.import_module(n) for n in keep]


def _public_names(module: ModuleType) -> list[str]:
    """``__all__``, or else the functions and classes the module itself defines."""
    names = getattr(module, "__all__", None)
    if names is not None:
        return list(names)
    return [
        name
        for name, obj in vars(module).items()
        if not name.startswith("_")
        and (inspect.isfunction(obj) or inspect.isclass(obj))
        and obj.__module__ == module.__name__
    ]


def test_every_package_folder_is_installed_under_agvloc() -> None:
    links = {
        p.name: p
        for p in (ROOT / "agvloc").iterdir()
        if p.name not in {"__init__.py", "__pycache__"}
    }
    assert sorted(links) == FOLDERS
    for name, link in links.items():
        assert link.is_symlink() and link.resolve() == ROOT / name, link


def test_importing_everything_loads_no_bare_folder_name() -> None:
    # Run from the repository root, where a bare `import reference` would succeed silently
    # and load a second copy of the package beside agvloc.reference.
    code = (
        "import importlib, pkgutil, sys, agvloc\n"
        "for m in pkgutil.walk_packages(agvloc.__path__, 'agvloc.'):\n"
        "    if not m.name.endswith('__main__') and '.suite.' not in m.name:\n"
        "        importlib.import_module(m.name)\n"
        f"bare = sorted(k for k in sys.modules if k.split('.')[0] in {FOLDERS!r})\n"
        "print(len(sys.modules), bare)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    count, bare = run.stdout.split(" ", 1)
    assert int(count) > 100  # the walk really imported the package
    assert bare.strip() == "[]"


def test_every_public_name_has_one_owner() -> None:
    """Two modules exporting different objects under one name (two wrap_angles, two
    add_pixel_noises) make a reader guess which is meant; a re-export of the same object is
    fine. The reference implementation's adapter answers each protocol operation with a
    function named after it: those names belong to the protocol."""
    shared = set(SHARED_BY_DESIGN) | set(operations())
    owners: dict[str, dict[int, list[str]]] = defaultdict(lambda: defaultdict(list))
    for module in _modules():
        for name in _public_names(module):
            obj = getattr(module, name)
            if name not in shared and not inspect.ismodule(obj):
                owners[name][id(obj)].append(module.__name__)
    twice = {
        name: sorted(map(tuple, by_object.values()))
        for name, by_object in owners.items()
        if len(by_object) > 1
    }
    assert twice == {}


@pytest.mark.slow
def test_the_wheel_installs_only_agvloc(tmp_path: Path) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    (wheel,) = tmp_path.glob("agvloc-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"agvloc", wheel.name.split("-py")[0] + ".dist-info"}
    for data in (
        "agvloc/fixtures/vectors/ekf.json",
        "agvloc/conformance/schemas/common.json",
        "agvloc/simulation/data/scenarios/indoor_moving.json",
        "agvloc/fixtures/golden/thesis_world/truth.json",
    ):
        assert data in names
    assert "agvloc/reference/ekf/batch/ekf_soa.cpp" in names
    assert any(n.startswith("agvloc/conformance/suite/test_") for n in names)
