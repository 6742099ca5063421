"""LAMMPS data files (``read_data`` / ``write_data``), ``atom_style sphere`` (or
``granular``): positions, diameters and the box, orthogonal or triclinic (restricted or,
LAMMPS's ``avec bvec cvec``, general).  The format is described in
:mod:`granmech.io.lammps`.
"""

from __future__ import annotations

import numpy as np

from ..errors import GranmechError
from ..packing import Packing
from .native import PackingFile
from .lammps_box import (Box, DENSITY, _check_box, _check_dimension, _decode, _dimension_of, _lammps_box, _num,
                         _numbers, _packing, _positions3, _whole, is_restricted, restricted, within_tilt_limits)


# ----------------------------------------------------------------------------- data files
_HEADER_BOX = {"xlo xhi": 0, "ylo yhi": 1, "zlo zhi": 2}

_GENERAL = {"avec": 0, "bvec": 1, "cvec": 2}

_SPHERE_STYLES = ("sphere", "granular")


def _strip_comment(text: str) -> tuple[str, str]:
    body, _, comment = text.partition("#")
    return body.strip(), comment.strip()


def _read_header(path, lines: list) -> tuple[int, int, Box]:
    """A data file's header: (the index of the first section's line, the number of
    atoms, the box); ``lines`` are (line number, text)."""
    n_atoms = None
    bounds = np.full((3, 2), np.nan)
    tilt = None
    general = np.full((3, 4), np.nan)
    k = 1  # the first line is a title, always skipped (as LAMMPS does)
    while k < len(lines):
        number, text = lines[k]
        body, _ = _strip_comment(text)
        if not body:
            k += 1
            continue
        if body[0].isalpha():
            break  # the first section: the header is over
        words = body.split()
        keyword = " ".join(w for w in words if w[0].isalpha())
        values = [w for w in words if not w[0].isalpha()]
        if keyword == "atoms":
            n_atoms = _whole(path, number, " ".join(values), "the number of atoms", minimum=1)
        elif keyword in _HEADER_BOX:
            bounds[_HEADER_BOX[keyword]] = _numbers(path, number, " ".join(values), 2, f"'{keyword}' values")
        elif keyword == "xy xz yz":
            tilt = _numbers(path, number, " ".join(values), 3, "'xy xz yz' tilt factors")
        elif keyword in _GENERAL:
            general[_GENERAL[keyword], :3] = _numbers(path, number, " ".join(values), 3, f"'{keyword}' vector")
        elif keyword == "abc origin":
            general[:, 3] = _numbers(path, number, " ".join(values), 3, "'abc origin' point")
        k += 1
    if n_atoms is None:
        raise GranmechError(f"{path}: no 'N atoms' line in the header: not a LAMMPS data file")
    if n_atoms > len(lines):  # (checked before allocating: the count may be garbage)
        raise GranmechError(f"{path}: the header announces {n_atoms} atoms, more than the file has lines; the "
                            "file is truncated")
    if not np.all(np.isnan(general)):
        if np.any(np.isnan(general)):
            raise GranmechError(f"{path}: a general triclinic box needs all of avec, bvec, cvec and abc origin")
        origin, cell = general[:, 3].copy(), general[:, :3].T.copy()
    else:
        missing = [name for name, a in _HEADER_BOX.items() if np.isnan(bounds[a, 0])]
        if missing:
            raise GranmechError(f"{path}: the header has no {', '.join(repr(m) for m in missing)} line(s)")
        origin = bounds[:, 0].copy()
        xy, xz, yz = (0.0, 0.0, 0.0) if tilt is None else tilt
        cell = np.array([[bounds[0, 1] - bounds[0, 0], xy, xz], [0.0, bounds[1, 1] - bounds[1, 0], yz],
                         [0.0, 0.0, bounds[2, 1] - bounds[2, 0]]])
    box = Box(origin, cell, (True, True, True), "")
    _check_box(path, 1, box)
    return k, n_atoms, box


def _read_atoms(path, lines: list, k: int, n_atoms: int):
    """The Atoms section from line index ``k`` on: (ids, line numbers, positions (n, 3),
    diameters), every line checked."""
    while k < len(lines):
        number, text = lines[k]
        body, comment = _strip_comment(text)
        k += 1
        if body == "Atoms":
            style = comment.split()[0] if comment else ""
            if style and style not in _SPHERE_STYLES:
                raise GranmechError(f"{path}:{number}: Atoms section of atom style {style!r}; granmech reads "
                                    "atom_style sphere (id type diameter density x y z)")
            break
    else:
        raise GranmechError(f"{path}: no Atoms section")
    ids = np.empty(n_atoms, dtype=np.int64)
    numbers = np.empty(n_atoms, dtype=np.int64)
    coords = np.empty((n_atoms, 3))
    diameters = np.empty(n_atoms)
    count = 0
    while count < n_atoms:
        if k >= len(lines):
            raise GranmechError(f"{path}:{lines[-1][0]}: the Atoms section ends after {count} of the {n_atoms} "
                                "atoms the header announces; the file is truncated")
        number, text = lines[k]
        k += 1
        body, _ = _strip_comment(text)
        if not body:
            continue
        if body[0].isalpha():
            raise GranmechError(f"{path}:{number}: the Atoms section ends after {count} of the {n_atoms} atoms "
                                f"the header announces (next section {body[:40]!r})")
        fields = body.split()
        if len(fields) not in (7, 10):
            raise GranmechError(f"{path}:{number}: an atom_style sphere line has 7 values (id type diameter "
                                f"density x y z) or 10 (with image flags), got {len(fields)}")
        try:
            ids[count] = int(fields[0])
            values = [float(v) for v in (fields[2], *fields[4:7])]
        except (ValueError, OverflowError):
            raise GranmechError(f"{path}:{number}: not a number in the id, diameter or position columns: "
                                f"{body[:80]!r}") from None
        if not all(np.isfinite(values)):
            raise GranmechError(f"{path}:{number}: NaN or infinite value in the diameter or position columns")
        diameters[count] = values[0]
        coords[count] = values[1:]
        numbers[count] = number
        count += 1
    return ids, numbers, coords, diameters


def read_data(path, dimension: int | None = None) -> PackingFile:
    """Read a LAMMPS ``atom_style sphere`` (LIGGGHTS ``granular``) data file.

    Parameters
    ----------
    path : str
    dimension : {2, 3}, optional
        Override the 2D rule of the module's docstring.

    Returns
    -------
    PackingFile
        A **periodic** packing (a data file does not record the boundary; see the module
        docstring), atoms sorted by id; metadata ``{"source": "lammps-data"}``.

    Raises
    ------
    GranmechError
        For a file that is not such a data file, a missing or short Atoms section, a
        value that is not a number, or a box that does not hold the atoms.
    """
    _check_dimension(path, dimension)
    try:
        with open(path, "rb") as fh:
            raw_lines = fh.read().split(b"\n")
    except OSError as exc:
        raise GranmechError(f"cannot read {path}: {exc.strerror or exc}") from None
    lines = [(k + 1, _decode(path, k + 1, raw)) for k, raw in enumerate(raw_lines)]
    if not lines or not any(text.strip() for _, text in lines):
        raise GranmechError(f"{path}: empty file; a LAMMPS data file starts with a title line and a header")
    k, n_atoms, box = _read_header(path, lines)
    ids, numbers, coords, diameters = _read_atoms(path, lines, k, n_atoms)
    dim = _dimension_of(coords, box, True, dimension)
    packing = _packing(path, "", ids, numbers, coords, diameters / 2.0, box, False, False, dim)
    return PackingFile(packing, metadata={"source": "lammps-data"})


def write_data(path, packing: Packing, contacts=None, state=None, metadata=None,
               density: float = DENSITY, general: bool = False) -> None:
    """Write a packing as a LAMMPS ``atom_style sphere`` data file (``units si``).

    Atoms ``id type diameter density x y z`` with ids 1..N in the packing's order, type
    1 and ``density`` (kg/m^3; LAMMPS takes it per area for 2D disks).  Every number is
    written with the 17 significant digits that read back as the same float64
    (``repr``).  The cell is written in LAMMPS's restricted triclinic form, which every
    LAMMPS and LIGGGHTS reads: ``xlo xhi``, ``ylo yhi``, ``zlo zhi`` and, when sheared,
    ``xy xz yz`` (``a`` along x, ``b`` in the xy plane, ``c`` with positive z):

    * a cell already of that form (orthogonal, or sheared with ``a`` along x and ``b`` in
      the xy plane) is written as it is;
    * any other cell (granmech's generated packings have a general one: the barostat
      shears it freely) is **rotated** into it with the packing, by :func:`restricted`:
      the same packing up to a rigid rotation.  A header comment says so and gives the
      rotation ``R`` (``x_file = R x``), to turn positions and tensors (stresses,
      stiffness) back;
    * a periodic cell tilted by more than LAMMPS's limits (``|xy|, |xz| > lx/2``,
      ``|yz| > ly/2``, which LAMMPS before 2023 and LIGGGHTS refuse without ``box tilt
      large``) is replaced by the same lattice with its tilts within the limits
      (:func:`within_tilt_limits`); a header comment says so.

    ``general=True`` keeps granmech's axes instead: a cell not of the restricted form is
    written in the general triclinic form ``avec``, ``bvec``, ``cvec``, ``abc origin``,
    which LAMMPS reads from its 17 Apr 2024 release on (and rotates itself).

    2D packings get ``z = 0`` and a z box from -0.5 to 0.5 (for LAMMPS ``dimension 2``;
    a general triclinic 2D box must be so).  The file does not say whether the cell is
    periodic: the title line does, for the input script's ``boundary`` command.
    Contacts, contact forces and metadata are not written (a data file cannot hold
    granular contact history: granmech's .npz keeps them).

    Raises
    ------
    GranmechError
        For a density that is not positive, or a left-handed cell (which no rotation
        makes restricted).
    """
    if not (np.isfinite(density) and density > 0):
        raise GranmechError(f"density must be a positive number (kg/m^3), got {density!r}")
    notes = []
    packing, reduced = within_tilt_limits(packing)
    if reduced:
        notes.append("# the periodic cell was tilted beyond LAMMPS's limits (|xy|, |xz| <= lx/2, |yz| <= ly/2): "
                     "it is written as the same lattice with smaller tilts\n")
    if not general and not is_restricted(packing.cell):
        packing, rotation = restricted(packing)
        rows = " / ".join(" ".join(_num(v) for v in row) for row in rotation)
        notes += ["# ROTATED: granmech's cell is general triclinic; the packing was rigidly rotated into LAMMPS's "
                  "restricted form (a along x, b in the xy plane): the same packing in turned axes\n",
                  f"# rotation x_file = R x_granmech, R by rows: {rows}\n"]
    origin, cell = _lammps_box(packing)
    kind = "periodic cell: boundary p p p" if packing.periodic else "non-periodic box: boundary f f f"
    head = [f"LAMMPS data file from granmech: {packing.dim}D, atom_style sphere, units si, {kind}\n", "\n",
            *notes, "# positions, diameters and the cell only: contact forces are kept only in granmech's .npz\n",
            "\n", f"{packing.n_particles} atoms\n", "1 atom types\n", "\n"]
    if is_restricted(cell):
        head += [f"{_num(origin[a])} {_num(origin[a] + cell[a, a])} {name}\n" for a, name in
                 enumerate(("xlo xhi", "ylo yhi", "zlo zhi"))]
        if np.any(np.triu(cell, 1) != 0):
            head.append(f"{_num(cell[0, 1])} {_num(cell[0, 2])} {_num(cell[1, 2])} xy xz yz\n")
    else:
        head += [" ".join(f"{_num(v)}" for v in cell[:, a]) + f" {name}\n" for a, name in
                 enumerate(("avec", "bvec", "cvec"))]
        head.append(" ".join(f"{_num(v)}" for v in origin) + " abc origin\n")
    head += ["\n", "Atoms # sphere\n", "\n"]
    pos = _positions3(packing)
    body = [f"{k + 1} 1 {_num(2.0 * r)} {_num(density)} {_num(p[0])} {_num(p[1])} {_num(p[2])}\n"
            for k, (p, r) in enumerate(zip(pos, packing.radii))]
    with open(path, "w", encoding="utf-8") as fh:
        fh.writelines(head + body)
