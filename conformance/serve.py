"""Serve a Python implementation over the JSON-lines protocol (``protocol.md``).

``python -m agvloc.conformance.serve --impl module:object`` turns any in-process
implementation into a separate program. The suite uses it to prove that the
protocol path and the in-process path give the same verdicts, and it is a
worked example of the program side for implementers in other languages.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from typing import IO, Any

from agvloc.conformance import codec
from agvloc.conformance.implementation import (
    Implementation,
    MissingOperation,
    Rejected,
)
from agvloc.conformance.loading import load_python_implementation
from agvloc.conformance.program import PROTOCOL_VERSION

__all__ = ["main", "serve"]


def _answer(impl: Implementation, request: dict[str, Any]) -> dict[str, Any]:
    request_id = request.get("id")
    op = request.get("op")
    args = codec.decode(request.get("args", {}))
    if op == "hello":
        return {
            "id": request_id,
            "result": {
                "name": impl.name,
                "version": impl.version,
                "protocol_version": PROTOCOL_VERSION,
                "capabilities": sorted(impl.capabilities),
            },
        }
    try:
        return {"id": request_id, "result": codec.to_json(impl.call(str(op), args))}
    except Rejected as exc:
        return {"id": request_id, "error": exc.to_json()}
    except MissingOperation as exc:
        return {
            "id": request_id,
            "error": {"kind": "unsupported", "argument": None, "message": str(exc)},
        }


def serve(impl: Implementation, stdin: IO[str], stdout: IO[str]) -> int:
    """Answer requests until ``stop`` or end of input. Returns the exit code."""
    for line in stdin:
        if not line.strip():
            continue
        request = codec.loads(line)
        if request.get("op") == "stop":
            stdout.write(codec.dumps({"id": request.get("id"), "result": {}}) + "\n")
            stdout.flush()
            return 0
        try:
            answer = _answer(impl, request)
            text = codec.dumps(answer)
        except Exception:  # a crash of the implementation: say so and go on
            traceback.print_exc(file=sys.stderr)
            text = codec.dumps(
                {
                    "id": request.get("id"),
                    "error": {"kind": "unsupported", "argument": None, "message": "internal error"},
                }
            )
        stdout.write(text + "\n")
        stdout.flush()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impl", default=None, help="module:object (default: the reference)")
    options = parser.parse_args(argv)
    impl = load_python_implementation(options.impl)
    try:
        return serve(impl, sys.stdin, sys.stdout)
    finally:
        impl.close()


if __name__ == "__main__":
    sys.exit(main())
