"""Tests of the harness itself: codec, comparison, the program client, the plugin.

Like array-api-tests' meta tests: the harness's helpers must reject wrong
values, and its failure handling (timeouts, crashes, garbage, missing
operations, unclaimed capabilities, known failures) must behave as documented.
"""

from __future__ import annotations

import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from agvloc import conformance
from agvloc.conformance import codec
from agvloc.conformance.compare import Tolerance, compare
from agvloc.conformance.implementation import (
    Adapter,
    MissingOperation,
    Rejected,
)
from agvloc.conformance.invoke import check_outcome, invoke
from agvloc.conformance.loading import load_implementation
from agvloc.conformance.program import ProgramImplementation

SUITE = Path(conformance.__file__).parent / "suite"  # via agvloc/: agvloc.conformance.suite.*
K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]


# -- codec --------------------------------------------------------------------------------------
def test_codec_round_trips_non_finite_numbers() -> None:
    value = {"a": np.array([1.0, math.nan, math.inf, -math.inf]), "b": np.int64(3), "c": True}
    line = codec.dumps(value)
    assert "NaN" in line and "\n" not in line
    back = codec.decode(codec.loads(line))
    assert back["a"][0] == 1.0 and math.isnan(back["a"][1])
    assert back["a"][2] == math.inf and back["a"][3] == -math.inf
    assert back["b"] == 3 and back["c"] is True


def test_codec_refuses_non_standard_tokens() -> None:
    with pytest.raises(ValueError, match="non-standard"):
        codec.loads('{"x": NaN}')


# -- comparison ---------------------------------------------------------------------------------
def test_compare_numbers_with_tolerance() -> None:
    tol = Tolerance(atol=1e-6, rtol=0.0)
    assert compare({"x": [1.0, 2.0]}, {"x": [1.0, 2.0 + 5e-7]}, tol) == []
    assert compare({"x": [1.0, 2.0]}, {"x": [1.0, 2.0 + 5e-6]}, tol)
    assert "shape" in compare({"x": [1.0, 2.0]}, {"x": [1.0]}, tol)[0]
    assert "missing" in compare({"x": 1.0}, {}, tol)[0]
    assert compare({"x": 1.0}, {"x": math.nan}, tol), "NaN must not compare equal to a number"


def test_compare_exact_values() -> None:
    tol = Tolerance()
    assert compare({"ok": True}, {"ok": True}, tol) == []
    assert compare({"ok": True}, {"ok": 1}, tol)
    assert compare({"gate": None}, {"gate": "distance"}, tol)
    assert compare({"id": 5}, {"id": 6}, tol)


def test_compare_quaternions_up_to_sign() -> None:
    q = [0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)]
    how = {"q": "quaternion"}
    assert compare({"q": q}, {"q": [-v for v in q]}, Tolerance(), how) == []
    assert compare({"q": q}, {"q": [0.0, 0.0, 1.0, 0.0]}, Tolerance(), how)


def test_compare_rpy_through_the_rotation() -> None:
    how = {"rpy": "rpy"}
    tol = Tolerance(atol=1e-9)
    # gimbal lock: (a, pi/2, b) and (a - b, pi/2, 0) are the same rotation
    assert (
        compare({"rpy": [0.3, math.pi / 2, -0.2]}, {"rpy": [0.5, math.pi / 2, 0.0]}, tol, how) == []
    )
    assert compare({"rpy": [0.3, 0.2, 0.1]}, {"rpy": [0.3, 0.2, 0.2]}, tol, how)


def test_compare_scaled_matrices_to_their_largest_entry() -> None:
    """A covariance of 1e10 whose zero entry comes out as rounding noise (the vector
    ekf/ekf_predict/0011: 2e-9 expected, 0 from an engine that skips structural zeros)
    agrees; an error of 1e-8 of the scale does not; elementwise comparison would refuse
    the first."""
    how = {"P": "scaled"}
    tol = Tolerance(atol=1e-9, rtol=1e-9)
    expected = {"P": [[1e10, 2.08e-9], [2.08e-9, 1e10]]}
    assert compare(expected, {"P": [[1e10, 0.0], [0.0, 1e10]]}, tol, how) == []
    assert compare(expected, {"P": [[1e10, 0.0], [0.0, 1e10]]}, tol)  # elementwise: refused
    problems = compare(expected, {"P": [[1e10 + 100.0, 0.0], [0.0, 1e10]]}, tol, how)
    assert problems and "scale of the matrix" in problems[0]
    assert compare({"P": [[1.0, 0.0]]}, {"P": [[1.0, 0.0, 0.0]]}, tol, how)  # shape
    assert compare({"P": [[float("nan")]]}, {"P": [[1.0]]}, tol, how)  # non-finite expected


def test_ekf_schemas_compare_covariances_to_their_scale() -> None:
    from agvloc.conformance.operations import operation

    for op, keys in (("ekf_predict", {"P"}), ("ekf_update", {"P", "S"}), ("ekf_step", {"P", "S"})):
        how = operation(op).compare
        assert {k for k, v in how.items() if v == "scaled"} == keys, (op, how)


# -- adapters -----------------------------------------------------------------------------------
class _CameraProjectOnly(Adapter):
    name = "partial"
    capabilities = frozenset({"camera"})

    def project_points(self, points, K, R=None, T=None, distortion=None):
        x = np.asarray(points, float)
        return {"pixels": (x[:, :2] / x[:, 2:]) * 500 + [320, 240], "depth": x[:, 2]}


def test_adapter_missing_operation_is_a_failure_not_a_skip() -> None:
    outcome = invoke(_CameraProjectOnly(), "back_project", {"pixels": [[1.0, 2.0]], "K": K})
    assert outcome.failure is not None and "no operation" in outcome.failure
    with pytest.raises(MissingOperation):
        _CameraProjectOnly().call("back_project", {})


def test_invoke_rejects_results_that_violate_the_schema() -> None:
    class Garbage(_CameraProjectOnly):
        def project_points(self, points, K, R=None, T=None, distortion=None):
            return {"pixels": "lots", "depth": [1.0]}

    outcome = invoke(Garbage(), "project_points", {"points": [[0.0, 0.0, 1.0]], "K": K})
    assert outcome.failure is not None and "schema" in outcome.failure


def test_invoke_turns_a_crash_into_a_failure_of_that_case() -> None:
    class Crashing(_CameraProjectOnly):
        def project_points(self, points, K, R=None, T=None, distortion=None):
            raise ZeroDivisionError("boom")

    outcome = invoke(Crashing(), "project_points", {"points": [[0.0, 0.0, 1.0]], "K": K})
    assert outcome.failure is not None and "ZeroDivisionError" in outcome.failure


def test_check_outcome_needs_the_right_error_kind_and_argument() -> None:
    class Rejecting(_CameraProjectOnly):
        def project_points(self, points, K, R=None, T=None, distortion=None):
            raise Rejected("invalid_argument", "K", "nope")

    outcome = invoke(Rejecting(), "project_points", {"points": [[0.0, 0.0, -1.0]], "K": K})
    assert (
        check_outcome(outcome, expected_error={"kind": "invalid_argument", "argument": "K"}) == []
    )
    assert check_outcome(outcome, expected_error={"kind": "degenerate_geometry", "argument": "K"})
    assert check_outcome(outcome, expected_error={"kind": "invalid_argument", "argument": "points"})
    assert check_outcome(outcome, expected_result={"pixels": [[320.0, 240.0]]})


def test_default_implementation_is_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("AGVLOC_IMPL", raising=False)
    monkeypatch.delenv("AGVLOC_IMPL_CMD", raising=False)
    impl = load_implementation()
    assert impl.name == "agvloc-reference"
    assert {"camera", "frames"} <= impl.capabilities


# -- the program client -------------------------------------------------------------------------
def _program(tmp_path: Path, body: str) -> list[str]:
    """A tiny protocol program: hello, then ``body`` decides each answer."""
    head = textwrap.dedent("""\
        import json, sys, time, os
        for line in sys.stdin:
            req = json.loads(line)
            if req["op"] == "hello":
                out = {"result": {"name": "toy", "version": "1", "protocol_version": "1.0",
                                  "capabilities": ["camera"]}}
            elif req["op"] == "stop":
                sys.exit(0)
            else:
        """)
    tail = '    out["id"] = req["id"]\n    print(json.dumps(out), flush=True)\n'
    source = head + textwrap.indent(textwrap.dedent(body).strip() + "\n", " " * 8) + tail
    path = tmp_path / "toy.py"
    path.write_text(source)
    return [sys.executable, str(path)]


def test_program_hello_and_answers(tmp_path: Path) -> None:
    argv = _program(tmp_path, 'out = {"result": {"echo": req["args"]["x"]}}')
    impl = ProgramImplementation(argv, timeout=5)
    try:
        assert impl.name == "toy" and impl.capabilities == {"camera"}
        assert impl.call("anything", {"x": [1.0, math.nan]})["echo"][1] == "NaN"
    finally:
        impl.close()


def test_program_timeout_fails_one_request_and_restarts(tmp_path: Path) -> None:
    body = """
    if req["args"].get("slow"):
        time.sleep(30)
    out = {"result": {"ok": True}}
    """
    impl = ProgramImplementation(_program(tmp_path, body), timeout=0.5)
    try:
        outcome_slow = invoke_raw(impl, {"slow": True})
        assert "timeout" in outcome_slow
        assert impl.call("op", {})["ok"] is True
        assert impl.restarts == 1
    finally:
        impl.close()


def test_program_crash_and_garbage_are_failures(tmp_path: Path) -> None:
    body = """
    if req["args"].get("crash"):
        os._exit(3)
    if req["args"].get("garbage"):
        print("this is not json", flush=True)
        continue
    out = {"result": {"ok": True}}
    """
    impl = ProgramImplementation(_program(tmp_path, body), timeout=5)
    try:
        assert "exited" in invoke_raw(impl, {"crash": True})
        assert "not JSON" in invoke_raw(impl, {"garbage": True})
        assert impl.call("op", {})["ok"] is True
        assert impl.restarts == 2
    finally:
        impl.close()


def invoke_raw(impl: ProgramImplementation, args: dict) -> str:
    from agvloc.conformance.implementation import ImplementationFailure

    with pytest.raises(ImplementationFailure) as info:
        impl.call("op", args)
    return str(info.value)


# -- the plugin, end to end ---------------------------------------------------------------------
def test_unclaimed_capabilities_are_skipped_and_reported(run_suite) -> None:
    report = run_suite("--impl", "agvloc.conformance.broken.camera:PrintedEq34SkewAsSy")
    frames = report["capabilities"]["frames"]
    assert sum(c["skipped"] for c in frames.values()) > 0
    assert all(c["passed"] == 0 and c["failed"] == 0 for c in frames.values())
    assert report["implementation"]["capabilities"] == ["camera"]


def test_claimed_capability_missing_operations_fails(pytester: pytest.Pytester, run_suite) -> None:
    pytester.makepyfile(
        partial=textwrap.dedent("""
        import numpy as np
        from agvloc.conformance.implementation import Adapter
        class Partial(Adapter):
            name = "partial"
            capabilities = frozenset({"camera"})
            def camera_matrix(self, K, R, T):
                return {"P": np.asarray(K) @ np.c_[np.asarray(R), np.asarray(T)]}
    """)
    )
    pytester.syspathinsert()
    report = run_suite("--impl", "partial:Partial", "--capability", "camera")
    assert report["verdict"] == "not conformant"
    messages = " ".join(f["message"] for f in report["failures"])
    assert "no operation 'project_points'" in messages
    assert report["capabilities"]["camera"]["3.7"]["passed"] > 0


def test_known_failures_file(pytester: pytest.Pytester, run_suite) -> None:
    impl = "agvloc.conformance.broken.camera:PrintedEq34SkewAsSy"
    first = run_suite("--impl", impl, "--capability", "camera")
    failing = sorted(f["id"] for f in first["failures"])
    assert failing, "the broken implementation must fail something"
    listed = pytester.path / "known.txt"
    listed.write_text(
        "# eq 3.4 skew bug, fixed in 2.0\n" + "\n".join(failing) + "\n"
        "frames/invert/0001  # a case this run does not select\n"
    )
    second = run_suite("--impl", impl, "--capability", "camera", "--known-failures", str(listed))
    assert second["verdict"] == "partially conformant (known failures)"
    assert second["totals"]["xfailed"] == len(failing)
    assert second["known_failures_unmatched"] == ["frames/invert/0001"]
    # A listed case that passes fails the run: the file cannot go stale.
    listed.write_text("camera/intrinsic_matrix/0001\n")
    third = run_suite(
        "--impl",
        "agvloc.conformance.reference_impl:ReferenceImplementation",
        "--capability",
        "camera",
        "--known-failures",
        str(listed),
    )
    assert third["totals"]["xpassed"] == 1
    assert third["verdict"] == "not conformant"


def test_report_identifies_the_implementation(run_suite) -> None:
    report = run_suite("--capability", "frames")
    assert report["schema"] == "agvloc-conformance-report"
    assert report["implementation"]["name"] == "agvloc-reference"
    assert report["harness"]["protocol_version"] == "1.0"
    assert report["environment"]["hypothesis_profile"] == "ci"
    assert report["verdict"] == "conformant"
    assert report["totals"]["passed"] == len(report["cases"])


def test_compare_nan_and_lists_of_strings() -> None:
    tol = Tolerance()
    assert compare({"p": [[1.0, math.nan]]}, {"p": [[1.0, math.nan]]}, tol) == []
    assert compare({"p": [[1.0, math.nan]]}, {"p": [[1.0, 2.0]]}, tol)
    assert compare({"p": [[1.0, 3.0]]}, {"p": [[1.0, math.nan]]}, tol)
    assert compare({"s": ["ok", "degenerate"]}, {"s": ["ok", "degenerate"]}, tol) == []
    assert compare({"s": ["ok", "degenerate"]}, {"s": ["ok", "ok"]}, tol)
    assert compare({"s": ["ok"]}, {"s": ["ok", "ok"]}, tol)
