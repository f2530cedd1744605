"""Argument checks shared across the package (numpy only); messages name the argument."""
from __future__ import annotations

import numpy as np

__all__ = ["is_number", "real_array", "count", "positive", "seed", "generator", "flag", "action_vector"]


def is_number(x) -> bool:
    """A finite real scalar (a Python or numpy number, or a 0-d real array): not a bool, not a
    string, not NaN or inf."""
    if isinstance(x, np.ndarray):
        if x.ndim != 0 or x.dtype.kind not in "iuf":
            return False
        x = x.item()
    return (not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating))
            and bool(np.isfinite(x)))


def real_array(value) -> np.ndarray | None:
    """``value`` as a float array when it holds real numbers only, else ``None`` (the caller raises,
    naming its argument): not text, bools or objects, and no bool inside a list or tuple (numpy
    makes ``(True, 1.5)`` a float array; ``float()`` and ``asarray(dtype=float)`` took ``"0.5"``)."""
    if isinstance(value, (str, bytes)):
        return None
    if isinstance(value, (list, tuple)) and any(isinstance(v, (bool, np.bool_)) for v in value):
        return None
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):   # ragged
        return None
    return a.astype(float) if a.dtype.kind in "iuf" else None


def count(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int, raising ``ValueError`` naming ``name`` unless it is an integer >= ``minimum``
    (0: "a non-negative integer", 1: "a positive integer")."""
    if value is None or isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer >= {minimum}")
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


def positive(name: str, value, allow_zero: bool = False) -> float:
    """``value`` as a float, raising ``ValueError`` naming ``name`` unless it is a finite real number
    (:func:`is_number`) > 0, or >= 0 with ``allow_zero`` ("a positive number" / "a non-negative number")."""
    if not is_number(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} number, got {value!r}")
    return float(value)


def seed(value, name: str = "seed", allow_none: bool = False):
    """``value`` as an int, raising ``ValueError`` naming ``name`` unless it is a non-negative integer
    (or ``None`` with ``allow_none``: fresh entropy).  A float is refused rather than truncated:
    ``seed=1.5`` would otherwise run as seed 1."""
    if value is None and allow_none:
        return None
    if value is None or isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer{' or None' if allow_none else ''}, got {value!r}")
    return int(value)


def generator(value, name: str = "rng") -> np.random.Generator:
    """A ``numpy.random.Generator`` from ``value``: a Generator (used as it is), a non-negative
    integer seed, or ``None`` (fresh entropy); anything else raises ``ValueError`` naming ``name``
    (``numpy.random.default_rng(1.5)`` fails with a message about ``SeedSequence``)."""
    if isinstance(value, np.random.Generator):
        return value
    return np.random.default_rng(seed(value, name, allow_none=True))


def flag(name: str, value) -> bool:
    """``value`` as a bool, raising ``ValueError`` naming ``name`` unless it is ``True`` or ``False``
    (a Python or numpy bool): ``bool("no")`` is True, so a string would silently mean yes."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def action_vector(action, n: int, what: str = "") -> np.ndarray:
    """An env's action as a float ``(n,)`` array; ``ValueError`` for ``None``, a bool, text or any
    other shape (``reshape`` let a ``(2, 2)`` array run as a 4-vector, and ``True`` as 1.0), as
    gymnasium's MuJoCo envs refuse a control vector of another shape.  Non-finite entries are left
    to the env (a blow-up, not a caller's mistake).  ``what`` describes the entries in the message."""
    unit = f" ({what})" if what else ""
    if action is None or isinstance(action, (bool, np.bool_, str, bytes)):
        raise ValueError(f"action must be an array of shape ({n},){unit}, got {action!r}")
    try:
        raw = np.asarray(action)
        a = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"action must be an array of shape ({n},){unit} of numbers, "
                         f"got {type(action).__name__}") from None
    if a.shape != (n,) or raw.dtype.kind == "b":
        raise ValueError(f"action must have shape ({n},){unit}, got shape {a.shape}")
    return a
