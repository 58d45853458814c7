"""The package's exception hierarchy.

Every error a reference function raises on bad input is a subclass of
:class:`LocalizationError`, itself a :class:`ValueError`, and names the argument
that was wrong (``err.argument``) and what was wrong with it. The conformance
protocol maps these to two error kinds: ``invalid_argument`` (the input is not a
valid value of its type) and ``degenerate_geometry`` (the input is valid but the
problem it poses has no unique answer: coplanar beacons, a point behind the
camera, a singular matrix).
"""

from __future__ import annotations

__all__ = [
    "DegenerateGeometryError",
    "InvalidArgumentError",
    "LocalizationError",
    "NonFiniteError",
    "NotARotationError",
    "ShapeError",
]


class LocalizationError(ValueError):
    """Base of every error raised by this package on bad input.

    Parameters
    ----------
    argument:
        The name of the argument that was wrong, as the public function spells it.
    problem:
        What was wrong with it, in a short sentence.
    """

    kind: str = "invalid_argument"

    def __init__(self, argument: str, problem: str) -> None:
        self.argument = argument
        self.problem = problem
        super().__init__(f"{argument}: {problem}")


class InvalidArgumentError(LocalizationError):
    """An argument has a value outside its domain (a non-positive focal length...)."""


class ShapeError(InvalidArgumentError):
    """An array argument has the wrong shape or number of dimensions."""


class NonFiniteError(InvalidArgumentError):
    """An array argument holds NaN or infinity."""


class NotARotationError(InvalidArgumentError):
    """A matrix that must be a rotation is not orthonormal with determinant +1."""


class DegenerateGeometryError(LocalizationError):
    """Valid input whose geometry has no unique answer (rank deficiency...)."""

    kind = "degenerate_geometry"
