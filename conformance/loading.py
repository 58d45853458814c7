"""Load the implementation under test: an in-process Python object or a separate program.

Above both :mod:`agvloc.conformance.implementation` (the interface) and
:mod:`agvloc.conformance.program` (the JSON-lines client), so neither imports the other's user.
"""

from __future__ import annotations

import os
import pkgutil
import shlex
from collections.abc import Iterable
from typing import Any

from agvloc.conformance.implementation import Implementation
from agvloc.conformance.program import ProgramImplementation

__all__ = ["DEFAULT_IMPLEMENTATION", "load_implementation", "load_python_implementation"]

#: The implementation under test when none is named: the reference.
DEFAULT_IMPLEMENTATION = "agvloc.conformance.reference_impl:ReferenceImplementation"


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
        argv = shlex.split(command) if isinstance(command, str) else list(command)
        return ProgramImplementation(argv, timeout=timeout)
    return load_python_implementation(spec)


def load_python_implementation(spec: str | None = None) -> Implementation:
    """Load an in-process implementation from ``"module:object"`` (default: the reference)."""
    return _instantiate(pkgutil.resolve_name(spec or DEFAULT_IMPLEMENTATION))
