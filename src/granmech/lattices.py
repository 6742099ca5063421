"""Regular packings with closed-form answers: hexagonal disks, simple cubic and FCC spheres.

Each returns a periodic :class:`~granmech.packing.Packing` of touching equal particles
(gaps are exactly zero up to round-off), the standard test beds of Eq. 8.
"""

from __future__ import annotations

import numpy as np

from .errors import require
from .packing import Packing


def _tile(basis_frac, lattice, reps):
    d = lattice.shape[0]
    grid = np.stack(np.meshgrid(*[np.arange(r) for r in reps], indexing="ij"), -1).reshape(-1, d)
    frac = (grid[:, None, :] + np.asarray(basis_frac)[None]).reshape(-1, d)
    cell = lattice * np.asarray(reps)[None, :]  # columns scaled
    return frac @ lattice.T, cell


def hexagonal(radius: float, nx: int = 4, ny: int = 4) -> Packing:
    """Triangular (hexagonal) packing of equal disks, 6 contacts per disk.

    The cell holds ``nx x ny`` rectangular unit cells of two disks each
    (``2r x 2 sqrt(3) r``); ``nx >= 3`` and ``ny >= 2`` so that the cell is more than
    two contact distances wide.
    """
    require(nx >= 3 and ny >= 2, "hexagonal lattice needs nx >= 3 and ny >= 2")
    a = 2.0 * radius
    lattice = np.diag([a, np.sqrt(3.0) * a])
    pos, cell = _tile([[0.0, 0.0], [0.5, 0.5]], lattice, (nx, ny))
    return Packing.create(pos, radius, cell)


def simple_cubic(radius: float, n: int = 3) -> Packing:
    """Simple cubic packing of equal spheres (6 contacts each), ``n^3`` spheres."""
    require(n >= 3, "simple cubic lattice needs n >= 3")
    lattice = np.eye(3) * 2.0 * radius
    pos, cell = _tile([[0.0, 0.0, 0.0]], lattice, (n, n, n))
    return Packing.create(pos, radius, cell)


def face_centred_cubic(radius: float, n: int = 2) -> Packing:
    """FCC packing of equal spheres (12 contacts each), ``4 n^3`` spheres."""
    require(n >= 2, "FCC lattice needs n >= 2")
    lattice = np.eye(3) * 2.0 * np.sqrt(2.0) * radius
    basis = [[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]
    pos, cell = _tile(basis, lattice, (n, n, n))
    return Packing.create(pos, radius, cell)
