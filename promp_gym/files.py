"""Files written whole or not at all: a temporary file in the target's folder, then a rename.

A process killed at any moment (or a full disk, or an exception while writing) leaves either
the previous file or the new one, never a truncated mix.  Policy files, demonstration files,
checkpoints, learning curves, the CLI's JSON and images and the benchmarks' JSON all go
through :func:`atomic_write`.
"""
from __future__ import annotations

import json
import os
import tempfile
import tokenize
import zipfile

import numpy as np

__all__ = ["atomic_write", "atomic_save_npz", "atomic_write_json", "atomic_savefig", "atomic_imsave", "open_npz",
           "npz_problem", "header_number", "ARCHIVE_ERRORS"]

#: what reading a damaged ``.npz`` raises besides numpy's ``ValueError``s: zipfile's errors, a member cut
#: short (``EOFError``, ``OSError``), a missing member (``KeyError``), unreadable JSON, and two that a
#: probe found by flipping bytes: a ``.npy`` header whose dict no longer parses (``tokenize.TokenError``,
#: or ``SyntaxError``) and an unknown compression method in the zip directory (``NotImplementedError``).
#: The loaders turn them into a ``ValueError`` that names the file.
ARCHIVE_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, KeyError, json.JSONDecodeError,
                  tokenize.TokenError, SyntaxError, NotImplementedError)


def atomic_write(path, write, suffix: str = "") -> None:
    """Call ``write(fh)`` on a binary file handle of a temporary file beside ``path``, then rename
    it to ``path``.  The folder is created if missing; a folder that cannot hold a new file gives
    an ``OSError`` naming it.  A symbolic link is written through (its target gets the new file)."""
    path = os.fsdecode(os.fspath(path))          # (a bytes path met str prefixes in mkstemp)
    if os.path.islink(path):
        # write through the link, as open() does: the rename replaced the link by a regular file and
        # left its target as it was
        path = os.path.realpath(path)
    if os.path.isdir(path):
        raise IsADirectoryError(21, f"cannot write {path!r}: it is a folder")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot write {path!r}: its folder {folder!r} cannot hold a new file "
                                   f"({exc.strerror})") from None
    try:
        # mkstemp creates the file 0600; give it the permissions a plain open() would: those of the file
        # it replaces, else 0666 less the umask
        try:
            mode = os.stat(path).st_mode & 0o7777
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_save_npz(path, arrays: dict) -> None:
    """Write ``arrays`` to ``path`` as npz, atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda fh: np.savez(fh, **arrays), suffix=".npz")


def atomic_write_json(path, obj, indent: int | None = 2, default=None) -> None:
    """Write ``obj`` to ``path`` as JSON, atomically (:func:`atomic_write`); ``indent`` and ``default``
    as in :func:`json.dumps`.  The text is made before the temporary file: an object JSON cannot
    hold raises ``TypeError`` and writes nothing."""
    text = json.dumps(obj, indent=indent, default=default).encode()
    atomic_write(path, lambda fh: fh.write(text), suffix=".json")


def _image_format(path) -> str | None:
    """The image format of ``path``'s extension (None: matplotlib's default, png)."""
    return os.path.splitext(os.fspath(path))[1].lower().lstrip(".") or None


def atomic_savefig(fig, path, **kwargs) -> None:
    """``fig.savefig(path, **kwargs)``, atomically (:func:`atomic_write`); the format is the extension's."""
    fmt = _image_format(path)
    atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **kwargs), suffix="." + (fmt or "png"))


def atomic_imsave(path, image) -> None:
    """``matplotlib.image.imsave(path, image)``, atomically (:func:`atomic_write`)."""
    from matplotlib.image import imsave

    fmt = _image_format(path)
    atomic_write(path, lambda fh: imsave(fh, image, format=fmt), suffix="." + (fmt or "png"))


def open_npz(path):
    """``np.load(path, allow_pickle=False)`` that must be an ``.npz`` archive: a ``.npy`` array (which
    ``np.load`` also reads, as a bare array with no ``with`` support) raises ``ValueError`` saying so."""
    data = np.load(path, allow_pickle=False)
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path} is not an npz archive: it holds a single numpy array (.npy format)")
    return data


def npz_problem(path) -> str | None:
    """Why ``path`` cannot be an ``.npz`` archive, judged from its first bytes, or None if it may be one.

    ``np.load(..., allow_pickle=False)`` reports any file that is neither a zip nor a ``.npy`` as
    "pickled (object) data", which misleads for a text file; the loaders use this to say what the file is.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError:
        return None
    if head.startswith(b"PK"):
        return None
    if head[:1] == b"\x80":
        return "it is a Python pickle, which promp-gym never loads"
    if not head:
        return "it is empty"
    return f"it is not an npz archive (it begins with {head!r})"


def header_number(path, what: str, meta: dict, key: str, integer: bool):
    """``meta[key]`` of a file's JSON header as a positive int (``integer``) or a positive finite
    float, else a ``ValueError`` naming the file (``what``: "policy file", ...) and the field
    (``int()`` turned an ``n_dof`` of 1.5 into 1, ``"1"`` and True into 1; a dt of -0.01 loaded)."""
    value = meta[key]
    ok = not isinstance(value, bool) and (isinstance(value, int) if integer else
                                          isinstance(value, (int, float)) and np.isfinite(value))
    if not ok or value <= 0:
        raise ValueError(f"{what} {path} stores {key} = {value!r}, not a positive "
                         f"{'integer' if integer else 'number'}; the file is corrupted or was not written by promp-gym")
    return int(value) if integer else float(value)
