"""Contact detection and the :class:`ContactSet` value (paper Eq. 1 geometry).

A contact ``c`` joins particle ``i`` to particle ``j`` seen through the periodic image
``shift`` (an integer vector): the branch vector is

    l_c = x_j + cell @ shift_c - x_i,           (centroid i -> centroid j)

the unit normal ``n_c = l_c / |l_c|`` points from ``i`` to ``j``, the overlap is
``R_i + R_j - |l_c|`` (positive when the particles interpenetrate) and the contact
point lies on the line of centres at the distances ``arm_i = R_i - overlap/2`` from
``i`` and ``arm_j = R_j - overlap/2`` from ``j``, so that the contact vectors of Eq. 1
are ``r_i = arm_i n`` and ``r_j = -arm_j n`` and ``r_i - r_j = l``.

Detection uses a k-d tree (``scipy.spatial.cKDTree``), O(N log N).  Orthogonal
periodic cells use the tree's own periodic box; sheared cells add ghost images of the
particles near the faces.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.spatial import cKDTree

from .errors import GranmechError, require
from .packing import Packing

#: Default relative contact tolerance: particles whose gap is at most
#: ``tolerance * (R_i + R_j)`` count as touching.  Small enough for exact lattices
#: (whose gaps are round-off, ~1e-16) yet far below any physical overlap.
DEFAULT_CONTACT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class ContactSet:
    """Geometry of the contacts of a packing; one row per contact.

    Attributes
    ----------
    i, j : ndarray of int, shape (C,)
        Particle indices (``i < j``, or ``i == j`` never).
    shift : ndarray of int, shape (C, d)
        Periodic image of ``j`` (zero for a non-periodic packing).
    branch : ndarray, shape (C, d)
        Branch vectors l (m), from centroid i to centroid j.
    normal : ndarray, shape (C, d)
        Unit normals, from i to j.
    overlap : ndarray, shape (C,)
        R_i + R_j - |l| (m); slightly negative for touching-within-tolerance pairs.
    arm_i, arm_j : ndarray, shape (C,)
        Distances from the centroids to the contact point (m).
    n_particles : int
    """

    i: np.ndarray
    j: np.ndarray
    shift: np.ndarray
    branch: np.ndarray
    normal: np.ndarray
    overlap: np.ndarray
    arm_i: np.ndarray
    arm_j: np.ndarray
    n_particles: int

    @property
    def n_contacts(self) -> int:
        return int(self.i.shape[0])

    @property
    def dim(self) -> int:
        return int(self.branch.shape[1])

    @property
    def length(self) -> np.ndarray:
        """|l_c| (m), shape (C,)."""
        return np.linalg.norm(self.branch, axis=1)

    @property
    def contact_vector_i(self) -> np.ndarray:
        """r from centroid i to the contact point (Eq. 1), shape (C, d)."""
        return self.arm_i[:, None] * self.normal

    @property
    def contact_vector_j(self) -> np.ndarray:
        """r from centroid j to the contact point (Eq. 1), shape (C, d)."""
        return -self.arm_j[:, None] * self.normal

    def contact_counts(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Number of contacts of each particle, shape (N,); ``mask`` selects contacts."""
        i, j = (self.i, self.j) if mask is None else (self.i[mask], self.j[mask])
        return np.bincount(i, minlength=self.n_particles) + np.bincount(j, minlength=self.n_particles)

    def keys(self) -> np.ndarray:
        """One structured key per contact (i, j, shift) for matching contact sets."""
        return np.concatenate([self.i[:, None], self.j[:, None], self.shift], axis=1)

    def subset(self, mask) -> "ContactSet":
        return ContactSet(self.i[mask], self.j[mask], self.shift[mask], self.branch[mask],
                          self.normal[mask], self.overlap[mask], self.arm_i[mask],
                          self.arm_j[mask], self.n_particles)


# --------------------------------------------------------------------------- kernels
def contact_geometry(positions, radii, cell, i, j, shift):
    """Branch vectors, normals, overlaps and arms of given pairs (pure kernel).

    Parameters
    ----------
    positions : ndarray, shape (N, d)
    radii : ndarray, shape (N,)
    cell : ndarray, shape (d, d)
    i, j : ndarray of int, shape (C,)
    shift : ndarray of int, shape (C, d)

    Returns
    -------
    branch, normal : ndarray, shape (C, d)
    overlap, arm_i, arm_j : ndarray, shape (C,)
    """
    branch = positions[j] - positions[i] + shift @ cell.T
    dist = np.linalg.norm(branch, axis=1)
    normal = branch / dist[:, None]
    overlap = radii[i] + radii[j] - dist
    return branch, normal, overlap, radii[i] - 0.5 * overlap, radii[j] - 0.5 * overlap


def _periodic_pairs_orthogonal(frac_pos, lengths, cutoff):
    """Pairs within ``cutoff`` in an orthogonal periodic box; returns (i, j, shift)."""
    pos = frac_pos * lengths
    pos = np.clip(pos, 0.0, np.nextafter(lengths, 0.0))
    tree = cKDTree(pos, boxsize=lengths)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    delta = frac_pos[j] - frac_pos[i]
    shift = -np.rint(delta).astype(np.int64)
    return i, j, shift


def _periodic_pairs_general(frac_pos, cell, cutoff):
    """Pairs within ``cutoff`` in a sheared periodic cell via ghost images."""
    n, d = frac_pos.shape
    heights = 1.0 / np.linalg.norm(np.linalg.inv(cell), axis=1)
    margin = cutoff / heights  # in fractional units, per axis
    pts = [frac_pos @ cell.T]
    owner = [np.arange(n)]
    shifts = [np.zeros((n, d), dtype=np.int64)]
    for m in product((-1, 0, 1), repeat=d):
        if not any(m):
            continue
        s = frac_pos + np.asarray(m)
        keep = np.all((s > -margin) & (s < 1.0 + margin), axis=1)
        if np.any(keep):
            pts.append(s[keep] @ cell.T)
            owner.append(np.flatnonzero(keep))
            shifts.append(np.broadcast_to(np.asarray(m, dtype=np.int64), (int(keep.sum()), d)))
    pts = np.concatenate(pts)
    owner = np.concatenate(owner)
    shifts = np.concatenate(shifts)
    tree = cKDTree(pts)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    # keep pairs with at least one real point; put the real point first
    real_a = a < n
    real_b = b < n
    keep = real_a | real_b
    a, b, real_a = a[keep], b[keep], real_a[keep]
    first = np.where(real_a, a, b)
    second = np.where(real_a, b, a)
    i = owner[first]
    j = owner[second]
    shift = shifts[second] - shifts[first]
    # canonical orientation i < j (self-images are excluded by the cell size check)
    flip = i > j
    i, j = np.where(flip, j, i), np.where(flip, i, j)
    shift = np.where(flip[:, None], -shift, shift)
    keys = np.concatenate([i[:, None], j[:, None], shift], axis=1)
    keys = np.unique(keys, axis=0)
    return keys[:, 0], keys[:, 1], keys[:, 2:]


def candidate_pairs(packing: Packing, cutoff: float):
    """All pairs (i, j, shift) whose centroids are closer than ``cutoff`` (m).

    Raises
    ------
    GranmechError
        If a periodic cell is too small for the cutoff (a particle would touch its
        own image or one neighbour through two images).
    """
    d = packing.dim
    if packing.n_particles < 2:
        return (np.zeros(0, dtype=np.int64),) * 2 + (np.zeros((0, d), dtype=np.int64),)
    if not packing.periodic:
        tree = cKDTree(packing.positions)
        pairs = tree.query_pairs(cutoff, output_type="ndarray")
        return pairs[:, 0], pairs[:, 1], np.zeros((pairs.shape[0], d), dtype=np.int64)
    heights = packing.face_heights()
    if np.any(heights <= 2.0 * cutoff):
        raise GranmechError(
            f"periodic cell too small: face height {heights.min():.4g} m is not more than twice "
            f"the contact cutoff {cutoff:.4g} m; use a larger cell or fewer/smaller particles")
    frac = packing.fractional_positions
    frac = frac - np.floor(frac)
    cell = packing.cell
    if np.allclose(cell, np.diag(np.diag(cell)), rtol=0, atol=1e-14 * np.abs(cell).max()):
        i, j, shift = _periodic_pairs_orthogonal(frac, np.abs(np.diag(cell)), cutoff)
        shift = shift * np.sign(np.diag(cell)).astype(np.int64)
    else:
        i, j, shift = _periodic_pairs_general(frac, cell, cutoff)
    # shifts found for the wrapped positions; correct them for the stored (possibly
    # unwrapped) positions: l = x_j + cell @ shift - x_i must hold for the stored x.
    offset = np.floor(packing.fractional_positions).astype(np.int64)
    shift = shift - offset[j] + offset[i]
    return i, j, shift


def detect_contacts(packing: Packing, tolerance: float = DEFAULT_CONTACT_TOLERANCE) -> ContactSet:
    """Find all touching or overlapping pairs of a packing.

    Two particles are in contact when ``|l| <= (R_i + R_j) * (1 + tolerance)``.

    Parameters
    ----------
    packing : Packing
    tolerance : float
        Relative gap tolerance (dimensionless, >= 0).

    Returns
    -------
    ContactSet
        Sorted by (i, j, shift) so that the same packing gives the same contact set.
    """
    require(np.isfinite(tolerance) and tolerance >= 0,
            f"contact tolerance must be a non-negative number, got {tolerance}")
    cutoff = 2.0 * packing.radii.max() * (1.0 + tolerance)
    i, j, shift = candidate_pairs(packing, cutoff)
    return contacts_from_pairs(packing, i, j, shift, tolerance)


def contacts_from_pairs(packing: Packing, i, j, shift, tolerance: float = DEFAULT_CONTACT_TOLERANCE,
                        keep_all: bool = False) -> ContactSet:
    """Build a sorted :class:`ContactSet` from candidate pairs, keeping touching ones.

    ``keep_all=True`` keeps every candidate (used for Verlet lists), sorted.
    """
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    shift = np.asarray(shift, dtype=np.int64).reshape(len(i), packing.dim)
    branch, normal, overlap, arm_i, arm_j = contact_geometry(
        packing.positions, packing.radii, packing.cell, i, j, shift)
    if keep_all:
        mask = np.ones(len(i), dtype=bool)
    else:
        mask = overlap >= -tolerance * (packing.radii[i] + packing.radii[j])
    order = np.lexsort(tuple(shift[mask].T[::-1]) + (j[mask], i[mask]))
    sel = np.flatnonzero(mask)[order]
    return ContactSet(i[sel], j[sel], shift[sel], branch[sel], normal[sel], overlap[sel],
                      arm_i[sel], arm_j[sel], packing.n_particles)


def refresh_geometry(packing: Packing, contacts: ContactSet) -> ContactSet:
    """The same pairs with their geometry recomputed for the (moved) packing."""
    branch, normal, overlap, arm_i, arm_j = contact_geometry(
        packing.positions, packing.radii, packing.cell, contacts.i, contacts.j, contacts.shift)
    return ContactSet(contacts.i, contacts.j, contacts.shift, branch, normal, overlap, arm_i,
                      arm_j, packing.n_particles)
