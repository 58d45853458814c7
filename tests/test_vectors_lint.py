"""The linter of the conformance vectors and operation schemas (Wycheproof-style).

Every vector file is schema-valid, canonically formatted, has unique stable
ids and correct counts, covers every operation with valid and invalid cases,
and is exactly what its generator produces today.
"""

from __future__ import annotations

import importlib
import json
import math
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
                # An expected result lists only the keys compared: each must be a result
                # property and valid under its schema.
                for key, value in case["result"].items():
                    assert op.result_property_errors(key, value) == [], (case["id"], key)


def test_ids_are_unique() -> None:
    counts = Counter(c.id for c in load_cases())
    assert [i for i, n in counts.items() if n > 1] == []


#: Operations whose arguments cannot be plain vectors, with where they are tested instead.
NOT_IN_VECTORS = {
    "detect_markers": "takes image files: the golden-set and synthetic-frame properties of "
    "conformance/suite/test_detector_properties.py test it",
}


def test_every_operation_has_valid_and_invalid_cases() -> None:
    valid: Counter[str] = Counter()
    invalid: Counter[str] = Counter()
    for case in load_cases():
        (valid if case.error is None else invalid)[case.op] += 1
    no_valid = sorted(op for op in OPS if valid[op] == 0 and op not in NOT_IN_VECTORS)
    no_invalid = sorted(op for op in OPS if invalid[op] == 0 and op not in NOT_IN_VECTORS)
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
    # Equal up to float rounding (BLAS and CPU may differ in the last bits), exact otherwise.
    differences = _differences(fresh, _content(path), "")
    assert differences == [], (
        f"{path.name} is stale ({differences[:3]}): run python -m conformance.vectors {path.stem}"
    )


def _differences(a: object, b: object, where: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{where}: keys {sorted(a.keys() ^ b.keys())}"]
        return [d for k in a for d in _differences(a[k], b[k], f"{where}/{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        pairs = zip(a, b, strict=True)
        return [d for i, (x, y) in enumerate(pairs) for d in _differences(x, y, f"{where}/{i}")]
    if isinstance(a, float) and isinstance(b, float | int) and not isinstance(b, bool):
        close = math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
        return [] if close else [f"{where}: {a} != {b}"]
    return [] if a == b and type(a) is type(b) else [f"{where}: {a!r} != {b!r}"]
