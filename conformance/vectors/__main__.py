"""``python -m agvloc.conformance.vectors [family ...]``: regenerate vector files.

Each family module's ``generate()`` computes its cases with the reference and
checks them against an independent oracle; the files are written to
``fixtures/vectors/`` and the fixtures manifest is updated.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import subprocess
import sys

import agvloc.conformance.vectors as package

#: Modules of the package that are not families (they make no vector file).
NOT_FAMILIES = {"oracles"}


def families() -> list[str]:
    return sorted(
        m.name
        for m in pkgutil.iter_modules(package.__path__)
        if not m.name.startswith("_") and m.name not in NOT_FAMILIES
    )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agvloc.conformance.vectors",
        description="Regenerate the conformance vector files (every family, or those named) "
        "and update the fixtures manifest.",
    )
    parser.add_argument("family", nargs="*", help=f"one of {', '.join(families())} (default: all)")
    wanted = parser.parse_args(argv).family or families()
    unknown = sorted(set(wanted) - set(families()))
    if unknown:
        parser.error(f"unknown families: {', '.join(unknown)}; known: {', '.join(families())}")
    for name in wanted:
        module = importlib.import_module(f"agvloc.conformance.vectors.{name}")
        vector_file = module.generate()
        path = vector_file.write()
        print(f"{path}: {sum(len(g.cases) for g in vector_file.groups)} cases")
    return subprocess.call([sys.executable, "-m", "agvloc.fixtures.manifest", "update"])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
