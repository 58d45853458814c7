"""What the suite tests: an implementation, in-process or as a separate program.

An implementation is any object with

- ``name`` and ``version`` (strings),
- ``capabilities`` (a set of capability names it claims, see ``protocol.md``),
- ``call(op, args) -> result``: ``args`` and ``result`` are JSON-shaped values
  (dicts of numbers, lists, strings, booleans; non-finite numbers as the
  strings of :mod:`conformance.codec`); a rejected input raises
  :class:`Rejected`,
- ``close()``.

In-process Python implementations subclass :class:`Adapter` and write one
method per operation, named after it, taking the operation's arguments as
keyword arguments. Separate programs are wrapped by
:class:`conformance.program.ProgramImplementation`. Both expose exactly the same
operations, so the suite cannot tell them apart.
"""

from __future__ import annotations

import os
import pkgutil
import shlex
from collections.abc import Iterable
from typing import Any, Protocol, runtime_checkable

__all__ = [
    "ERROR_KINDS",
    "Adapter",
    "Implementation",
    "ImplementationFailure",
    "MissingOperation",
    "Rejected",
    "load_implementation",
    "load_python_implementation",
]

#: Error kinds an implementation may answer with (``protocol.md``).
ERROR_KINDS = ("invalid_argument", "degenerate_geometry", "unsupported")

DEFAULT_IMPLEMENTATION = "conformance.reference_impl:ReferenceImplementation"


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


def _instantiate(obj: Any) -> Implementation:
    impl = obj() if isinstance(obj, type) else obj
    for attribute in ("name", "version", "capabilities", "call"):
        if not hasattr(impl, attribute):
            raise TypeError(f"{impl!r} is not an implementation: it has no {attribute!r}")
    impl.capabilities = frozenset(impl.capabilities)
    if not hasattr(impl, "close"):
        impl.close = lambda: None
    return impl


def load_implementation(
    spec: str | None = None, command: str | Iterable[str] | None = None, timeout: float = 10.0
) -> Implementation:
    """Load the implementation under test.

    ``spec`` is ``"module:object"`` (a class, instantiated without arguments, or
    an instance); ``command`` is a program speaking the JSON-lines protocol.
    Without either, the environment variables ``AGVLOC_IMPL`` / ``AGVLOC_IMPL_CMD``
    are read, and failing those the reference implementation is used.
    """
    spec = spec or os.environ.get("AGVLOC_IMPL")
    if command is None and not spec:
        command = os.environ.get("AGVLOC_IMPL_CMD") or None
    if command is not None:
        from conformance.program import ProgramImplementation

        argv = shlex.split(command) if isinstance(command, str) else list(command)
        return ProgramImplementation(argv, timeout=timeout)
    return load_python_implementation(spec)


def load_python_implementation(spec: str | None = None) -> Implementation:
    """Load an in-process implementation from ``"module:object"`` (default: the reference)."""
    return _instantiate(pkgutil.resolve_name(spec or DEFAULT_IMPLEMENTATION))
