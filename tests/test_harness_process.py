"""The program client under hostile programs: wrappers, helpers, hangs and crashes.

Each test runs ``python -m agvloc.conformance --impl-cmd ...`` as a subprocess on a toy
``frames`` program (standard library only, so a restart is cheap) that answers
``invert`` correctly and misbehaves on ``vehicle_in_camera``. The run must end,
fail only the misbehaving op's cases, and leave no process behind: the toy and
any helper it starts write their pid and process group to a file, checked
after the run.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BAD_OP = "vehicle_in_camera"
# Six invert cases (which the toy gets right) and two of the misbehaving op.
SELECTION = f"test_vector and (invert or {BAD_OP}/0001 or {BAD_OP}/0002)"
GOOD = {f"frames/invert/{i:04d}" for i in range(1, 7)}
BAD = {f"frames/{BAD_OP}/0001", f"frames/{BAD_OP}/0002"}
RUN_TIMEOUT = 120  # s: the whole run takes a few seconds; the unfixed harness hangs forever

TOY = textwrap.dedent('''\
    """A toy frames implementation; argv: mode, bad op, pid file."""
    import json, os, signal, subprocess, sys, time

    MODE, BAD_OP, PIDS = sys.argv[1], sys.argv[2], sys.argv[3]
    HELPER = (
        "import signal, sys, time\\n"
        "if sys.argv[1] == 'ignore':\\n"
        "    signal.signal(signal.SIGTERM, signal.SIG_IGN)\\n"
        "time.sleep(3600)\\n"
    )

    def note(pid):
        with open(PIDS, "a") as f:
            f.write(f"{pid} {os.getpgid(pid)}\\n")

    def invert(args):
        R, t = args["R_a_b"], args["t_a_b"]
        if len(t) != 3:
            return {"error": {"kind": "invalid_argument", "argument": "t_a_b", "message": "len"}}
        Rt = [[R[j][i] for j in range(3)] for i in range(3)]
        return {"result": {"R_b_a": Rt, "t_b_a": [-sum(Rt[i][j] * t[j] for j in range(3))
                                                   for i in range(3)]}}

    note(os.getpid())
    if MODE.startswith("helper"):
        # A helper that inherits (and so holds) our stdout, as a logger or a server might.
        helper = subprocess.Popen(
            [sys.executable, "-c", HELPER, "ignore" if "ignore" in MODE else "die"]
        )
        note(helper.pid)
    for line in sys.stdin:
        req = json.loads(line)
        op = req["op"]
        if op == "hello":
            out = {"result": {"name": "toy", "version": "1", "protocol_version": "1.0",
                              "capabilities": ["frames"]}}
        elif op == "stop":
            sys.exit(0)
        elif op == BAD_OP and MODE.endswith("hang"):
            time.sleep(3600)
        elif op == BAD_OP and MODE.endswith("crash"):
            os._exit(3)
        elif op == "invert":
            out = invert(req["args"])
        else:
            out = {"error": {"kind": "unsupported", "argument": None, "message": op}}
        out["id"] = req["id"]
        sys.stdout.write(json.dumps(out) + "\\n")
        sys.stdout.flush()
''')


def _state(pid: int) -> str | None:
    """The process's state letter from /proc, or None when it does not exist."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return stat.rsplit(")", 1)[1].split()[0]


def _alive(pid: int) -> bool:
    # A zombie is dead: it only waits for its (new) parent to reap it.
    return _state(pid) not in (None, "Z")


def _group_members(pgids: set[int]) -> list[int]:
    """Live processes of the given process groups (field 5 of /proc/<pid>/stat)."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) in pgids and fields[0] != "Z":
            members.append(int(entry.name))
    return members


def _recorded(pid_file: Path) -> tuple[set[int], set[int]]:
    pids, pgids = set(), set()
    if pid_file.exists():
        for line in pid_file.read_text().split("\n"):
            if line.strip():
                pid, pgid = map(int, line.split())
                pids.add(pid)
                pgids.add(pgid)
    return pids, pgids


def _leftovers(pid_file: Path) -> list[int]:
    """Processes the toys started that are still alive, after a generous wait.

    SIGKILL is asynchronous: a killed process may show in /proc for a moment.
    """
    pids, pgids = _recorded(pid_file)
    # The group scan is meaningful only for groups of their own (checked by the caller);
    # never count this test's own group.
    pgids.discard(os.getpgrp())
    deadline = time.monotonic() + 10
    while True:
        left = sorted({p for p in pids if _alive(p)} | set(_group_members(pgids)))
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


def _kill_recorded(pid_file: Path) -> None:
    """Clean up after a failing (unfixed) harness: kill what the toys started, by pid."""
    pids, _ = _recorded(pid_file)
    for pid in pids:
        if _alive(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _run(tmp_path: Path, mode: str, *, wrap: bool) -> tuple[subprocess.CompletedProcess[str], dict]:
    toy = tmp_path / "toy.py"
    toy.write_text(TOY)
    pid_file = tmp_path / "pids.txt"
    command = shlex.join([sys.executable, str(toy), mode, BAD_OP, str(pid_file)])
    if wrap:
        # A launcher that stays the parent (no exec of the last command): the toy is a
        # grandchild of the harness, as behind a wrapper script.
        command = shlex.join(["sh", "-c", command + "; echo launcher done >&2"])
    report = tmp_path / "report.json"
    argv = [
        sys.executable,
        "-m",
        "agvloc.conformance",
        "--impl-cmd",
        command,
        "--impl-timeout",
        "2",
        "--capability",
        "frames",
        "--report",
        str(report),
        "--",
        "-k",
        SELECTION,
    ]
    try:
        proc = subprocess.run(
            argv, cwd=ROOT, capture_output=True, text=True, timeout=RUN_TIMEOUT, check=False
        )
    except subprocess.TimeoutExpired:
        _kill_recorded(pid_file)
        pytest.fail(f"the run did not finish within {RUN_TIMEOUT} s (deadlock)")
    try:
        left = _leftovers(pid_file)
    finally:
        _kill_recorded(pid_file)
    assert not left, f"processes left behind: {left}"
    _, pgids = _recorded(pid_file)
    assert os.getpgrp() not in pgids, "the program must run in a process group of its own"
    assert report.exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc, json.loads(report.read_text())


def _check_only_bad_op_failed(proc: subprocess.CompletedProcess[str], report: dict) -> None:
    outcomes = {c["id"]: c["outcome"] for c in report["cases"]}
    assert set(outcomes) == GOOD | BAD, sorted(outcomes)
    assert {cid for cid, o in outcomes.items() if o == "failed"} == BAD, report["failures"]
    assert {cid for cid, o in outcomes.items() if o == "passed"} == GOOD
    assert proc.returncode == 1, proc.stderr[-2000:]


@pytest.mark.parametrize(
    ("mode", "wrap", "symptom"),
    [
        ("hang", True, "timeout"),
        ("crash", True, "exited"),
        ("helper-hang", False, "timeout"),
        ("helper-ignore-crash", True, "timeout"),  # the helper holds stdout: no end of file
    ],
    ids=["sh-hang", "sh-crash", "helper-hang", "sh-helper-ignoring-sigterm-crash"],
)
def test_a_misbehaving_program_fails_its_op_only_and_leaves_no_process(
    tmp_path: Path, mode: str, wrap: bool, symptom: str
) -> None:
    proc, report = _run(tmp_path, mode, wrap=wrap)
    _check_only_bad_op_failed(proc, report)
    for failure in report["failures"]:
        assert symptom in failure["message"], failure
    # Each failed case kills the program; the next request starts it again.
    restarts = report["implementation"]["restarts"]
    assert restarts >= len(BAD) - 1
    pids, _ = _recorded(tmp_path / "pids.txt")
    assert len(pids) == (restarts + 1) * (2 if mode.startswith("helper") else 1)


def test_a_program_that_stops_reading_cannot_block_the_harness(tmp_path: Path) -> None:
    """A request larger than the pipe's buffer, to a program that no longer reads its input,
    fails on the timeout instead of blocking the write forever."""
    from agvloc.conformance.implementation import ImplementationFailure
    from agvloc.conformance.program import ProgramImplementation

    toy = tmp_path / "deaf.py"
    toy.write_text(
        textwrap.dedent("""\
            import json, sys, time
            req = json.loads(sys.stdin.readline())
            print(json.dumps({"id": req["id"], "result": {"name": "deaf", "version": "1",
                  "protocol_version": "1.0", "capabilities": ["frames"]}}), flush=True)
            time.sleep(3600)  # and never reads again
            """)
    )
    impl = ProgramImplementation([sys.executable, str(toy)], timeout=1)
    failure: list[BaseException] = []

    def call() -> None:
        try:
            impl.call("invert", {"R_a_b": [[0.5] * 3] * 3, "t_a_b": [0.25] * 300_000})
        except BaseException as exc:  # handed to the test thread
            failure.append(exc)

    worker = threading.Thread(target=call, daemon=True)  # so that a hang cannot hang the test
    worker.start()
    worker.join(timeout=60)
    try:
        assert not worker.is_alive(), "the write blocked past the timeout"
        assert failure and isinstance(failure[0], ImplementationFailure), failure
        assert "did not read its request" in str(failure[0])
    finally:
        if not worker.is_alive():
            impl.close()
        elif impl._process is not None:  # the unfixed harness: end the toy by its pid
            os.kill(impl._process.popen.pid, signal.SIGKILL)
