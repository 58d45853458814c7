"""One call of an operation on the implementation under test, and its verdict.

:func:`invoke` sends the request the same way whatever the implementation
(in-process adapter or separate program), turns the result into wire form,
checks it against the operation's result schema, and returns an
:class:`Outcome`. :func:`check_outcome` compares an outcome with what a case
expects: a result within tolerance, or a rejection of the right kind naming the
right argument.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from agvloc.conformance import codec
from agvloc.conformance.compare import Tolerance, compare
from agvloc.conformance.implementation import Implementation, ImplementationFailure, Rejected
from agvloc.conformance.operations import operation

__all__ = ["Outcome", "call_ok", "check_outcome", "invoke"]


@dataclass(frozen=True)
class Outcome:
    op: str
    result: Any = None  # decoded result (non-finite strings turned into floats)
    error: Rejected | None = None
    failure: str | None = None  # crash, timeout, garbage, schema violation

    @property
    def ok(self) -> bool:
        return self.error is None and self.failure is None

    def describe(self) -> str:
        if self.failure is not None:
            return f"implementation failure: {self.failure}"
        if self.error is not None:
            return (
                f"rejected with {self.error.kind} (argument {self.error.argument!r}): "
                f"{self.error.message}"
            )
        return f"result {str(self.result)[:300]}"


def invoke(impl: Implementation, op: str, args: dict[str, Any]) -> Outcome:
    """Call ``op`` with JSON-shaped ``args``; never raises for the implementation's faults."""
    spec = operation(op)
    wire_args = codec.to_json(args)
    try:
        raw = impl.call(op, codec.decode(wire_args))
    except Rejected as exc:
        if exc.kind not in ("invalid_argument", "degenerate_geometry", "unsupported"):
            return Outcome(op, failure=f"unknown error kind {exc.kind!r}")
        return Outcome(op, error=exc)
    except ImplementationFailure as exc:
        return Outcome(op, failure=str(exc))
    except Exception as exc:  # an in-process adapter crashed: a failure of this case only
        return Outcome(op, failure=f"{type(exc).__name__}: {exc}")
    try:
        wire = codec.to_json(raw)
    except Exception as exc:
        return Outcome(op, failure=f"result cannot be encoded as JSON: {exc}")
    problems = spec.result_errors(wire)
    if problems:
        return Outcome(
            op, failure="result violates the schema of " + op + ": " + "; ".join(problems[:3])
        )
    return Outcome(op, result=codec.decode(wire))


def check_outcome(
    outcome: Outcome,
    *,
    expected_result: Any = None,
    expected_error: dict[str, Any] | None = None,
    tolerance: Tolerance | None = None,
) -> list[str]:
    """Problems with ``outcome`` against the expectation (empty = pass)."""
    if outcome.failure is not None:
        return [outcome.describe()]
    if expected_error is not None:
        if outcome.error is None:
            return [
                f"expected rejection {expected_error.get('kind')} naming "
                f"{expected_error.get('argument')!r}, got {outcome.describe()}"
            ]
        problems = []
        if outcome.error.kind != expected_error["kind"]:
            problems.append(
                f"expected error kind {expected_error['kind']!r}, got {outcome.describe()}"
            )
        want_arg = expected_error.get("argument")
        if want_arg is not None and outcome.error.argument != want_arg:
            problems.append(
                f"error must name argument {want_arg!r}, named {outcome.error.argument!r}"
            )
        return problems
    if outcome.error is not None:
        return [f"valid input {outcome.describe()}"]
    how = operation(outcome.op).compare
    return compare(expected_result, outcome.result, tolerance or Tolerance(), how)


def call_ok(impl: Implementation, op: str, args: dict[str, Any]) -> Any:
    """Invoke and return the result, failing the test if the call did not succeed.

    For property tests, where a valid input must give a result.
    """
    outcome = invoke(impl, op, args)
    if not outcome.ok:
        raise AssertionError(f"{op}: {outcome.describe()}")
    return outcome.result
