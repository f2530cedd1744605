"""Argument checks shared across the package (numpy only); messages name the argument."""
from __future__ import annotations

import numpy as np

__all__ = ["is_number", "count"]


def is_number(x) -> bool:
    """A finite real scalar: not a bool, not a string, not NaN or inf."""
    return (not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating))
            and bool(np.isfinite(x)))


def count(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int, raising ``ValueError`` naming ``name`` unless it is an integer >= ``minimum``
    (0: "a non-negative integer", 1: "a positive integer")."""
    if value is None or isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer >= {minimum}")
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)
