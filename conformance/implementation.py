"""What the suite tests: an implementation, in-process or as a separate program.

An implementation is any object with

- ``name`` and ``version`` (strings),
- ``capabilities`` (a set of capability names it claims, see ``protocol.md``),
- ``call(op, args) -> result``: ``args`` and ``result`` are JSON-shaped values
  (dicts of numbers, lists, strings, booleans; non-finite numbers as the
  strings of :mod:`agvloc.conformance.codec`); a rejected input raises
  :class:`Rejected`,
- ``close()``.

In-process Python implementations subclass :class:`Adapter` and write one
method per operation, named after it, taking the operation's arguments as
keyword arguments. Separate programs are wrapped by
:class:`agvloc.conformance.program.ProgramImplementation`. Both expose exactly the same
operations, so the suite cannot tell them apart; :mod:`agvloc.conformance.loading` makes
either from a spec or a command.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

__all__ = [
    "ERROR_KINDS",
    "Adapter",
    "Implementation",
    "ImplementationFailure",
    "MissingOperation",
    "Rejected",
]

#: Error kinds an implementation may answer with (``protocol.md``).
ERROR_KINDS = ("invalid_argument", "degenerate_geometry", "unsupported")


class Rejected(Exception):
    """The implementation refused the input, as the protocol's ``error`` answer.

    ``kind`` is one of :data:`ERROR_KINDS`; ``argument`` names the offending argument.
    """

    def __init__(self, kind: str, argument: str | None = None, message: str = "") -> None:
        self.kind = kind
        self.argument = argument
        self.message = message
        super().__init__(f"{kind}({argument}): {message}")

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "argument": self.argument, "message": self.message}


class ImplementationFailure(Exception):
    """The implementation did not answer properly: it crashed, timed out or sent garbage."""


class MissingOperation(ImplementationFailure):
    """A claimed capability lacks one of its operations."""


@runtime_checkable
class Implementation(Protocol):
    name: str
    version: str
    capabilities: frozenset[str]

    def call(self, op: str, args: dict[str, Any]) -> Any: ...

    def close(self) -> None: ...


class Adapter:
    """Base class for in-process Python implementations.

    Subclasses set ``name``, ``version``, ``capabilities`` and define one method
    per operation of each claimed capability, e.g.::

        class MyCamera(Adapter):
            name = "mycam"
            version = "1.2"
            capabilities = frozenset({"camera"})

            def project_points(self, points, K, R=None, T=None, distortion=None):
                ...
                return {"pixels": pixels, "depth": depth}

    Arguments arrive as JSON values (lists; use ``numpy.asarray``), results may
    hold numpy arrays. Raise :class:`Rejected` to refuse an input.
    """

    name: str = "unnamed"
    version: str = "0"
    capabilities: frozenset[str] = frozenset()

    def call(self, op: str, args: dict[str, Any]) -> Any:
        method = getattr(self, op, None)
        if method is None or op.startswith("_") or op in {"call", "close"}:
            raise MissingOperation(f"{self.name} has no operation {op!r}")
        return method(**args)

    def close(self) -> None:
        return None
