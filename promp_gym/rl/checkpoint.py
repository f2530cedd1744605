"""Pickle-free, atomic storage of nested training state (optimiser state, learning curve).

A state is a nested dict of numpy arrays and JSON values (numbers, strings, lists,
dicts, ``None``, Python ints of any size such as a PCG64 generator state).  Arrays are
stored as npz entries, everything else in one JSON string entry; the file is written
through a temporary file and a rename, so a process killed at any moment leaves the
previous checkpoint intact and loadable.
"""
from __future__ import annotations

import json

import numpy as np

from ..files import ARCHIVE_ERRORS, atomic_save_npz, npz_problem, open_npz

__all__ = ["save_state", "load_state", "split_state"]

_ARRAY = "__array__"
_FORMAT = "promp-gym-checkpoint"


def _split(obj, arrays: dict, path: str):
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:   # np.savez would pickle it, and load_state (allow_pickle=False) could not read it
            raise TypeError(f"cannot store an object array at {path or 'top level'} without pickle")
        key = f"a{len(arrays)}"
        arrays[key] = obj
        return {_ARRAY: key}
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY}:   # it would come back as the array its value names
            raise TypeError(f"a dict whose only key is {_ARRAY!r} (at {path or 'top level'}) is this format's array "
                            "reference; rename the key")
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"state keys must be strings, got {k!r} at {path or 'top level'}")
            out[k] = _split(v, arrays, f"{path}/{k}")
        return out
    if isinstance(obj, (list, tuple)):
        return [_split(v, arrays, f"{path}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"cannot store {type(obj).__name__} at {path or 'top level'} without pickle")


def _join(obj, data):
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY}:
            return np.array(data[obj[_ARRAY]])
        return {k: _join(v, data) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_join(v, data) for v in obj]
    return obj


def split_state(state: dict) -> tuple:
    """``(tree, arrays)``: ``state`` as JSON values with each array replaced by a reference to its
    entry ``a<k>`` of ``arrays`` (numbered in the order they are met); ``TypeError`` for what
    cannot be stored without pickle."""
    arrays: dict = {}
    return _split(state, arrays, ""), arrays


def save_state(path: str, state: dict) -> None:
    """Write ``state`` to ``path`` (npz, no pickle) atomically."""
    tree, arrays = split_state(state)
    arrays["state"] = np.array(json.dumps({"format": _FORMAT, "tree": tree}))
    atomic_save_npz(path, arrays)


def load_state(path: str) -> dict:
    """Read a state written by :func:`save_state`; ``ValueError`` if the file is not one."""
    try:
        with open_npz(path) as data:
            head = json.loads(str(data["state"]))
            if not isinstance(head, dict) or head.get("format") != _FORMAT:
                raise ValueError(f"{path} is not a promp-gym checkpoint")
            state = _join(head["tree"], data)
            if not isinstance(state, dict):
                # (a list tree resumed into an AttributeError inside refine)
                raise ValueError(f"{path} is not a promp-gym checkpoint: it holds a {type(state).__name__}, not "
                                 "a state dict (the file is corrupted)")
            return state
    except FileNotFoundError:
        raise
    except ARCHIVE_ERRORS as exc:
        raise ValueError(f"cannot read checkpoint {path}: truncated or not a promp-gym checkpoint "
                         f"({type(exc).__name__}: {exc})") from None
    except ValueError as exc:
        if "promp-gym checkpoint" in str(exc) or "not an npz archive" in str(exc):
            raise
        # numpy's own: any file that is neither a zip nor .npy is "pickled (object) data ... load it
        # unsafely", which misleads (and invites allow_pickle); say what the file is instead
        raise ValueError(f"cannot read checkpoint {path}: not a promp-gym checkpoint "
                         f"({npz_problem(path) or exc})") from None
