"""LAMMPS and LIGGGHTS packings: ``dump custom`` files and ``atom_style sphere`` data files.

Dump files (``.dump``, ``.lammpstrj``)
--------------------------------------
Text written by ``dump custom`` (or ``write_dump ... custom``), one or more frames, each
``ITEM: TIMESTEP``, ``ITEM: NUMBER OF ATOMS``, ``ITEM: BOX BOUNDS ...`` and ``ITEM: ATOMS
<columns>`` followed by one line per atom.  Columns are found by name:

* ``id`` (required; atoms are sorted by it), ``type`` (optional, not used);
* positions, the first complete set of ``x y z`` (wrapped), ``xu yu zu`` (unwrapped),
  ``xs ys zs`` (scaled: fractions of the box) or ``xsu ysu zsu`` (scaled, unwrapped);
* ``radius`` or ``diameter`` (``radius`` wins when both are there).

Other columns (``ix``, ``vx``, ``fx``, ``omegax``, ...) are ignored.  The last frame is
read unless ``frame`` picks another (``0`` the first, ``-1`` the last, as in Python).
``ITEM: UNITS`` (``dump_modify units yes``) and ``ITEM: TIME`` items are understood.

Boxes, from the BOX BOUNDS line (as the LAMMPS documentation, "Triclinic (non-orthogonal)
simulation boxes", defines them):

* orthogonal, ``ITEM: BOX BOUNDS pp pp pp`` and lines ``xlo xhi`` / ``ylo yhi`` /
  ``zlo zhi``: lattice vectors ``a = (xhi - xlo, 0, 0)``, ``b = (0, yhi - ylo, 0)``,
  ``c = (0, 0, zhi - zlo)``, corner ``(xlo, ylo, zlo)``;
* restricted triclinic, ``ITEM: BOX BOUNDS xy xz yz pp pp pp`` and lines
  ``xlo_bound xhi_bound xy`` / ``ylo_bound yhi_bound xz`` / ``zlo_bound zhi_bound yz``
  giving the bounding box of the parallelepiped, from which
  ``xlo = xlo_bound - min(0, xy, xz, xy + xz)``, ``xhi = xhi_bound - max(0, xy, xz, xy + xz)``,
  ``ylo = ylo_bound - min(0, yz)``, ``yhi = yhi_bound - max(0, yz)``, ``zlo, zhi`` as
  written; ``a = (xhi - xlo, 0, 0)``, ``b = (xy, yhi - ylo, 0)``, ``c = (xz, yz, zhi - zlo)``;
* general triclinic (``dump_modify triclinic/general yes``, LAMMPS 2024 and later),
  ``ITEM: BOX BOUNDS abc origin pp pp pp`` and lines ``ax ay az ox`` / ``bx by bz oy`` /
  ``cx cy cz oz``.

Periodicity: ``pp`` is periodic; ``f``, ``s`` and ``m`` faces are not.  A granmech packing
is periodic in every direction or in none, so a box periodic in every direction gives a
periodic cell, a box periodic in none a finite specimen in that box (enlarged to hold
every centre: a shrink-wrapped face moves only when LAMMPS re-neighbours), and a mixed
box (``pp pp fm``, a bed on a floor) is refused.  A BOX BOUNDS line without flags (very
old LAMMPS) is read as periodic.

A periodic restricted triclinic cell whose tilt is more than half the edge it leans along
(``fix deform ... flip no``) is read as the same lattice with the tilt brought within
half (:func:`reduced_tilt`, LAMMPS's own flip): the packing is the same.

Wrapped and scaled coordinates must lie within half a box length of the box (fractional
coordinates in [-0.5, 1.5]; LAMMPS lets atoms leave the box only by a fraction of the
neighbour skin between re-neighbourings): a file whose atoms are farther out has a box
that does not belong to them and is refused.  Unwrapped coordinates may lie anywhere in
a periodic box; granmech wraps them into the cell.

Data files (``.data``)
----------------------
``atom_style sphere`` (LIGGGHTS: ``granular``) data files: the header's ``N atoms``,
``xlo xhi``, ``ylo yhi``, ``zlo zhi`` and optional ``xy xz yz`` (or the general triclinic
``avec``, ``bvec``, ``cvec``, ``abc origin`` lines), and the ``Atoms`` section,
``atom-ID atom-type diameter density x y z [ix iy iz]``.  A data file does not say which
faces are periodic (the input script's ``boundary`` does): it is read as a **periodic**
cell.  Image flags are ignored (a periodic packing is the same whichever image an atom is
written in).  :func:`write_data` writes such a file, for LAMMPS to start from a granmech
packing (``granmech pack -o FILE.data``): in LAMMPS's restricted triclinic form, which
every LAMMPS and LIGGGHTS reads, a general cell rotated into it with the packing (the
rotation in a header comment) and a periodic cell's tilts brought within LAMMPS's limits;
see its notes on the cell.

Units and dimension
-------------------
Lengths are read as metres: LAMMPS granular runs are commonly in ``units si``.  A dump
that names its units (``ITEM: UNITS``) is converted from ``cgs``, ``micro``, ``nano``,
``metal`` or ``real`` lengths; ``lj`` has no length scale and is refused.  Any other file
in other units must be converted first.

LAMMPS writes 2D simulations (``dimension 2``) with a z coordinate and a z box.  A file is
read as **2D** (disks) when its dump has no ``z`` column, or when every atom has the same
z, the z direction is periodic and the box has no z tilt (``xz = yz = 0``, a z edge along
z): the z box is then dropped.  Otherwise it is 3D.  ``dimension=2`` or ``3`` in
:func:`read_dump` / :func:`read_data` overrides the rule (a single layer of spheres meant
as 3D).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import GranmechError
from ..packing import Packing
from .native import PackingFile

#: metres per length unit of the LAMMPS ``units`` styles a dump can name; ``lj`` has none
LENGTH_UNITS = {"si": 1.0, "cgs": 1e-2, "micro": 1e-6, "nano": 1e-9, "metal": 1e-10, "real": 1e-10}

#: particle density written to data files (kg/m^3, a glass or quartz sand grain); the
#: quasi-static analyses of granmech do not use masses
DENSITY = 2500.0

#: position column sets, in order of preference: (names, scaled, unwrapped)
POSITION_COLUMNS = ((("x", "y", "z"), False, False), (("xu", "yu", "zu"), False, True),
                    (("xs", "ys", "zs"), True, False), (("xsu", "ysu", "zsu"), True, True))

#: how far wrapped atoms may stand outside their box, in box lengths
OUTSIDE_LIMIT = 0.5

_TIMESTEP = b"ITEM: TIMESTEP"


@dataclass(frozen=True)
class Box:
    """A LAMMPS simulation box as granmech reads it.

    Attributes
    ----------
    origin : ndarray, shape (3,)
        Corner ``(xlo, ylo, zlo)`` (general triclinic: the written origin), m.
    cell : ndarray, shape (3, 3)
        Edge vectors a, b, c as columns (m).
    periodic : tuple of bool, length 3
        Whether each of x, y, z is periodic.
    boundary : str
        The boundary flags as written (``"pp pp pp"``), or ``""``.
    """

    origin: np.ndarray
    cell: np.ndarray
    periodic: tuple
    boundary: str


@dataclass(frozen=True)
class Format:
    """A LAMMPS file kind as :data:`granmech.io.FORMATS` holds it: ``read(path)`` and
    ``write(path, packing, contacts=None, state=None, metadata=None)``; ``frames`` says
    that ``read`` takes ``frame=``."""

    read: Callable
    write: Callable
    frames: bool


# ----------------------------------------------------------------------------- boxes
def box_from_bounds(bounds: np.ndarray, tilt: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Origin and cell of a dump's box from its BOX BOUNDS values.

    Parameters
    ----------
    bounds : ndarray, shape (3, 2)
        ``lo hi`` of x, y, z as written: for a triclinic box the bounding box
        ``xlo_bound xhi_bound`` etc.
    tilt : ndarray, shape (3,) or None
        ``xy, xz, yz`` of a triclinic box; None for an orthogonal one.

    Returns
    -------
    origin : ndarray, shape (3,)
    cell : ndarray, shape (3, 3)
        Edge vectors as columns: ``a = (lx, 0, 0)``, ``b = (xy, ly, 0)``, ``c = (xz, yz, lz)``.
    """
    lo, hi = bounds[:, 0].copy(), bounds[:, 1].copy()
    xy, xz, yz = (0.0, 0.0, 0.0) if tilt is None else (float(t) for t in tilt)
    if tilt is not None:
        lo[0] -= min(0.0, xy, xz, xy + xz)
        hi[0] -= max(0.0, xy, xz, xy + xz)
        lo[1] -= min(0.0, yz)
        hi[1] -= max(0.0, yz)
    cell = np.array([[hi[0] - lo[0], xy, xz], [0.0, hi[1] - lo[1], yz], [0.0, 0.0, hi[2] - lo[2]]])
    return lo, cell


def bounds_from_box(origin: np.ndarray, cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`box_from_bounds` for a restricted (upper triangular) cell:
    bounding-box ``lo hi`` rows, shape (3, 2), and tilts ``xy, xz, yz``, shape (3,)."""
    xy, xz, yz = cell[0, 1], cell[0, 2], cell[1, 2]
    lo = np.array(origin, dtype=float)
    hi = lo + np.diag(cell)
    bounds = np.stack([lo, hi], axis=1)
    bounds[0] += [min(0.0, xy, xz, xy + xz), max(0.0, xy, xz, xy + xz)]
    bounds[1] += [min(0.0, yz), max(0.0, yz)]
    return bounds, np.array([xy, xz, yz])


def is_restricted(cell: np.ndarray) -> bool:
    """True for a cell LAMMPS takes as it is: ``a`` along +x, ``b`` in the xy plane with
    positive y, ``c`` with positive z (an upper triangular matrix, positive diagonal)."""
    return bool(np.all(np.tril(cell, -1) == 0) and np.all(np.diag(cell) > 0))


def reduced_tilt(cell: np.ndarray) -> np.ndarray:
    """The same lattice with every tilt within half the edge it leans along.

    For a restricted (upper triangular) periodic cell: ``c -= round(yz / ly) b``, then
    ``c -= round(xz / lx) a`` and ``b -= round(xy / lx) a``, each only when the tilt is
    more than half the edge (LAMMPS's own box flip).  The lattice, hence the periodic
    packing, is the same; a cell skewed by more is refused by granmech's contact search
    (its face heights are too small).

    Parameters
    ----------
    cell : ndarray, shape (d, d)
        Upper triangular, edge vectors as columns.
    """
    cell = np.array(cell, dtype=float)
    d = cell.shape[0]

    def lean(j, k):  # edge k leaning along edge j by its component cell[j, k]
        if abs(cell[j, k]) > 0.5 * cell[j, j]:
            cell[:, k] -= np.round(cell[j, k] / cell[j, j]) * cell[:, j]

    if d == 3:
        lean(1, 2)
        lean(0, 2)
    lean(0, 1)
    return cell


def _qr(cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cell = Q R`` with R upper triangular, its diagonal positive (exact zeros below it)."""
    q, r = np.linalg.qr(cell)
    signs = np.sign(np.diag(r))
    q, r = q * signs, (r.T * signs).T
    return q, np.triu(r)


def restricted(packing: Packing) -> tuple[Packing, np.ndarray]:
    """The packing rotated so that its cell is LAMMPS's restricted triclinic form.

    For LIGGGHTS and LAMMPS before 2024, which read only restricted boxes (and what
    :func:`write_data` writes by default).  The cell is factored ``cell = Q R`` (QR, with
    R's diagonal made positive); the packing is turned by ``Q^T`` about the origin, so its
    cell becomes ``R``.

    Returns
    -------
    packing : Packing
        The rotated packing (the same packing, seen in turned axes).
    rotation : ndarray, shape (d, d)
        ``Q^T``: a position ``x`` of the original packing is ``rotation @ x`` in the
        rotated one, a tensor ``T`` is ``rotation @ T @ rotation.T``.

    Raises
    ------
    GranmechError
        For a left-handed cell (negative determinant), which no rotation makes restricted.
    """
    if np.linalg.det(packing.cell) <= 0:
        raise GranmechError("the cell's lattice vectors are left-handed (negative determinant); LAMMPS needs "
                            "a right-handed cell: swap two lattice vectors")
    q, _ = _qr(packing.cell)
    rotation = q.T
    turned = packing.rotated(rotation)
    cell = np.triu(rotation @ packing.cell)  # exact zeros below the diagonal
    return Packing.create(turned.positions, turned.radii, cell, turned.periodic, turned.origin), rotation


def within_tilt_limits(packing: Packing) -> tuple[Packing, bool]:
    """A periodic packing whose cell has LAMMPS's tilt limits: ``|xy| <= lx/2``,
    ``|xz| <= lx/2``, ``|yz| <= ly/2`` in the restricted form.

    LAMMPS (and LIGGGHTS) refuse a periodic box tilted more ("Triclinic box skew is too
    large") unless the input script says ``box tilt large``; LAMMPS from 2023 on only
    warns.  Its documentation ("Triclinic (non-orthogonal) simulation boxes") notes that
    tilts differing by whole box lengths are the same periodic system: the cell is
    replaced by the same lattice with its tilts brought within half (:func:`reduced_tilt`,
    LAMMPS's own box flip), the positions wrapped into it.  A general cell is reduced as
    its restricted form would be (``cell @ U`` with the same whole-number matrix ``U``).
    A non-periodic box is returned as it is (LAMMPS enforces no limit there, and its box
    is no lattice).

    Returns
    -------
    packing : Packing
        The same packing, in the reduced cell (or ``packing`` itself).
    changed : bool
        Whether the cell was changed.
    """
    if not packing.periodic:
        return packing, False
    if is_restricted(packing.cell):
        cell = reduced_tilt(packing.cell)
    else:
        _, r = _qr(packing.cell)
        cell = packing.cell @ np.rint(np.linalg.solve(r, reduced_tilt(r)))
    if np.array_equal(cell, packing.cell):
        return packing, False
    return Packing.create(packing.positions, packing.radii, cell, True, packing.origin), True


# ----------------------------------------------------------------------------- helpers
def _numbers(path, number, text, count, what):
    """``count`` floats from a line of text, or a GranmechError naming the line."""
    fields = text.split()
    try:
        values = [float(v) for v in fields]
    except ValueError:
        values = None
    if values is None or len(values) != count:
        raise GranmechError(f"{path}:{number}: expected {what}, got {text.strip()[:80]!r}")
    values = np.array(values)
    if not np.all(np.isfinite(values)):
        raise GranmechError(f"{path}:{number}: {what} must be finite numbers, got {text.strip()[:80]!r}")
    return values


def _whole(path, number, text, what, minimum=None) -> int:
    try:
        value = int(text.strip())
    except ValueError:
        raise GranmechError(f"{path}:{number}: expected {what} (a whole number), got {text.strip()[:80]!r}") from None
    if minimum is not None and value < minimum:
        raise GranmechError(f"{path}:{number}: {what} must be at least {minimum}, got {value}")
    return value


def _decode(path, number, raw: bytes) -> str:
    try:
        return raw.decode("utf-8").rstrip("\r\n")
    except UnicodeDecodeError as exc:
        raise GranmechError(f"{path}:{number}: not UTF-8 text (byte {exc.start} is {raw[exc.start]:#04x}); "
                            "a LAMMPS file is text") from None


def _boundary(path, number, flags: list) -> tuple:
    """Periodic flags of x, y, z from the BOX BOUNDS flags (``pp``, ``fs``, ...)."""
    periodic = []
    for flag in flags:
        if len(flag) != 2 or any(c not in "pfsm" for c in flag) or (("p" in flag) and flag != "pp"):
            raise GranmechError(f"{path}:{number}: garbled boundary flag {flag!r} (expected pp, or two of "
                                "f, s, m)")
        periodic.append(flag == "pp")
    return tuple(periodic)


def _dimension_of(coords: np.ndarray, box: Box, has_z: bool, dimension) -> int:
    """2 or 3 by the rule of the module's docstring (``dimension`` overrides)."""
    if dimension is not None:
        return int(dimension)
    if not has_z:
        return 2
    flat = bool(np.all(coords[:, 2] == coords[0, 2]))
    no_z_tilt = bool(np.all(box.cell[:2, 2] == 0) and np.all(box.cell[2, :2] == 0))
    return 2 if flat and box.periodic[2] and no_z_tilt else 3


def _check_dimension(path, dimension) -> None:
    if dimension is not None and (isinstance(dimension, bool) or dimension not in (2, 3)):
        raise GranmechError(f"{path}: dimension must be 2, 3 or None (the file decides), got {dimension!r}")


def _packing(path, where, ids, numbers, coords, radii, box: Box, scaled: bool, unwrapped: bool,
             dim: int) -> Packing:
    """Build the Packing of one frame (atoms in file order; sorted by id here).

    ``coords`` (N, 3) are the position columns as written (scaled or not); ``numbers``
    the line number of each atom; ``where`` says which frame for the messages.
    """
    order = np.argsort(ids, kind="stable")
    ids, numbers, coords, radii = ids[order], numbers[order], coords[order], radii[order]
    same = np.flatnonzero(ids[1:] == ids[:-1])
    if same.size:
        k = int(same[0])
        raise GranmechError(f"{path}:{max(numbers[k], numbers[k + 1])}: atom id {ids[k]} appears twice{where}")
    if np.any(radii <= 0):
        k = int(np.argmin(radii))
        raise GranmechError(f"{path}:{numbers[k]}: atom {ids[k]} has radius {radii[k]:g} m; radii must be "
                            "positive (LAMMPS point particles, diameter 0, are not spheres)")
    if dim == 2:
        if not np.all(coords[:, 2] == coords[0, 2]):
            raise GranmechError(f"{path}: dimension 2 needs every atom at the same z{where}")
        if not (np.all(box.cell[:2, 2] == 0) and np.all(box.cell[2, :2] == 0)):
            raise GranmechError(f"{path}: dimension 2 needs a box without z tilt (xz = yz = 0){where}")
    with np.errstate(over="ignore", invalid="ignore"):
        if scaled:
            frac = coords
            positions = box.origin + coords @ box.cell.T
        else:
            positions = coords
            frac = np.linalg.solve(box.cell, (coords - box.origin).T).T
    axes = slice(0, dim)
    periodic = box.periodic[:dim]
    if len(set(periodic)) != 1:
        names = " ".join("xyz"[a] for a in range(dim) if periodic[a])
        raise GranmechError(f"{path}: box boundary {box.boundary!r} is periodic in {names} only; a granmech "
                            "packing is periodic in every direction or in none (a mixed box, e.g. a bed on a "
                            "floor wall, cannot be read)")
    is_periodic = periodic[0]
    checked = frac[:, axes] if not (is_periodic and unwrapped) else np.zeros((1, dim))
    bad = ~np.all((checked >= -OUTSIDE_LIMIT) & (checked <= 1.0 + OUTSIDE_LIMIT), axis=1)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        shown = ", ".join(f"{v:.3g}" for v in frac[k, axes])
        raise GranmechError(f"{path}:{numbers[k]}: atom {ids[k]} lies at fractional coordinates ({shown}) of the "
                            f"box, more than {OUTSIDE_LIMIT:g} box length outside it: the box does not belong to "
                            f"these atoms{where}")
    cell, origin = box.cell[:dim, :dim], box.origin[:dim]
    if is_periodic and is_restricted(cell):
        cell = reduced_tilt(cell)
    if not is_periodic:  # widen the box to every centre (shrink-wrapped faces lag)
        lo = np.minimum(frac[:, axes].min(axis=0), 0.0)
        hi = np.maximum(frac[:, axes].max(axis=0), 1.0)
        origin = origin + cell @ lo
        cell = cell * (hi - lo)
    try:
        packing = Packing.create(positions[:, axes], radii, cell, is_periodic, origin)
    except GranmechError as exc:
        raise GranmechError(f"{path}: {exc}{where}") from None
    if not np.all(np.isfinite(packing.positions)):
        raise GranmechError(f"{path}: positions cannot be wrapped into the periodic cell (too far from it for "
                            f"floating point){where}")
    return packing


def _check_box(path, number, box: Box) -> None:
    cell = box.cell
    with np.errstate(over="ignore", invalid="ignore"):
        det = np.linalg.det(cell)
        scale = np.prod(np.linalg.norm(cell, axis=0))
    if not (np.isfinite(det) and np.isfinite(scale) and det > 1e-12 * scale):
        raise GranmechError(f"{path}:{number}: the box has no volume or is inside out (edge vectors "
                            f"{cell.T.tolist()} m); check the box lines")


# ----------------------------------------------------------------------------- dumps
def _frame_starts(path) -> list:
    """(byte offset, line number) of every ``ITEM: TIMESTEP`` line, and the file size."""
    starts, offset = [], 0
    with open(path, "rb") as fh:
        for number, line in enumerate(fh, start=1):
            if line.startswith(_TIMESTEP):
                starts.append((offset, number))
            offset += len(line)
    return starts, offset


def _segment(path, start: int, end: int, first: int) -> list:
    """Lines ``(number, text)`` of the bytes ``start:end`` of a file."""
    with open(path, "rb") as fh:
        fh.seek(start)
        raw = fh.read(end - start)
    pieces = raw.split(b"\n")
    if pieces and pieces[-1] == b"":
        pieces.pop()
    return [(first + k, _decode(path, first + k, piece)) for k, piece in enumerate(pieces)]


class _Cursor:
    """The lines of one frame, read in order, with the file's line numbers."""

    def __init__(self, path, lines, where):
        self.path, self.lines, self.k, self.where = path, lines, 0, where

    def more(self) -> bool:
        return self.k < len(self.lines)

    def next(self, what: str):
        if self.k >= len(self.lines):
            last = self.lines[-1][0] if self.lines else 0
            raise GranmechError(f"{self.path}:{last}: the file ends before {what}{self.where}; it is truncated "
                                "(a run stopped while writing it?): choose an earlier frame")
        line = self.lines[self.k]
        self.k += 1
        return line

    def item(self, name: str) -> tuple[int, str]:
        """Read the line ``ITEM: NAME ...``; returns its number and the text after NAME."""
        number, text = self.next(f"ITEM: {name}")
        head = f"ITEM: {name}"
        if not text.startswith(head):
            raise GranmechError(f"{self.path}:{number}: expected {head!r}, got {text.strip()[:80]!r}{self.where}")
        return number, text[len(head):]


def _units_item(path, lines) -> float | None:
    """Metres per length unit from the ITEM: UNITS / ITEM: TIME items before a frame (or
    None), checking that nothing else stands there."""
    factor = None
    k = 0
    while k < len(lines):
        number, text = lines[k]
        if not text.strip():
            k += 1
            continue
        item = text.strip()
        if item not in ("ITEM: UNITS", "ITEM: TIME") or k + 1 >= len(lines):
            raise GranmechError(f"{path}:{number}: not a LAMMPS dump frame: expected 'ITEM: TIMESTEP', got "
                                f"{text.strip()[:80]!r}")
        value_number, value = lines[k + 1]
        if item == "ITEM: UNITS":
            style = value.strip()
            if style not in LENGTH_UNITS:
                raise GranmechError(f"{path}:{value_number}: units {style!r}: granmech reads lengths in metres "
                                    f"and converts only {', '.join(LENGTH_UNITS)} (lj has no length scale); "
                                    "write the dump from a run in units si")
            factor = LENGTH_UNITS[style]
        k += 2
    return factor


def _read_box(cursor: _Cursor) -> Box:
    path = cursor.path
    number, rest = cursor.item("BOX BOUNDS")
    words = rest.split()
    general = words[:2] == ["abc", "origin"]
    triclinic = words[:3] == ["xy", "xz", "yz"]
    flags = words[2 if general else 3 if triclinic else 0:]
    if len(flags) not in (0, 3):
        raise GranmechError(f"{path}:{number}: garbled BOX BOUNDS line {('ITEM: BOX BOUNDS' + rest)[:80]!r} "
                            "(expected e.g. 'ITEM: BOX BOUNDS pp pp pp' or 'ITEM: BOX BOUNDS xy xz yz pp pp pp')")
    periodic = _boundary(path, number, flags) if flags else (True, True, True)
    width = 4 if general else 3 if triclinic else 2
    what = {2: "'lo hi'", 3: "'lo_bound hi_bound tilt'", 4: "'edge vector (3 numbers) and origin component'"}[width]
    rows = []
    for _ in range(3):
        row_number, text = cursor.next("the three BOX BOUNDS lines")
        rows.append(_numbers(path, row_number, text, width, f"box bounds {what}"))
    rows = np.array(rows)
    if general:
        origin, cell = rows[:, 3].copy(), rows[:, :3].T.copy()
    else:
        origin, cell = box_from_bounds(rows[:, :2], rows[:, 2] if triclinic else None)
    box = Box(origin, cell, periodic, " ".join(flags))
    _check_box(path, number, box)
    return box


def _columns(path, number, names: list):
    """Indices of id, the position columns, radius/diameter; and (scaled, unwrapped,
    has_z, is_diameter)."""
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise GranmechError(f"{path}:{number}: column(s) {', '.join(twice)} appear twice in ITEM: ATOMS")
    index = {name: k for k, name in enumerate(names)}
    shown = " ".join(names)[:120] or "(none)"
    if "id" not in index:
        raise GranmechError(f"{path}:{number}: no id column in ITEM: ATOMS ({shown}); add id to the dump custom "
                            "command")
    # a complete x y z set first; then x y without z (a 2D dump)
    found = [(columns, scaled, unwrapped) for width in (3, 2) for columns, scaled, unwrapped in
             ((c[:width], s, u) for c, s, u in POSITION_COLUMNS) if all(c in index for c in columns)]
    if found:
        columns, scaled, unwrapped = found[0]
        xyz, has_z = [index[c] for c in columns], len(columns) == 3
    else:
        raise GranmechError(f"{path}:{number}: no positions in ITEM: ATOMS ({shown}); add x y z (or xs ys zs, "
                            "xu yu zu) to the dump custom command")
    if "radius" in index:
        size, is_diameter = index["radius"], False
    elif "diameter" in index:
        size, is_diameter = index["diameter"], True
    else:
        raise GranmechError(f"{path}:{number}: no radius or diameter column in ITEM: ATOMS ({shown}); add radius "
                            "to the dump custom command")
    return index["id"], xyz, size, scaled, unwrapped, has_z, is_diameter


def _read_frame(path, lines, where, units):
    """Parse one frame's lines into (timestep, ids, line numbers, coords, radii, box,
    scaled, unwrapped, has_z)."""
    cursor = _Cursor(path, lines, where)
    number, _ = cursor.item("TIMESTEP")
    number, text = cursor.next("the timestep")
    timestep = _whole(path, number, text, "the timestep")
    cursor.item("NUMBER OF ATOMS")
    number, text = cursor.next("the number of atoms")
    n = _whole(path, number, text, "the number of atoms", minimum=1)
    box = _read_box(cursor)
    number, rest = cursor.item("ATOMS")
    names = rest.split()
    i_id, xyz, i_size, scaled, unwrapped, has_z, is_diameter = _columns(path, number, names)
    width = len(names)
    rest = [text for _, text in cursor.lines[cursor.k:cursor.k + n]]
    short = next((k for k, text in enumerate(rest) if text.startswith("ITEM:")), len(rest))
    if short < n:  # (checked before allocating: NUMBER OF ATOMS may be garbage)
        last = cursor.lines[cursor.k + short - 1][0]
        raise GranmechError(f"{path}:{last}: the frame ends after {short} of its {n} atoms (NUMBER OF ATOMS)"
                            f"{where}; the file is truncated (a run stopped while writing it?): choose an "
                            "earlier frame")
    ids = np.empty(n, dtype=np.int64)
    numbers = np.empty(n, dtype=np.int64)
    coords = np.zeros((n, 3))
    sizes = np.empty(n)
    wanted = [*xyz, i_size]
    for k in range(n):
        number, text = cursor.next("the atoms")
        fields = text.split()
        if len(fields) != width:
            raise GranmechError(f"{path}:{number}: atom line has {len(fields)} values, ITEM: ATOMS names {width} "
                                f"columns{where}")
        try:
            ids[k] = int(fields[i_id])
            values = [float(fields[c]) for c in wanted]
        except (ValueError, OverflowError):
            raise GranmechError(f"{path}:{number}: not a number in the id, position or radius columns: "
                                f"{text.strip()[:80]!r}{where}") from None
        if not all(np.isfinite(values)):
            raise GranmechError(f"{path}:{number}: NaN or infinite value in the position or radius columns"
                                f"{where}")
        coords[k, :len(xyz)] = values[:-1]
        sizes[k] = values[-1]
        numbers[k] = number
    while cursor.more():  # only the next frame's ITEM: TIME (or blank lines) may follow
        number, text = cursor.next("")
        if not text.strip():
            continue
        if text.strip() in ("ITEM: TIME", "ITEM: UNITS") and cursor.more():
            cursor.next("")
            continue
        raise GranmechError(f"{path}:{number}: more lines than the {n} atoms the frame announces (NUMBER OF "
                            f"ATOMS){where}: {text.strip()[:60]!r}")
    radii = sizes / 2.0 if is_diameter else sizes
    if units is not None and units != 1.0:
        coords = coords if scaled else coords * units
        radii = radii * units
        box = Box(box.origin * units, box.cell * units, box.periodic, box.boundary)
    return timestep, ids, numbers, coords, radii, box, scaled, unwrapped, has_z


def read_dump(path, frame: int | None = None, dimension: int | None = None) -> PackingFile:
    """Read one frame of a LAMMPS/LIGGGHTS ``dump custom`` file.

    Parameters
    ----------
    path : str
    frame : int, optional
        Which frame: 0 the first, -1 (the default) the last; negative counts from the end.
    dimension : {2, 3}, optional
        Override the 2D rule of the module's docstring.

    Returns
    -------
    PackingFile
        The packing (SI units, atoms sorted by id) and metadata ``{"source": "lammps-dump",
        "timestep", "frame", "frames", "boundary"}``; no contact state.

    Raises
    ------
    GranmechError
        For a file that is not a dump, a missing column, a truncated frame, a value that
        is not a number, a box that does not hold the atoms, a mixed periodic box, or a
        frame out of range (the message names the file and line).
    """
    _check_dimension(path, dimension)
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, (int, np.integer))):
        raise GranmechError(f"{path}: the frame must be a whole number, got {frame!r}")
    try:
        starts, size = _frame_starts(path)
        if not starts:
            raise GranmechError(f"{path}: no 'ITEM: TIMESTEP' line: not a LAMMPS dump (written by dump custom)")
        count = len(starts)
        k = count - 1 if frame is None else int(frame)
        if not -count <= k < count:
            raise GranmechError(f"{path}: frame {k} does not exist: the file has {count} frame(s), 0 to {count - 1} "
                                f"(or -{count} to -1 from the end)")
        k %= count
        units = _units_item(path, _segment(path, 0, starts[0][0], 1))
        end = starts[k + 1][0] if k + 1 < count else size
        lines = _segment(path, starts[k][0], end, starts[k][1])
    except OSError as exc:
        raise GranmechError(f"cannot read {path}: {exc.strerror or exc}") from None
    where = f" (frame {k} of {count})" if count > 1 else ""
    timestep, ids, numbers, coords, radii, box, scaled, unwrapped, has_z = _read_frame(path, lines, where, units)
    dim = _dimension_of(coords if not scaled else box.origin + coords @ box.cell.T, box, has_z, dimension)
    if dim == 3 and not has_z:
        raise GranmechError(f"{path}: dimension 3 needs a z column")
    packing = _packing(path, where, ids, numbers, coords, radii, box, scaled, unwrapped, dim)
    meta = {"source": "lammps-dump", "timestep": timestep, "frame": k, "frames": count,
            "boundary": box.boundary or "pp pp pp"}
    return PackingFile(packing, metadata=meta)


def _lammps_box(packing: Packing):
    """Origin and 3x3 cell of a packing's box as LAMMPS takes it (2D: z from -0.5 to 0.5,
    LAMMPS's default and what it requires of a general triclinic 2D box)."""
    if packing.dim == 3:
        return packing.origin.astype(float), packing.cell.astype(float)
    cell = np.zeros((3, 3))
    cell[:2, :2] = packing.cell
    cell[2, 2] = 1.0
    return np.array([*packing.origin, -0.5]), cell


def _num(value) -> str:
    """The shortest text that reads back as the same float64."""
    return repr(float(value))


def _positions3(packing: Packing) -> np.ndarray:
    return packing.positions if packing.dim == 3 else np.column_stack([packing.positions,
                                                                       np.zeros(packing.n_particles)])


def write_dump(path, packing: Packing, contacts=None, state=None, metadata=None, timestep: int = 0) -> None:
    """Write a packing as one frame of a ``dump custom`` file: ``id type x y z radius``.

    A restricted cell (see :func:`is_restricted`) is written in LAMMPS's triclinic
    bounding-box form (orthogonal when it has no tilt); any other cell in the general
    triclinic form (``ITEM: BOX BOUNDS abc origin``).  Boundary flags: ``pp`` for a
    periodic packing, ``ff`` for a box (2D: z is ``pp``).  Contacts, state and metadata
    are not written (a dump holds none of them).
    """
    origin, cell = _lammps_box(packing)
    flag = "pp" if packing.periodic else "ff"
    flags = " ".join([flag, flag, flag if packing.dim == 3 else "pp"])
    lines = [f"ITEM: TIMESTEP\n{int(timestep)}\n", f"ITEM: NUMBER OF ATOMS\n{packing.n_particles}\n"]
    if not is_restricted(cell):
        lines.append(f"ITEM: BOX BOUNDS abc origin {flags}\n")
        lines += [" ".join(f"{_num(v)}" for v in (*cell[:, a], origin[a])) + "\n" for a in range(3)]
    elif np.all(np.triu(cell, 1) == 0):
        lines.append(f"ITEM: BOX BOUNDS {flags}\n")
        lines += [f"{_num(origin[a])} {_num(origin[a] + cell[a, a])}\n" for a in range(3)]
    else:
        bounds, tilt = bounds_from_box(origin, cell)
        lines.append(f"ITEM: BOX BOUNDS xy xz yz {flags}\n")
        lines += [f"{_num(bounds[a, 0])} {_num(bounds[a, 1])} {_num(tilt[a])}\n" for a in range(3)]
    lines.append("ITEM: ATOMS id type x y z radius\n")
    pos = _positions3(packing)
    lines += [f"{k + 1} 1 {_num(p[0])} {_num(p[1])} {_num(p[2])} {_num(r)}\n" for k, (p, r) in
              enumerate(zip(pos, packing.radii))]
    with open(path, "w", encoding="utf-8") as fh:
        fh.writelines(lines)


# ----------------------------------------------------------------------------- data files
_HEADER_BOX = {"xlo xhi": 0, "ylo yhi": 1, "zlo zhi": 2}
_GENERAL = {"avec": 0, "bvec": 1, "cvec": 2}
_SPHERE_STYLES = ("sphere", "granular")


def _strip_comment(text: str) -> tuple[str, str]:
    body, _, comment = text.partition("#")
    return body.strip(), comment.strip()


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
    # the Atoms section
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


DUMP = Format(read_dump, write_dump, frames=True)
DATA = Format(read_data, write_data, frames=False)

__all__ = ["read_dump", "write_dump", "read_data", "write_data", "restricted", "is_restricted", "reduced_tilt",
           "within_tilt_limits", "box_from_bounds", "bounds_from_box", "Box", "DUMP", "DATA", "LENGTH_UNITS",
           "DENSITY"]
