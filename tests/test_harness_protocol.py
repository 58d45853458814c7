"""The program client's reading of the protocol: stray output, late answers, versions.

A toy program (standard library only) answers ``a``, ``b`` and a correct
``invert`` and breaks one rule, chosen by ``TOY_MODE`` (once, not again after
a restart, with ``TOY_ONCE``); ``TOY_PROTOCOL`` is the protocol version its
hello states. The unit tests drive
:class:`ProgramImplementation` directly; the end-to-end ones run
``python -m agvloc.conformance`` and read the report.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from agvloc.conformance.implementation import ImplementationFailure
from agvloc.conformance.program import ProgramImplementation, ProtocolMismatch

ROOT = Path(__file__).resolve().parents[1]
RUN_TIMEOUT = 120  # s, for a whole conformance run of a few cases

TOY = textwrap.dedent("""\
    import json, os, sys, time

    MODE = os.environ.get("TOY_MODE", "")
    KIND, _, OP = MODE.partition(":")
    VERSION = os.environ.get("TOY_PROTOCOL", "1.0")
    GO = os.environ.get("TOY_GO", "")
    ONCE = os.environ.get("TOY_ONCE", "")  # if set: misbehave in the first process only
    if ONCE and os.path.exists(ONCE):
        KIND = ""
    elif ONCE:
        open(ONCE, "w").close()

    def invert(args):
        R, t = args["R_a_b"], args["t_a_b"]
        if len(t) != 3:
            return {"error": {"kind": "invalid_argument", "argument": "t_a_b", "message": "len"}}
        Rt = [[R[j][i] for j in range(3)] for i in range(3)]
        return {"result": {"R_b_a": Rt, "t_b_a": [-sum(Rt[i][j] * t[j] for j in range(3))
                                                   for i in range(3)]}}

    first, done = None, False  # our answer to the first request of OP; repeated yet?
    for line in sys.stdin:
        req = json.loads(line)
        op = req["op"]
        if op == "stop":
            sys.exit(0)
        if op == "hello":
            hello = {"name": "toy", "version": "1", "capabilities": ["frames"]}
            if VERSION != "none":
                hello["protocol_version"] = VERSION
            out = {"result": hello}
        elif op == "invert":
            out = invert(req["args"])
        else:
            out = {"result": {"op": op}}
        out["id"] = req["id"]
        text = json.dumps(out) + "\\n"
        before = after = ""
        if KIND == "garbage-before" and op == OP:
            before = "garbage\\n"
        if KIND == "again" and first is not None and not done:
            before, done = first, True  # our earlier answer once more, then this one
        if op == OP and first is None and KIND in ("again", "stray-with", "stray-later"):
            first = text
            if KIND == "stray-with":
                after = "debug: stray\\n"  # in the same write as the answer
        sys.stdout.write(before + text + after)
        sys.stdout.flush()
        if KIND in ("stray-later", "exit-later") and op == OP and GO:
            while not os.path.exists(GO):  # the test says when
                time.sleep(0.01)
            if KIND == "exit-later":
                sys.exit(0)  # unasked
            sys.stdout.write("debug: late stray\\n")
            sys.stdout.flush()
            GO = ""
""")


@pytest.fixture
def toy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    path = tmp_path / "toy.py"
    path.write_text(TOY)

    def start(mode: str = "", protocol: str = "1.0", **env: str) -> list[str]:
        monkeypatch.setenv("TOY_MODE", mode)
        monkeypatch.setenv("TOY_PROTOCOL", protocol)
        for key, value in env.items():
            monkeypatch.setenv(key, value)
        return [sys.executable, str(path)]

    return start


def _open(argv: list[str]) -> ProgramImplementation:
    return ProgramImplementation(argv, timeout=10)


# -- stray output and late answers -------------------------------------------------------------
def test_a_stray_line_written_with_an_answer_fails_that_request_not_the_next(toy) -> None:
    impl = _open(toy("stray-with:a"))
    try:
        with pytest.raises(ImplementationFailure, match=r"followed by 1 stray line.*debug: stray"):
            impl.call("a", {})
        assert impl.call("b", {}) == {"op": "b"}  # the next, innocent request
    finally:
        impl.close()


def test_a_stray_line_found_before_the_next_request_is_pinned_on_the_earlier_case(
    toy, tmp_path: Path
) -> None:
    go = tmp_path / "go"
    impl = _open(toy("stray-later:a", TOY_GO=str(go)))
    try:
        impl.current_case = "toy/a/0001"
        assert impl.call("a", {}) == {"op": "a"}  # the stray line is not written yet
        go.touch()
        _wait_until_read(impl)
        impl.current_case = "toy/b/0001"
        assert impl.call("b", {}) == {"op": "b"}
        assert len(impl.violations) == 1
        violation = impl.violations[0]
        assert (violation["op"], violation["case"]) == ("a", "toy/a/0001")
        assert "debug: late stray" in violation["message"]
        assert impl.restarts == 0
    finally:
        impl.close()


def _wait_until_read(impl: ProgramImplementation) -> None:
    """Wait (generously) until the harness has read what the toy wrote after its answer,
    so that it is found before the next request is sent; the private queue is the only
    way to know."""
    deadline = time.monotonic() + 30
    while impl._process._chunks.empty() and time.monotonic() < deadline:  # type: ignore[union-attr]
        time.sleep(0.01)


def test_an_unasked_exit_after_an_answer_is_pinned_on_that_case(toy, tmp_path: Path) -> None:
    go = tmp_path / "go"
    impl = _open(toy("exit-later:a", TOY_GO=str(go), TOY_ONCE=str(tmp_path / "once")))
    try:
        impl.current_case = "toy/a/0001"
        assert impl.call("a", {}) == {"op": "a"}
        go.touch()
        _wait_until_read(impl)
        impl.current_case = "toy/b/0001"
        assert impl.call("b", {}) == {"op": "b"}  # on a restarted program
        assert impl.restarts == 1
        assert [(v["op"], v["case"]) for v in impl.violations] == [("a", "toy/a/0001")]
        assert "program exited (code 0)" in impl.violations[0]["message"]
    finally:
        impl.close()


def test_a_late_second_answer_is_pinned_on_its_request(toy) -> None:
    impl = _open(toy("again:a"))
    try:
        impl.current_case = "toy/a/0001"
        assert impl.call("a", {}) == {"op": "a"}
        impl.current_case = "toy/b/0001"
        assert impl.call("b", {}) == {"op": "b"}  # read past the stale answer
        assert [(v["op"], v["case"]) for v in impl.violations] == [("a", "toy/a/0001")]
        assert "second answer" in impl.violations[0]["message"]
    finally:
        impl.close()


def test_garbage_before_an_answer_fails_that_request_and_names_the_previous_one(toy) -> None:
    impl = _open(toy("garbage-before:b"))
    try:
        impl.current_case = "toy/a/0001"
        impl.call("a", {})
        impl.current_case = "toy/b/0001"
        with pytest.raises(ImplementationFailure) as info:
            impl.call("b", {})
        assert "not JSON" in str(info.value)
        assert "after the answer to request 2 (a, case toy/a/0001)" in str(info.value)
    finally:
        impl.close()


# -- the protocol version -----------------------------------------------------------------------
@pytest.mark.parametrize("spoken", ["2.0", "0.9", "none"])
def test_another_major_version_is_refused(toy, spoken: str) -> None:
    with pytest.raises(ProtocolMismatch) as info:
        _open(toy(protocol=spoken))
    message = str(info.value)
    assert "this harness speaks protocol 1.0" in message
    assert (f"'{spoken}'" in message) if spoken != "none" else ("does not say" in message)


def test_a_newer_minor_version_is_accepted_and_recorded(toy) -> None:
    impl = _open(toy(protocol="1.4"))
    try:
        assert impl.protocol_version == "1.4"
        assert impl.call("a", {}) == {"op": "a"}
    finally:
        impl.close()


# -- end to end: the report ---------------------------------------------------------------------
def _conformance(tmp_path: Path, argv: list[str], *, selection: str) -> tuple[int, str, dict]:
    report = tmp_path / "report.json"
    command = shlex.join(argv)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "agvloc.conformance",
            "--impl-cmd",
            command,
            "--capability",
            "frames",
            "--impl-timeout",
            "10",
            "--report",
            str(report),
            "--",
            "-k",
            selection,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT,
        check=False,
        env=os.environ,
    )
    assert report.exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc.returncode, proc.stdout, json.loads(report.read_text())


INVERT = {f"frames/invert/{i:04d}" for i in range(1, 7)}


def test_the_report_pins_a_stray_line_on_the_case_that_wrote_it(toy, tmp_path: Path) -> None:
    code, _, report = _conformance(
        tmp_path,
        toy("stray-with:invert", protocol="1.3", TOY_ONCE=str(tmp_path / "once")),
        selection="test_vector and invert",
    )
    outcomes = {c["id"]: c["outcome"] for c in report["cases"]}
    assert set(outcomes) == INVERT
    assert [f["id"] for f in report["failures"]] == ["frames/invert/0001"], report["failures"]
    assert "stray line" in report["failures"][0]["message"]
    assert code == 1
    assert report["implementation"]["protocol_version"] == "1.3"  # what the program spoke
    assert report["harness"]["protocol_version"] == "1.0"


def test_the_report_pins_a_late_answer_on_its_case(toy, tmp_path: Path) -> None:
    """pytest sees every case pass (the late answer is found during the next case); the
    report fails the case the late answer belongs to, and so does the exit code."""
    code, stdout, report = _conformance(
        tmp_path,
        toy("again:invert", TOY_ONCE=str(tmp_path / "once")),
        selection="test_vector and invert",
    )
    assert [f["id"] for f in report["failures"]] == ["frames/invert/0001"], report["failures"]
    assert "protocol violation" in report["failures"][0]["message"]
    assert [v["case"] for v in report["protocol_violations"]] == ["frames/invert/0001"]
    assert report["verdict"] == "not conformant"
    assert "protocol violations" in stdout
    assert code == 1


def test_the_report_says_why_a_program_of_another_major_version_was_refused(
    toy, tmp_path: Path
) -> None:
    code, stdout, report = _conformance(
        tmp_path, toy(protocol="2.0"), selection="test_vector and invert/0001"
    )
    impl = report["implementation"]
    assert "speaks '2.0'" in impl["load_error"] and "protocol 1.0" in impl["load_error"]
    assert impl["protocol_version"] == "2.0"
    assert report["verdict"] == "not conformant (implementation could not be loaded)"
    assert "load error: ProtocolMismatch" in stdout
    assert code == 1
