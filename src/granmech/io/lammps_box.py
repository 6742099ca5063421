"""What LAMMPS's dump and data files share: their units (:data:`LENGTH_UNITS`), the
simulation box (:class:`Box`; orthogonal or triclinic, restricted or general, and the
packing's cell from it and back: :func:`box_from_bounds`, :func:`bounds_from_box`,
:func:`restricted`, :func:`reduced_tilt`), and the checks of their numbers, boundaries
and dimension, each refusal one line naming the file and the line.  The file formats
are described in :mod:`granmech.io.lammps`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import GranmechError
from ..packing import Packing


#: metres per length unit of the LAMMPS ``units`` styles a dump can name; ``lj`` has none
LENGTH_UNITS = {"si": 1.0, "cgs": 1e-2, "micro": 1e-6, "nano": 1e-9, "metal": 1e-10, "real": 1e-10}
#: seconds per time unit and newtons per force unit of LAMMPS's unit styles (its "units"
#: documentation: cgs dyne; micro picogram-micrometre/microsecond^2; nano
#: attogram-nanometre/nanosecond^2; metal eV/Angstrom; real kcal/mol-Angstrom)
TIME_UNITS = {"si": 1.0, "cgs": 1.0, "micro": 1e-6, "nano": 1e-9, "metal": 1e-12, "real": 1e-15}
FORCE_UNITS = {"si": 1.0, "cgs": 1e-5, "micro": 1e-9, "nano": 1e-12, "metal": 1.602176634e-19 / 1e-10,
               "real": 4184.0 / 6.02214076e23 / 1e-10}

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
