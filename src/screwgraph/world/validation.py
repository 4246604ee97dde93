"""Checks shared by the world's frozen dataclasses; each raises InputError naming the owner and field."""

from __future__ import annotations

import math

from screwgraph.errors import InputError


def check_finite(owner: str, field: str, value) -> None:
    """Raise InputError unless ``value`` is a finite real number (bools are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{owner}: {field} must be a finite number, got {value!r}")


def check_number(owner: str, field: str, value, low: float, high: float = math.inf,
                 low_inclusive: bool = False) -> None:
    """Raise InputError unless ``value`` is a finite real number in ``(low, high]`` (``[low, high]``)."""
    check_finite(owner, field, value)
    above = value >= low if low_inclusive else value > low
    if not (above and value <= high):
        opening = "[" if low_inclusive else "("
        bound = f"in {opening}{low:g}, {high:g}]" if math.isfinite(high) else (
            f"{low:g} or more" if low_inclusive else f"greater than {low:g}")
        raise InputError(f"{owner}: {field} must be {bound}, got {value!r}")


def check_vector(owner: str, field: str, value, n: int = 3) -> None:
    """Raise InputError unless ``value`` is a tuple or list of ``n`` finite numbers."""
    if not isinstance(value, (tuple, list)) or len(value) != n:
        raise InputError(f"{owner}: {field} must be a list of {n} numbers, got {value!r}")
    for v in value:
        check_finite(owner, field, v)
