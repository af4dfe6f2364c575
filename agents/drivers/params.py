"""Checks of the new drivers' parameters, so that every driver reports a bad one the same way:
the driver, the parameter, the value given and what is allowed."""

from __future__ import annotations

import math

import numpy as np


def check_level(policy: str, name: str, value) -> int:
    """A level k (an int >= 0) as a Python int, or a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{policy} policy: {name} must be an integer level k >= 0, got {name}={value!r}")
    return int(value)


def check_number(
    policy: str,
    name: str,
    value,
    low: float,
    high: float = math.inf,
    low_open: bool = False,
    allowed: str = "",
) -> float:
    """A finite number in [low, high] ((low, high] with ``low_open``) as a float, or a ValueError
    naming the parameter, the value and the range (``allowed`` overrides the range's wording)."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
    if ok:
        number = float(value)
        ok = math.isfinite(number) and (number > low if low_open else number >= low) and number <= high
    if not ok:
        if not allowed:
            bracket = "(" if low_open else "["
            allowed = f"a number in {bracket}{low:g}, {high:g}]" if math.isfinite(high) else ""
            allowed = allowed or (f"a number > {low:g}" if low_open else f"a number >= {low:g}")
        raise ValueError(f"{policy} policy: {name} must be {allowed}, got {name}={value!r}")
    return number
