"""What every library adapter shares: its declarations, input checks and version.

A library adapter answers each operation of the capabilities it claims with the
library's own calls. Two things it does not take from the library, and says so:

- **input checks**: libraries have no notion of the protocol's rejections
  (``invalid_argument`` / ``degenerate_geometry`` naming an argument), so with
  ``reference_checks`` (the default) the reference is called first on the same
  arguments only to raise its rejection; its answer is discarded, and every answer
  to a valid input is the library's;
- **delegated** operations: ones the library has no call for (building a matrix
  from numbers, a dB conversion). They are answered by the reference, listed in
  ``delegated`` and shown as such in the matrix.

``model`` names what the library needed from the reference to do its job (an EKF
library is given the motion model and its Jacobian), also shown in the matrix.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as package_version
from typing import Any

from agvloc.conformance.implementation import Adapter, MissingOperation, Rejected
from agvloc.conformance.reference_impl import ReferenceImplementation
from agvloc.reference.errors import LocalizationError

__all__ = ["LibraryAdapter", "library_version"]


def library_version(distribution: str) -> str:
    try:
        return package_version(distribution)
    except PackageNotFoundError:
        return "not installed"


class LibraryAdapter(Adapter):
    """Base of the adapters in :mod:`agvloc.conformance.adapters` (see the module docstring)."""

    #: the distribution whose calls answer (its installed version is the adapter's).
    library: str = ""
    #: "defaults" (called as a user would) or "tuned" (the documented setting that fixes it).
    variant: str = "defaults"
    #: operations answered by the reference: the library has no call for them.
    delegated: frozenset[str] = frozenset()
    #: what the library is given from the reference (a model it needs), or "".
    model: str = ""
    #: reject invalid input with the reference's checks before calling the library.
    reference_checks: bool = True

    def __init__(self) -> None:
        self.version = library_version(self.library)
        self._reference = ReferenceImplementation()

    def call(self, op: str, args: dict[str, Any]) -> Any:
        if op in self.delegated:
            return self._reference.call(op, args)
        if getattr(self, op, None) is None:
            raise MissingOperation(f"{self.name} has no operation {op!r}")
        if self.reference_checks:
            self._reference.call(op, args)  # raises its Rejected; the answer is not used
        try:
            return super().call(op, args)
        except LocalizationError as exc:  # an adapter's own check, in the reference's terms
            raise Rejected(exc.kind, exc.argument, str(exc)) from exc
