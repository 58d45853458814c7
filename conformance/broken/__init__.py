"""Broken implementations the suite must reject: its own proof of strength.

Each module of this package (one per family) lists in ``BROKEN`` the
implementations that follow the printed thesis where it is wrong, or make a
plain mistake, each with the equations the suite must name when it rejects
them. ``tests/test_broken_corpus.py`` runs the suite on every one of them, in
process and through the JSON-lines protocol, and fails if any is accepted or
rejected without naming its equation. ``programs/`` holds broken
implementations written as separate programs.

A broken implementation is usually the reference with one operation replaced:
subclass :class:`BrokenReference` and define a method named after the
operation (it receives the protocol's arguments as keyword arguments).
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Any

from agvloc.conformance.implementation import Rejected
from agvloc.conformance.reference_impl import ReferenceImplementation
from agvloc.reference.errors import LocalizationError

__all__ = ["Broken", "BrokenReference", "corpus"]


@dataclass(frozen=True)
class Broken:
    """A broken implementation and what rejecting it must name."""

    spec: str  # "module:object" or, for programs, a path under programs/
    capability: str
    equations: tuple[str, ...]  # a failure must carry one of these equation labels
    description: str
    program: bool = False


class BrokenReference(ReferenceImplementation):
    """The reference with some operations overridden by methods of the subclass."""

    name = "broken"

    def __init__(self) -> None:
        super().__init__()
        declared = getattr(type(self), "claims", None)
        if declared is not None:
            self.capabilities = frozenset(declared)

    def call(self, op: str, args: dict[str, Any]) -> Any:
        override = getattr(self, op, None)
        if override is None or not callable(override):
            return super().call(op, args)
        try:
            return override(**args)
        except LocalizationError as exc:
            raise Rejected(exc.kind, exc.argument, str(exc)) from exc

    def reference(self, op: str, **args: Any) -> Any:
        """The reference's own answer, for overrides that change only part of it."""
        return super().call(op, args)


def corpus() -> list[Broken]:
    """Every broken implementation of every family module."""
    found: list[Broken] = []
    for info in pkgutil.iter_modules(__path__):
        if info.name == "programs":
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        found.extend(getattr(module, "BROKEN", []))
    return found
