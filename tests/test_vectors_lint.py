"""The linter of the conformance vectors and operation schemas (Wycheproof-style).

Every vector file is schema-valid, canonically formatted, has unique stable
ids and correct counts, covers every operation with valid and invalid cases,
and is exactly what its generator produces today.
"""

from __future__ import annotations

import importlib
import json
from collections import Counter
from pathlib import Path

import jsonschema
import pytest

from conformance import codec
from conformance.operations import SCHEMA_DIR, operations
from conformance.vectors import file_errors, load_cases, vector_files

FILES = vector_files()
OPS = operations()


def _content(path: Path) -> dict:
    return json.loads(path.read_text())


def test_there_are_vector_files() -> None:
    assert {p.stem for p in FILES} >= {"camera", "frames"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_file_is_valid_and_canonical(path: Path) -> None:
    text = path.read_text()
    content = json.loads(text)
    assert file_errors(content) == []
    assert text == json.dumps(content, indent=1, allow_nan=False) + "\n", "not canonical"
    assert content["family"] == path.stem
    count = sum(len(g["cases"]) for g in content["testGroups"])
    assert content["numberOfCases"] == count
    used = {f for g in content["testGroups"] for c in g["cases"] for f in c["flags"]}
    assert used <= set(content["flags"]), used - set(content["flags"])


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_cases_match_their_operations(path: Path) -> None:
    content = _content(path)
    for group in content["testGroups"]:
        op = OPS[group["op"]]
        assert op.capability == content["capability"], group["op"]
        for case in group["cases"]:
            assert case["id"].startswith(f"{content['family']}/{group['op']}/"), case["id"]
            if "result" in case:
                args = {**group.get("shared", {}), **case["args"]}
                assert op.args_errors(codec.to_json(args)) == [], case["id"]
                assert op.result_errors(case["result"]) == [], case["id"]


def test_ids_are_unique() -> None:
    counts = Counter(c.id for c in load_cases())
    assert [i for i, n in counts.items() if n > 1] == []


def test_every_operation_has_valid_and_invalid_cases() -> None:
    valid: Counter[str] = Counter()
    invalid: Counter[str] = Counter()
    for case in load_cases():
        (valid if case.error is None else invalid)[case.op] += 1
    no_valid = sorted(op for op in OPS if valid[op] == 0)
    no_invalid = sorted(op for op in OPS if invalid[op] == 0)
    assert no_valid == [], f"operations without valid cases: {no_valid}"
    assert no_invalid == [], f"operations without invalid-input cases: {no_invalid}"


@pytest.mark.parametrize("name", sorted(OPS))
def test_operation_schema(name: str) -> None:
    doc = OPS[name].schema
    assert (SCHEMA_DIR / f"{name}.json").exists()
    for part in ("args", "result"):
        jsonschema.Draft202012Validator.check_schema(doc[part])
    assert len(doc["equation"]) <= 19, "equation labels must fit the report's column"
    assert doc["summary"] and doc["version"]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_file_is_what_its_generator_makes(path: Path) -> None:
    """One command regenerates the vectors; the committed file is its output."""
    module = importlib.import_module(f"conformance.vectors.{path.stem}")
    fresh = module.generate().to_json()
    assert json.dumps(fresh, indent=1, allow_nan=False) + "\n" == path.read_text(), (
        f"{path.name} is stale: run python -m conformance.vectors {path.stem}"
    )
