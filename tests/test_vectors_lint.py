"""The linter of the conformance vectors and operation schemas (Wycheproof-style).

Every vector file is schema-valid, canonically formatted, has unique stable
ids and correct counts, covers every operation with valid and invalid cases,
and is what its generator produces today: exactly for strings, integers,
booleans and structure; up to rounding (``rtol`` 1e-9, ``atol`` 1e-12; for a
result, relative to its largest entry) for the arguments and for closed-form
results, which another processor, BLAS or SIMD path reproduces to the last few
bits; within the case's own tolerance for a result flagged ``iterative``
(:data:`agvloc.conformance.vectors.ITERATIVE`), which the generator sets on every case
whose result comes out of an iterative solver (a Gauss-Newton trilateration fix
stops 1e-9 elsewhere on another processor). Results are compared as the suite
compares them (:func:`agvloc.conformance.compare.compare`, with the operation's
quaternion / rpy kinds), so q and -q are one rotation.
"""

from __future__ import annotations

import copy
import importlib
import json
import math
from collections import Counter
from pathlib import Path

import jsonschema
import pytest

from agvloc.conformance import codec
from agvloc.conformance.compare import Tolerance, compare
from agvloc.conformance.operations import SCHEMA_DIR, operations
from agvloc.conformance.vectors import ITERATIVE, VectorFile, file_errors, load_cases, vector_files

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


#: Agreement up to rounding, for closed-form values and arguments (BLAS and the CPU's SIMD
#: path may change the last bits of the largest entry, never its 9th significant digit).
ROUNDING = Tolerance(atol=1e-12, rtol=1e-9)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_file_is_what_its_generator_makes(path: Path) -> None:
    """One command regenerates the vectors; the committed file is its output."""
    module = importlib.import_module(f"agvloc.conformance.vectors.{path.stem}")
    fresh = module.generate().to_json()
    differences = _file_differences(fresh, _content(path))
    assert differences == [], (
        f"{path.name} is stale ({differences[:3]}): "
        f"run python -m agvloc.conformance.vectors {path.stem}"
    )


def _file_differences(fresh: dict, committed: dict) -> list[str]:
    """Everything but the expected results up to rounding; the results case by case."""
    differences = _differences(_without_results(fresh), _without_results(committed), "")
    if differences:
        return differences
    for g, (group, old_group) in enumerate(
        zip(fresh["testGroups"], committed["testGroups"], strict=True)
    ):
        # Rounding is relative to the size of the whole value, not of each entry: an entry that
        # is zero in exact arithmetic comes out as noise of the largest ones (3e-12 in a state
        # of 80 after a 1e12 variance update), different on another processor. So closed forms
        # are compared to the scale of each result (kind "scaled") unless the operation
        # compares them by meaning (quaternion, rpy).
        how = OPS[group["op"]].compare
        for c, (case, old_case) in enumerate(zip(group["cases"], old_group["cases"], strict=True)):
            if "result" not in case:
                continue
            where = f"/testGroups/{g}/cases/{c}/result"
            # Structure, types and non-float values exactly; the floats below.
            differences += _differences(case["result"], old_case["result"], where, floats=False)
            if ITERATIVE in case["flags"]:
                tolerance, compared = Tolerance.from_json(group["tolerance"]), how
            else:
                tolerance = ROUNDING
                compared = {
                    key: how.get(key, "scaled")
                    for key, value in old_case["result"].items()
                    if _numbers(value)
                }
            # path "result": compare() applies the kinds to the keys of a top-level result.
            problems = compare(
                codec.decode(old_case["result"]),
                codec.decode(case["result"]),
                tolerance,
                compared,
                "result",
            )
            differences += [f"{where}{p.removeprefix('result')}" for p in problems]
    return differences


def _numbers(value: object) -> bool:
    """A number or a (nested) non-empty list of numbers, booleans excluded."""
    if isinstance(value, list):
        return bool(value) and all(_numbers(v) for v in value)
    return isinstance(value, int | float) and not isinstance(value, bool)


def _without_results(content: dict) -> dict:
    groups = [
        {**g, "cases": [{k: v for k, v in c.items() if k != "result"} for c in g["cases"]]}
        for g in content["testGroups"]
    ]
    return {**content, "testGroups": groups}


def _differences(a: object, b: object, where: str, floats: bool = True) -> list[str]:
    """Where a and b differ; floats up to rounding, or (``floats=False``) only in type."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{where}: keys {sorted(a.keys() ^ b.keys())}"]
        return [d for k in a for d in _differences(a[k], b[k], f"{where}/{k}", floats)]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        pairs = zip(a, b, strict=True)
        return [
            d for i, (x, y) in enumerate(pairs) for d in _differences(x, y, f"{where}/{i}", floats)
        ]
    if isinstance(a, float) and isinstance(b, float | int) and not isinstance(b, bool):
        close = not floats or math.isclose(a, b, rel_tol=ROUNDING.rtol, abs_tol=ROUNDING.atol)
        return [] if close else [f"{where}: {a} != {b}"]
    return [] if a == b and type(a) is type(b) else [f"{where}: {a!r} != {b!r}"]


def _first_result(content: dict, op: str, iterative: bool) -> tuple[dict, str, float]:
    """The first (case, key, atol) of ``op`` with a list result, flagged iterative or not."""
    for group in content["testGroups"]:
        for case in group["cases"] if group["op"] == op else []:
            if "result" in case and (ITERATIVE in case["flags"]) == iterative:
                key = next(k for k, v in case["result"].items() if isinstance(v, list))
                return case, key, group["tolerance"]["atol"]
    raise AssertionError(f"no {op} case with iterative={iterative}")


def test_staleness_check_is_rounding_tight_for_closed_forms_and_tolerant_for_iterations() -> None:
    committed = _content(next(p for p in FILES if p.stem == "trilateration"))
    assert _file_differences(committed, committed) == []

    def moved(op: str, iterative: bool, by: float) -> list[str]:
        fresh = copy.deepcopy(committed)
        case, key, _ = _first_result(fresh, op, iterative)
        assert isinstance(case["result"][key][0], float)  # a position: a flat list
        case["result"][key][0] += by
        return _file_differences(fresh, committed)

    # A closed-form LLS fix moved by 1 um is stale (rounding never moves it that far), though
    # within the suite's tolerance for it.
    assert moved("trilaterate_lls", False, 1e-6) != []
    # An ML fix moved by 1e-9 m (what another processor gives) is not; by 2 atol it is.
    _, _, atol = _first_result(committed, "trilaterate_ml", True)
    assert moved("trilaterate_ml", True, 1e-9) == []
    assert moved("trilaterate_ml", True, 2 * atol) != []
    # Structure is still exact within a result.
    fresh = copy.deepcopy(committed)
    case, key, _ = _first_result(fresh, "trilaterate_ml", True)
    case["result"][key] = case["result"][key][:-1]
    assert _file_differences(fresh, committed) != []


def test_a_rejection_case_needs_the_reference_to_make_that_rejection() -> None:
    """Group.reject calls the reference: a case cannot claim a rejection it does not make."""
    group = VectorFile("markers", "markers", {}).group("crc16", "", "", atol=0.0)
    group.reject("initial too large", {"data": [1], "initial": 70000}, argument="initial")
    assert group.cases[-1]["error"] == {"kind": "invalid_argument", "argument": "initial"}
    with pytest.raises(AssertionError, match="expected rejection"):  # the reference accepts it
        group.reject("valid", {"data": [1], "initial": 0}, argument="data")
    with pytest.raises(AssertionError, match="must name argument 'data'"):
        group.reject("names initial", {"data": [1], "initial": 70000}, argument="data")
    with pytest.raises(AssertionError, match="error kind"):
        group.reject(
            "wrong kind",
            {"data": [1], "initial": 70000},
            argument="initial",
            kind="degenerate_geometry",
        )
    assert len(group.cases) == 1


def test_an_expected_result_is_the_reference_adapters() -> None:
    """Group.expect writes the adapter's result, or a known one only if the adapter agrees."""
    group = VectorFile("markers", "markers", {}).group("crc16", "", "", atol=0.0)
    assert group.expect("check value", {"data": list(b"123456789"), "initial": 0}) == {
        "crc": 0x31C3
    }
    with pytest.raises(AssertionError, match="disagrees with the known result"):
        group.expect("wrong", {"data": [1], "initial": 0}, result={"crc": 0})
    with pytest.raises(AssertionError, match="valid input rejected"):
        group.expect("invalid", {"data": [1], "initial": 70000})
    assert [c["result"] for c in group.cases] == [{"crc": 0x31C3}]
