"""Reading and writing packings; the format is chosen from the file extension.

* ``.npz`` -- granmech's native format (:mod:`granmech.io.native`): particles, cell,
  and optionally the contact state and metadata.
* ``.spheres``, ``.txt``, ``.dat`` -- plain-text sphere (disk) lists as written by
  YADE's ``SpherePack.save`` (:mod:`granmech.io.yade`).
* ``.dump``, ``.lammpstrj`` -- LAMMPS/LIGGGHTS ``dump custom`` files, one or more frames;
  ``.data`` -- LAMMPS ``atom_style sphere`` data files (:mod:`granmech.io.lammps`).

What lives here: those formats (:mod:`~granmech.io.native`, :mod:`~granmech.io.yade`,
:mod:`~granmech.io.lammps` for the dumps, with :mod:`~granmech.io.lammps_data` for the
data files and :mod:`~granmech.io.lammps_box` for what both share: units, boxes, checks),
:mod:`~granmech.io.dem_run` (a DEM run's dump series as a sequence of states, streamed),
the ParaView series of a run (:mod:`~granmech.io.vtk`) and
:func:`read_packing` / :func:`write_packing`, which choose by extension.

May import: everything below, up to :mod:`granmech.laws` (layer 4 of
``tests/test_architecture.py``; a packing file may hold a contact state).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import GranmechError
from ..plausibility import check_packing
from . import lammps, native, yade

FORMATS = {".npz": native, ".spheres": yade, ".txt": yade, ".dat": yade,
           ".dump": lammps.DUMP, ".lammpstrj": lammps.DUMP, ".data": lammps.DATA}

#: what each format of :data:`FORMATS` is, in the words of the documentation
FORMAT_NAMES = ((native, "granmech's own"), (yade, "YADE text"), (lammps.DUMP, "LAMMPS/LIGGGHTS dump"),
                (lammps.DATA, "LAMMPS data file, atom_style sphere"))


def describe_extensions(last_frame: bool = False) -> str:
    """The accepted extensions, grouped by format, from :data:`FORMATS`.

    ``".npz (granmech's own), .spheres/.txt/.dat (YADE text), .dump/.lammpstrj
    (LAMMPS/LIGGGHTS dump), .data (LAMMPS data file, atom_style sphere)"``; with
    ``last_frame``, the formats of several frames say that the last is read (where no
    ``--frame`` can pick another).
    """
    groups = []
    for fmt, name in FORMAT_NAMES:
        extensions = [ext for ext, f in FORMATS.items() if f is fmt]
        if extensions:
            note = "; its last frame" if last_frame and getattr(fmt, "frames", False) else ""
            groups.append(f"{'/'.join(extensions)} ({name}{note})")
    unnamed = [ext for ext, f in FORMATS.items() if not any(f is fmt for fmt, _ in FORMAT_NAMES)]
    return ", ".join(groups + unnamed)


def _format(path: str):
    ext = os.path.splitext(str(path))[1].lower()
    if ext not in FORMATS:
        raise GranmechError(f"unknown packing file extension {ext or '(none)'!r} for {path}; "
                            f"use one of {', '.join(FORMATS)}")
    return FORMATS[ext]


def read_packing(path: str, frame: int | None = None):
    """Read a packing file; returns a :class:`~granmech.io.native.PackingFile`.

    Parameters
    ----------
    path : str
    frame : int, optional
        For a file of several frames (a LAMMPS dump): which one, 0 the first, negative
        from the end; default the last.  Other formats refuse it.

    Raises
    ------
    GranmechError
        For a missing or unreadable file, an unknown extension, a frame for a format
        without frames, or contents that are not a valid packing (the message names the
        file and what is wrong with it), or a packing that cannot be real
        (:func:`granmech.plausibility.check_packing`: overlaps beyond
        :data:`~granmech.plausibility.MAX_OVERLAP_FRACTION` of the smaller diameter, a
        particle written twice, a negative void ratio, ...).
    """
    if not os.path.exists(path):
        raise GranmechError(f"no such file: {path}")
    if os.path.isdir(path):
        raise GranmechError(f"{path} is a directory, not a packing file")
    if not os.path.isfile(path):  # a FIFO or a device would block or never end
        raise GranmechError(f"{path} is not a regular file; give a packing file")
    fmt = _format(path)
    if frame is not None and not getattr(fmt, "frames", False):
        raise GranmechError(f"{path}: --frame applies to LAMMPS dumps (.dump, .lammpstrj) only")
    # the readers check every value for finiteness: overflow in a determinant of a
    # garbled cell is an error they report, not a warning for the user's terminal
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        pf = fmt.read(path) if frame is None else fmt.read(path, frame=frame)
    check_packing(pf.packing, source=str(path))
    return pf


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


__all__ = ["read_packing", "write_packing", "FORMATS", "FORMAT_NAMES", "describe_extensions"]
