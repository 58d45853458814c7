"""``python -m conformance.vectors [family ...]``: regenerate vector files.

Each family module's ``generate()`` computes its cases with the reference and
checks them against an independent oracle; the files are written to
``fixtures/vectors/`` and the fixtures manifest is updated.
"""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import conformance.vectors as package


def families() -> list[str]:
    return sorted(
        m.name for m in pkgutil.iter_modules(package.__path__) if not m.name.startswith("_")
    )


def main(argv: list[str]) -> int:
    wanted = argv or families()
    unknown = sorted(set(wanted) - set(families()))
    if unknown:
        print(f"unknown families: {unknown}; known: {families()}", file=sys.stderr)
        return 2
    for name in wanted:
        module = importlib.import_module(f"conformance.vectors.{name}")
        vector_file = module.generate()
        path = vector_file.write()
        print(f"{path}: {sum(len(g.cases) for g in vector_file.groups)} cases")
    return subprocess.call([sys.executable, "-m", "fixtures.manifest", "update"])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
