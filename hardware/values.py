"""Checks for values that cross a boundary: finite, in range, the right shape. ValueError names the field."""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]


def check_float(name: str, value: object, lo: float, hi: float) -> float:
    """A finite float in [lo, hi]; ValueError naming ``name`` otherwise."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} must be finite and within [{lo:g}, {hi:g}], got {value!r}")
    return v


def check_vec3(name: str, value: object, lo: float, hi: float) -> Vec3:
    """A finite 3-vector with every element in [lo, hi], as a tuple of floats; ValueError naming ``name``."""
    try:
        v = tuple(float(x) for x in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}") from None
    if len(v) != 3:
        raise ValueError(f"{name} must have 3 values (x, y, z), got {len(v)}")
    for x in v:
        if not math.isfinite(x):
            raise ValueError(f"{name} must be finite, got {v}")
        if not lo <= x <= hi:
            raise ValueError(f"{name} must be within [{lo:g}, {hi:g}], got {v}")
    return v  # type: ignore[return-value]
