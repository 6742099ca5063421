"""Reading and writing packings; the format is chosen from the file extension.

* ``.npz`` -- granmech's native format (:mod:`granmech.io.native`): particles, cell,
  and optionally the contact state and metadata.
* ``.spheres``, ``.txt``, ``.dat`` -- plain-text sphere (disk) lists as written by
  YADE's ``SpherePack.save`` (:mod:`granmech.io.yade`).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import GranmechError
from . import native, yade

FORMATS = {".npz": native, ".spheres": yade, ".txt": yade, ".dat": yade}


def _format(path: str):
    ext = os.path.splitext(str(path))[1].lower()
    if ext not in FORMATS:
        raise GranmechError(f"unknown packing file extension {ext or '(none)'!r} for {path}; "
                            f"use one of {', '.join(FORMATS)}")
    return FORMATS[ext]


def read_packing(path: str):
    """Read a packing file; returns a :class:`~granmech.io.native.PackingFile`.

    Raises
    ------
    GranmechError
        For a missing or unreadable file, an unknown extension, or contents that are
        not a valid packing (the message names the file and what is wrong with it).
    """
    if not os.path.exists(path):
        raise GranmechError(f"no such file: {path}")
    if os.path.isdir(path):
        raise GranmechError(f"{path} is a directory, not a packing file")
    if not os.path.isfile(path):  # a FIFO or a device would block or never end
        raise GranmechError(f"{path} is not a regular file; give a packing file")
    fmt = _format(path)
    # the readers check every value for finiteness: overflow in a determinant of a
    # garbled cell is an error they report, not a warning for the user's terminal
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return fmt.read(path)


def write_packing(path: str, packing, contacts=None, state=None, metadata=None) -> None:
    """Write a packing (and, for ``.npz``, its contact state and metadata).

    Raises
    ------
    GranmechError
        For an unknown extension, a packing the format cannot hold, or a file that
        cannot be written ("cannot write PATH: reason").
    """
    fmt = _format(path)
    try:
        fmt.write(path, packing, contacts=contacts, state=state, metadata=metadata)
    except OSError as exc:
        raise GranmechError(f"cannot write {path}: {exc.strerror or exc}") from None


__all__ = ["read_packing", "write_packing", "FORMATS"]
