"""The C++ example (``examples/cpp/frames_impl.cpp``) is a conformant ``frames`` implementation.

The file is compiled with g++ (``-O2 -std=c++17 -Wall -Wextra -Werror``), run through the whole
conformance suite as a separate program (``--impl-cmd``), and fed garbage directly to check that
it answers errors and keeps running. A machine without g++ or nlohmann/json fails these tests
(it does not skip them): the project's setup installs ``g++`` and ``nlohmann-json3-dev``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

SOURCE = Path(__file__).resolve().parents[1] / "examples" / "cpp" / "frames_impl.cpp"
CXXFLAGS = ["-O2", "-std=c++17", "-Wall", "-Wextra", "-Werror"]
RunSuite = Callable[..., dict[str, Any]]


@pytest.fixture(scope="module")
def binary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``frames_impl.cpp`` compiled into a temporary directory (once per module)."""
    compiler = shutil.which("g++")
    if compiler is None:
        pytest.fail("g++ is not installed (apt-get install -y g++): it builds the C++ example")
    if not Path("/usr/include/nlohmann/json.hpp").exists():
        # Another include path may still provide it; the compiler has the last word below.
        header_hint = " (no /usr/include/nlohmann/json.hpp: apt-get install -y nlohmann-json3-dev)"
    else:
        header_hint = ""
    out = tmp_path_factory.mktemp("cpp") / "frames_impl"
    build = subprocess.run(
        [compiler, *CXXFLAGS, str(SOURCE), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if build.returncode != 0:
        pytest.fail(f"g++ failed on {SOURCE.name}{header_hint}:\n{build.stderr[-3000:]}")
    return out


def test_cpp_example_is_conformant(run_suite: RunSuite, binary: Path) -> None:
    report = run_suite("--impl-cmd", str(binary), "--capability", "frames")
    assert report["implementation"]["kind"] == "program"
    assert report["implementation"]["capabilities"] == ["frames"]
    assert report["verdict"] == "conformant", report["failures"][:3]
    frames_cases = [c for c in report["cases"] if c["capability"] == "frames"]
    # Every operation's vectors and properties ran (167 cases when this was written).
    assert len(frames_cases) >= 150
    not_passed = [c for c in frames_cases if c["outcome"] != "passed"]
    assert not not_passed, not_passed[:3]
    assert report["implementation"]["restarts"] == 0


def _converse(binary: Path, lines: list[str]) -> tuple[list[dict[str, Any]], int]:
    """Send ``lines`` to the program; return its answers (one JSON object each) and exit code."""
    done = subprocess.run(
        [str(binary)],
        input="\n".join(lines) + "\n",
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    answers = [json.loads(line) for line in done.stdout.splitlines()]
    return answers, done.returncode


def test_cpp_example_survives_garbage(binary: Path) -> None:
    identity = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    lines = [
        json.dumps({"id": 0, "op": "hello", "args": {"protocol_version": "1.0"}}),
        "this is not JSON",
        '{"id": 2, "op": "quaternion_to_matrix", "args": {"q": [NaN, 0, 0, 1]}}',  # bare NaN
        json.dumps({"id": 3, "op": "no_such_op", "args": {}}),
        json.dumps({"id": 4, "op": "quaternion_to_matrix", "args": {"q": "abcd"}}),
        json.dumps({"id": 5, "op": "invert", "args": {"R_a_b": identity, "t_a_b": [1, True, 3]}}),
        json.dumps({"id": 6, "op": "compose", "args": [1, 2]}),
        json.dumps([1, 2, 3]),
        json.dumps({"id": 8, "op": "matrix_to_rpy", "args": {"R": [[1, 0, 0], [0, 1], [0, 0, 1]]}}),
        json.dumps({"id": 9, "op": "gated_vehicle_pose", "args": {"R_t_c": None}}),
        # After all that, a real request still gets the right answer: 90 deg about z.
        json.dumps({"id": 10, "op": "quaternion_to_matrix", "args": {"q": [0, 0, 1, 1]}}),
        json.dumps({"id": 11, "op": "stop", "args": {}}),
        json.dumps({"id": 12, "op": "hello", "args": {}}),  # after stop: never answered
    ]
    answers, code = _converse(binary, lines)
    assert code == 0
    assert [a["id"] for a in answers] == [0, None, None, 3, 4, 5, 6, None, 8, 9, 10, 11]
    hello = answers[0]["result"]
    assert hello["capabilities"] == ["frames"] and hello["protocol_version"] == "1.0"
    by_id = {a["id"]: a for a in answers if a["id"] is not None}
    assert answers[1]["error"]["kind"] == "invalid_argument"
    assert answers[2]["error"]["kind"] == "invalid_argument"  # NaN token is not JSON
    assert by_id[3]["error"]["kind"] == "unsupported"
    for request_id, argument in [(4, "q"), (5, "t_a_b"), (6, "args"), (8, "R"), (9, "R_t_c")]:
        error = by_id[request_id]["error"]
        assert (error["kind"], error["argument"]) == ("invalid_argument", argument), error
        assert error["message"]
    assert answers[7]["error"]["kind"] == "invalid_argument"
    # Hand-worked: q = (0, 0, 1, 1) normalizes to 90 deg about z.
    R = by_id[10]["result"]["R"]
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], rtol=0, atol=1e-15)
    assert by_id[11] == {"id": 11, "result": {}}
