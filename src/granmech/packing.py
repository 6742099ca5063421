"""Particles in a cell: the :class:`Packing` value.

Conventions used throughout granmech
------------------------------------
* SI units: metres, newtons, pascals.  In 2D every extensive quantity is **per unit
  thickness**: a disk's "volume" is its area (m^2), a contact force is N/m, a contact
  stiffness is (N/m)/m = Pa, and stress is N/m / m = Pa.
* The cell is a ``d x d`` matrix whose **columns** are the lattice vectors; a point
  with fractional coordinates ``s`` (in [0, 1)^d) is at ``origin + cell @ s``.  Sheared
  (non-orthogonal) cells are allowed.  A non-periodic packing uses the same matrix as
  its bounding box.
* Stress and strain are **compression positive**, as in geomechanics and in the paper
  (biaxial compression is ``d sigma_yy > 0``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import GranmechError, require


@dataclass(frozen=True)
class Packing:
    """Spherical particles (disks in 2D, spheres in 3D) and their cell.

    Build one with :meth:`Packing.create`, which validates and wraps.

    Attributes
    ----------
    positions : ndarray, shape (N, d)
        Particle centroids (m).
    radii : ndarray, shape (N,)
        Particle radii (m), all positive.
    cell : ndarray, shape (d, d)
        Lattice vectors as columns (m).  For a non-periodic packing: the box edges.
    periodic : bool
        True for a periodic cell, False for a finite specimen in a box.
    origin : ndarray, shape (d,)
        Corner of the cell (m).
    """

    positions: np.ndarray
    radii: np.ndarray
    cell: np.ndarray
    periodic: bool = True
    origin: np.ndarray = field(default=None)  # type: ignore[assignment]

    # ------------------------------------------------------------------ creation
    @classmethod
    def create(cls, positions, radii, cell, periodic: bool = True, origin=None,
               wrap: bool = True) -> "Packing":
        """Validate the data, wrap periodic positions into the cell, return a Packing.

        Parameters
        ----------
        positions : array_like, shape (N, d)
        radii : array_like, shape (N,) or scalar
        cell : array_like, shape (d, d) or (d,)
            Lattice vectors as columns, or the edge lengths of an orthogonal cell.
        periodic : bool
        origin : array_like, shape (d,), optional
            Defaults to zero.
        wrap : bool
            Wrap periodic positions into the cell (default).  A simulation keeps its
            positions unwrapped so that contact images stay the same within a run.

        Raises
        ------
        GranmechError
            On wrong shapes, NaN/inf, non-positive radii, a degenerate cell, or (for a
            non-periodic box) particles whose centre lies outside the box.
        """
        positions = np.array(positions, dtype=float, copy=True)
        require(positions.ndim == 2 and positions.shape[1] in (2, 3),
                f"positions must have shape (N, 2) or (N, 3), got {positions.shape}")
        n, d = positions.shape
        require(n >= 1, "a packing needs at least one particle")
        radii = np.asarray(radii, dtype=float)
        require(radii.ndim == 0 or radii.shape == (n,), f"radii must have shape ({n},), got {radii.shape}")
        radii = np.broadcast_to(radii, (n,)).copy()
        cell = np.asarray(cell, dtype=float)
        if cell.ndim == 1:
            require(cell.shape == (d,), f"cell lengths must have {d} entries, got {cell.shape}")
            cell = np.diag(cell)
        require(cell.shape == (d, d), f"cell must be a {d}x{d} matrix, got shape {cell.shape}")
        origin = np.zeros(d) if origin is None else np.array(origin, dtype=float).reshape(d)
        require(np.all(np.isfinite(positions)), "positions contain NaN or infinite values")
        require(np.all(np.isfinite(radii)), "radii contain NaN or infinite values")
        require(np.all(radii > 0), f"radii must be positive (smallest is {radii.min():g} m)")
        require(np.all(np.isfinite(cell)) and np.all(np.isfinite(origin)),
                "cell contains NaN or infinite values")
        det = np.linalg.det(cell)
        require(abs(det) > 0 and np.isfinite(det), "cell matrix is singular (zero volume)")
        frac = np.linalg.solve(cell, (positions - origin).T).T
        if periodic and wrap:
            # subtract whole lattice vectors only: positions already inside stay bitwise
            shift = np.floor(frac)
            if np.any(shift != 0):
                moved = np.any(shift != 0, axis=1)
                with np.errstate(over="ignore", invalid="ignore"):  # checked just below
                    positions[moved] -= shift[moved] @ cell.T
                require(np.all(np.isfinite(positions)),
                        "positions lie too far outside the periodic cell to wrap into it")
        elif not periodic:
            tol = 1e-12
            outside = np.any((frac < -tol) | (frac > 1 + tol), axis=1)
            if np.any(outside):
                k = int(np.flatnonzero(outside)[0])
                raise GranmechError(
                    f"{int(outside.sum())} particle(s) lie outside the non-periodic box "
                    f"(first: particle {k} at {positions[k].tolist()}); enlarge the box or use a periodic cell")
        return cls(positions=positions, radii=radii, cell=cell.copy(), periodic=bool(periodic), origin=origin)

    # ---------------------------------------------------------------- properties
    @property
    def n_particles(self) -> int:
        return int(self.positions.shape[0])

    @property
    def dim(self) -> int:
        return int(self.positions.shape[1])

    @property
    def volume(self) -> float:
        """Cell area (2D, m^2 per unit thickness... i.e. m^2) or volume (3D, m^3)."""
        return float(abs(np.linalg.det(self.cell)))

    @property
    def particle_volumes(self) -> np.ndarray:
        """Area of each disk (2D) or volume of each sphere (3D), shape (N,)."""
        if self.dim == 2:
            return np.pi * self.radii**2
        return 4.0 / 3.0 * np.pi * self.radii**3

    @property
    def solid_volume(self) -> float:
        return float(self.particle_volumes.sum())

    @property
    def void_ratio(self) -> float:
        """Void ratio e = (V - V_s) / V_s (Table 1)."""
        vs = self.solid_volume
        return float((self.volume - vs) / vs)

    @property
    def fractional_positions(self) -> np.ndarray:
        """Positions in cell coordinates, shape (N, d)."""
        return np.linalg.solve(self.cell, (self.positions - self.origin).T).T

    def face_heights(self) -> np.ndarray:
        """Distance between each pair of opposite cell faces, shape (d,) (m)."""
        inv = np.linalg.inv(self.cell)
        return 1.0 / np.linalg.norm(inv, axis=1)

    # ------------------------------------------------------------------ changes
    def deformed(self, gradient: np.ndarray, displacements: np.ndarray | None = None) -> "Packing":
        """Apply ``x -> F x + u`` and ``cell -> F cell`` and return the new packing.

        Parameters
        ----------
        gradient : ndarray, shape (d, d)
            Deformation gradient F = I + grad(u) of the cell (tension-positive
            displacement gradient; granmech's compression-positive strain is
            ``-grad(u)^T`` of it).
        displacements : ndarray, shape (N, d), optional
            Extra (fluctuating) particle displacements (m).
        """
        gradient = np.asarray(gradient, dtype=float)
        pos = self.origin + (self.positions - self.origin) @ gradient.T
        if displacements is not None:
            pos = pos + displacements
        return Packing.create(pos, self.radii, gradient @ self.cell, self.periodic, self.origin,
                              wrap=False)

    def rotated(self, rotation: np.ndarray) -> "Packing":
        """The packing rigidly rotated by the orthogonal matrix ``rotation`` about the origin."""
        rotation = np.asarray(rotation, dtype=float)
        require(np.allclose(rotation @ rotation.T, np.eye(self.dim), atol=1e-12),
                "rotation matrix is not orthogonal")
        return Packing.create(self.positions @ rotation.T, self.radii, rotation @ self.cell,
                              self.periodic, rotation @ self.origin)

    def with_positions(self, positions: np.ndarray, wrap: bool = False) -> "Packing":
        return Packing.create(positions, self.radii, self.cell, self.periodic, self.origin, wrap=wrap)

    def wrapped(self) -> "Packing":
        """The same packing with periodic positions wrapped into the cell."""
        return Packing.create(self.positions, self.radii, self.cell, self.periodic, self.origin)

    def subset(self, index) -> "Packing":
        return replace(self, positions=self.positions[index], radii=self.radii[index])
