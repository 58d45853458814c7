"""Helpers for writing property tests of the suite.

``@property_case("camera", "3.6-3.8", "scale_invariance")`` marks a test as the
conformance case ``property/camera/scale_invariance`` of that capability and
equation; :func:`expect` fails it with a message that names the equation.
"""

from __future__ import annotations

import pytest

__all__ = ["expect", "property_case"]


def property_case(capability: str, equation: str, name: str) -> pytest.MarkDecorator:
    return pytest.mark.conformance(
        capability=capability, equation=equation, id=f"property/{capability}/{name}"
    )


def expect(condition: bool, equation: str, message: str) -> None:
    """Fail the current test with ``eq <equation>: <message>`` unless ``condition``."""
    if not condition:
        raise AssertionError(f"eq {equation}: {message}")
