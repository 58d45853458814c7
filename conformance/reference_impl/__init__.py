"""The reference implementation, as the suite sees it: an adapter over ``reference``.

Each module of this package adapts one family: it sets ``CAPABILITY`` and
defines one function per operation of that capability, named after it, taking
the operation's arguments (JSON values) and returning its result. Errors of the
reference (:class:`agvloc.reference.errors.LocalizationError`) become protocol
rejections with the same kind and argument. A new family is a new module here:
nothing else needs editing.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from collections.abc import Callable
from typing import Any

from agvloc import reference
from agvloc.conformance.implementation import Adapter, MissingOperation, Rejected
from agvloc.conformance.operations import capabilities as protocol_capabilities
from agvloc.reference.errors import LocalizationError

__all__ = ["ReferenceImplementation", "family_operations"]


def family_operations() -> dict[str, tuple[str, Callable[..., Any]]]:
    """Operation name -> (capability, adapter function), from every family module."""
    ops: dict[str, tuple[str, Callable[..., Any]]] = {}
    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{info.name}")
        capability = getattr(module, "CAPABILITY", None)
        if capability is None:
            continue
        for op in protocol_capabilities().get(capability, []):
            function = getattr(module, op, None)
            if function is not None and inspect.isfunction(function):
                ops[op] = (capability, function)
    return ops


class ReferenceImplementation(Adapter):
    """The reference, the default implementation under test."""

    name = "agvloc-reference"
    version = reference.__version__

    def __init__(self) -> None:
        self._ops = family_operations()
        self.capabilities = frozenset(cap for cap, _ in self._ops.values())

    def call(self, op: str, args: dict[str, Any]) -> Any:
        if op not in self._ops:
            raise MissingOperation(f"{self.name} has no operation {op!r}")
        _, function = self._ops[op]
        try:
            return function(**args)
        except LocalizationError as exc:
            raise Rejected(exc.kind, exc.argument, str(exc)) from exc
        except TypeError as exc:  # a missing or unknown argument name
            raise Rejected("invalid_argument", None, str(exc)) from exc
