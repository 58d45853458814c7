"""The harness side of the JSON-lines protocol (see ``protocol.md``).

A separate program is started with its command line; the harness writes one
request per line on its standard input and reads one answer per line from its
standard output. A request that times out, a crash, or an answer that is not
the protocol's fails that request only: the program is killed and started
again (with a new hello) for the next request, so a long run goes on.
"""

from __future__ import annotations

import collections
import queue
import subprocess
import threading
from typing import Any

from conformance import codec
from conformance.implementation import ERROR_KINDS, ImplementationFailure, Rejected

__all__ = ["PROTOCOL_VERSION", "ProgramImplementation"]

#: Version of the protocol spoken by this harness (``protocol.md``).
PROTOCOL_VERSION = "1.0"


class _Process:
    """One running instance of the program, with threads draining its pipes."""

    def __init__(self, argv: list[str]) -> None:
        self.popen = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.stderr: collections.deque[str] = collections.deque(maxlen=40)
        threading.Thread(target=self._read_stdout, daemon=True).start()
        threading.Thread(target=self._read_stderr, daemon=True).start()

    def _read_stdout(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.put(line)
        self.lines.put(None)  # end of stream

    def _read_stderr(self) -> None:
        assert self.popen.stderr is not None
        for line in self.popen.stderr:
            self.stderr.append(line.rstrip("\n"))

    def send(self, line: str) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write(line + "\n")
        self.popen.stdin.flush()

    def receive(self, timeout: float) -> str:
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            raise ImplementationFailure(f"no answer within {timeout:g} s (timeout)") from None
        if line is None:
            code = self.popen.poll()
            tail = " | ".join(list(self.stderr)[-5:])
            raise ImplementationFailure(f"program exited (code {code}); stderr: {tail}")
        return line

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
        try:
            self.popen.wait(timeout=5)
        except subprocess.TimeoutExpired:  # pragma: no cover - a zombie we cannot reap
            pass
        for pipe in (self.popen.stdin, self.popen.stdout, self.popen.stderr):
            if pipe is not None:
                try:
                    pipe.close()
                except OSError:  # pragma: no cover
                    pass


class ProgramImplementation:
    """An implementation that is a separate program speaking the protocol."""

    def __init__(self, argv: list[str], timeout: float = 10.0) -> None:
        self.argv = argv
        self.timeout = timeout
        self.restarts = 0
        self._process: _Process | None = None
        self._next_id = 1
        hello = self._start()
        self.name = str(hello.get("name", "unnamed"))
        self.version = str(hello.get("version", "0"))
        self.capabilities = frozenset(str(c) for c in hello.get("capabilities", []))
        self.protocol_version = str(hello.get("protocol_version", "?"))

    # -- process management ----------------------------------------------------------
    def _start(self) -> dict[str, Any]:
        self._process = _Process(self.argv)
        try:
            result = self._exchange("hello", {"protocol_version": PROTOCOL_VERSION})
        except Rejected as exc:
            self._kill()
            raise ImplementationFailure(f"hello refused: {exc}") from None
        except ImplementationFailure:
            self._kill()
            raise
        if not isinstance(result, dict) or "capabilities" not in result:
            self._kill()
            raise ImplementationFailure(f"hello answer lacks capabilities: {result!r}")
        return result

    def _kill(self) -> None:
        if self._process is not None:
            self._process.kill()
            self._process = None

    # -- one exchange ----------------------------------------------------------------
    def _exchange(self, op: str, args: dict[str, Any]) -> Any:
        assert self._process is not None
        request_id = self._next_id
        self._next_id += 1
        try:
            self._process.send(codec.dumps({"id": request_id, "op": op, "args": args}))
        except (BrokenPipeError, OSError) as exc:
            raise ImplementationFailure(f"cannot write to program: {exc}") from None
        line = self._process.receive(self.timeout)
        try:
            answer = codec.loads(line)
        except ValueError as exc:
            raise ImplementationFailure(f"answer is not JSON ({exc}): {line[:200]!r}") from None
        if not isinstance(answer, dict) or answer.get("id") != request_id:
            raise ImplementationFailure(
                f"answer does not match request {request_id}: {line[:200]!r}"
            )
        if "error" in answer:
            error = answer["error"]
            if not isinstance(error, dict) or error.get("kind") not in ERROR_KINDS:
                raise ImplementationFailure(f"malformed error answer: {line[:200]!r}")
            raise Rejected(str(error["kind"]), error.get("argument"), str(error.get("message", "")))
        if "result" not in answer:
            raise ImplementationFailure(f"answer has neither result nor error: {line[:200]!r}")
        return answer["result"]  # wire form; the harness validates, then decodes

    def call(self, op: str, args: dict[str, Any]) -> Any:
        """Send one request; restart the program first if the last one broke it."""
        if self._process is None:
            self.restarts += 1
            self._start()
        try:
            return self._exchange(op, codec.to_json(args))
        except ImplementationFailure:
            self._kill()  # the next call starts a fresh process
            raise

    def close(self) -> None:
        if self._process is not None:
            try:
                self._process.send(codec.dumps({"id": self._next_id, "op": "stop", "args": {}}))
                self._process.popen.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                pass
            self._kill()
