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

from .errors import CellTooSmallError, require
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
        ``R_i + R_j - |l|`` (m); slightly negative for touching-within-tolerance pairs.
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
        """``|l_c|`` (m), shape (C,)."""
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


#: Options of the k-d trees of the ghost-image search.  An unbalanced tree (split at
#: the midpoint of the bounding box) with small leaves builds up to 3x faster than
#: SciPy's default and answers ``query_pairs`` faster for the uniform densities of
#: granular packings; the pairs found do not depend on them (but for pairs within
#: round-off of the cutoff).
_TREE_OPTIONS = {"leafsize": 8, "balanced_tree": False, "compact_nodes": False}


def _half_shell(d):
    """Image offsets with their first nonzero component positive (one of each +-m)."""
    return [np.asarray(m, dtype=np.int64) for m in product((-1, 0, 1), repeat=d)
            if any(m) and m[int(np.flatnonzero(m)[0])] > 0]


def _pair_key(i, j, n):
    """``i * n + j``: an int64 key ordered like (i, j), or None if it could overflow."""
    if n > 0 and n <= 3_037_000_499:  # n * n < 2**63
        return i * n + j
    return None


def match_pairs(i_from, j_from, i_to, j_to, n: int) -> np.ndarray:
    """For each pair (i_to, j_to), the index of the same (i, j) among (i_from, j_from), or -1.

    Pairs are matched by (i, j) alone, which a periodic cell that passes the size check
    makes unique (one image per pair); a caller that needs the same image compares the
    shifts of the matches.
    """
    src = np.full(len(i_to), -1, dtype=np.int64)
    if len(i_from) == 0 or len(i_to) == 0:
        return src
    key_from = np.asarray(i_from, dtype=np.int64) * n + np.asarray(j_from, dtype=np.int64)
    key_to = np.asarray(i_to, dtype=np.int64) * n + np.asarray(j_to, dtype=np.int64)
    order = np.argsort(key_from)
    found = order[np.minimum(np.searchsorted(key_from, key_to, sorter=order), len(key_from) - 1)]
    hit = key_from[found] == key_to
    src[hit] = found[hit]
    return src


def _periodic_pairs_general(frac_pos, cell, cutoff, exact_cartesian=True):
    """Pairs within ``cutoff`` in a (sheared) periodic cell via ghost images.

    Ghost images are made only for the half of the neighbouring images whose offset
    has its first nonzero component positive: a pair that touches through the image
    ``m`` is found once, either as (i, ghost of j at m) or as (ghost of i at -m, j)
    (the cell size check of :func:`candidate_pairs` excludes a pair touching through
    two images, or a particle its own image).  ``exact_cartesian=False`` computes the
    Cartesian points without BLAS (may differ from ``frac @ cell.T`` in the last bit).

    Returns (i, j, shift) with ``i < j``, sorted by (i, j, shift) and unique: the rows
    of ``np.unique`` of the keys.
    """
    n, d = frac_pos.shape
    heights = 1.0 / np.linalg.norm(np.linalg.inv(cell), axis=1)
    margin = cutoff / heights  # in fractional units, per axis
    cart = (lambda s: s @ cell.T) if exact_cartesian else (lambda s: _to_cartesian(s, cell))
    pts = [cart(frac_pos)]
    owner = [np.arange(n)]
    images = [np.zeros((1, d), dtype=np.int64)]  # image of each ghost block
    sizes = [n]
    for m in _half_shell(d):
        s = frac_pos + m
        keep = np.flatnonzero(np.all((s > -margin) & (s < 1.0 + margin), axis=1))
        if keep.size:
            pts.append(cart(s[keep]))
            owner.append(keep)
            images.append(m[None, :])
            sizes.append(keep.size)
    pts = np.concatenate(pts)
    owner = np.concatenate(owner)
    tree = cKDTree(pts, copy_data=False, **_TREE_OPTIONS)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]  # a < b
    keep = np.flatnonzero(a < n)  # at least one real point; ghost-ghost pairs repeat others
    i, b = a[keep], b[keep]  # i real, b real or ghost
    del pairs, a, keep
    j = owner[b]
    # one int64 key per pair, (i, j, shift) in lexicographic order: the shift (entries
    # -1, 0, 1) in base 3, first component most significant; (j, i, -shift) is
    # canonical when i > j, and -shift has the code 3^d - 1 - code(shift)
    base = 3 ** d
    images = np.concatenate(images)
    digits = (images + 1) @ (3 ** np.arange(d - 1, -1, -1, dtype=np.int64))
    code = np.repeat(digits, sizes)[b]
    flip = i > j
    if n * n * base < 2**63:
        code[flip] = base - 1 - code[flip]
        key = (np.minimum(i, j) * n + np.maximum(i, j)) * base + code
        key = np.sort(key)  # (np.unique is ~50x slower than a sort in NumPy 2.x)
        if key.size > 1:
            dup = key[1:] == key[:-1]
            if dup.any():
                key = key[np.concatenate([[True], ~dup])]
        code = key % base
        key //= base
        i = key // n
        j = key - i * n
        shift = np.empty((len(key), d), dtype=np.int64)
        for k in range(d):
            shift[:, k] = (code // 3 ** (d - 1 - k)) % 3 - 1
        return i, j, shift
    shift = np.repeat(images, sizes, axis=0)[b]
    i, j = np.where(flip, j, i), np.where(flip, i, j)
    shift[flip] *= -1
    keys = np.concatenate([i[:, None], j[:, None], shift], axis=1)
    keys = np.unique(keys, axis=0)
    return keys[:, 0], keys[:, 1], keys[:, 2:]


def _to_cartesian(s, cell):
    """``s @ cell.T`` for a tall (N, d) ``s``, without BLAS.

    (Multithreaded BLAS is slow for this shape when the cores are busy; the caller
    needs no bitwise agreement with ``@``.)
    """
    out = s[:, :1] * cell[:, 0]
    for k in range(1, s.shape[1]):
        out += s[:, k:k + 1] * cell[:, k]
    return out


def candidate_pairs(packing: Packing, cutoff: float):
    """All pairs (i, j, shift) whose centroids are closer than ``cutoff`` (m).

    The pairs of an orthogonal periodic cell or a non-periodic box come in the order
    of SciPy's ``cKDTree.query_pairs`` (kept as it is: force sums over these pairs,
    as in the FIRE relaxation of :mod:`granmech.generation.compaction`, depend on it); those of a
    sheared cell are sorted by (i, j, shift).

    Raises
    ------
    CellTooSmallError
        If a periodic cell is too small for the cutoff (a particle would touch its
        own image or one neighbour through two images).
    """
    return _candidate_pairs(packing, cutoff, fast=False)


def _candidate_pairs(packing: Packing, cutoff: float, fast: bool):
    """:func:`candidate_pairs`; ``fast=True`` (for :func:`detect_contacts`) gives the
    same pairs in another order (sorted by (i, j, shift) for a periodic cell), from
    faster trees (and the ghost-image search for orthogonal cells too)."""
    d = packing.dim
    if packing.periodic:  # first: even a single particle may touch its own image
        heights = packing.face_heights()
        if np.any(heights <= 2.0 * cutoff):
            raise CellTooSmallError(float(heights.min()), cutoff)
    if packing.n_particles < 2:
        return (np.zeros(0, dtype=np.int64),) * 2 + (np.zeros((0, d), dtype=np.int64),)
    if not packing.periodic:
        tree = cKDTree(packing.positions, **(_TREE_OPTIONS if fast else {}))
        pairs = tree.query_pairs(cutoff, output_type="ndarray")
        return pairs[:, 0], pairs[:, 1], np.zeros((pairs.shape[0], d), dtype=np.int64)
    stored = packing.fractional_positions
    offset = np.floor(stored)
    frac = stored - offset
    cell = packing.cell
    if not fast and np.allclose(cell, np.diag(np.diag(cell)), rtol=0, atol=1e-14 * np.abs(cell).max()):
        # (the shifts are in cell coordinates: no sign flip for a negative diagonal)
        i, j, shift = _periodic_pairs_orthogonal(frac, np.abs(np.diag(cell)), cutoff)
    else:
        i, j, shift = _periodic_pairs_general(frac, cell, cutoff, exact_cartesian=not fast)
    # shifts found for the wrapped positions; correct them for the stored (possibly
    # unwrapped) positions: l = x_j + cell @ shift - x_i must hold for the stored x.
    if offset.any():
        offset = offset.astype(np.int64)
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
    i, j, shift = _candidate_pairs(packing, cutoff, fast=True)
    return _contacts_from_pairs(packing, i, j, shift, tolerance, keep_all=False, owned=True)


def _sorted_order(i, j, shift, n):
    """Indices that sort the pairs by (i, j, shift[:, 0], shift[:, 1], ...), or None
    when they are sorted already.

    The same permutation as ``np.lexsort`` of those keys: when the (i, j) are unique
    (always, for pairs in a cell that passes the size check) one int64 key
    ``i * n + j`` decides, and an already sorted input (the periodic candidates of
    :func:`detect_contacts`) costs one pass.
    """
    if len(i) < 2:
        return None
    if int(i.min()) >= 0 and int(j.min()) >= 0 and int(i.max()) < n and int(j.max()) < n:
        key = _pair_key(i, j, n)
        if key is not None:
            if bool(np.all(key[1:] > key[:-1])):
                return None
            order = np.argsort(key)
            key = key[order]
            if bool(np.all(key[1:] != key[:-1])):
                return order
    return np.lexsort(tuple(shift.T[::-1]) + (j, i))


def contacts_from_pairs(packing: Packing, i, j, shift, tolerance: float = DEFAULT_CONTACT_TOLERANCE,
                        keep_all: bool = False) -> ContactSet:
    """Build a sorted :class:`ContactSet` from candidate pairs, keeping touching ones.

    ``keep_all=True`` keeps every candidate (used for Verlet lists), sorted.
    """
    return _contacts_from_pairs(packing, i, j, shift, tolerance, keep_all, owned=False)


def _contacts_from_pairs(packing, i, j, shift, tolerance, keep_all, owned):
    """:func:`contacts_from_pairs`; ``owned``: i, j, shift may become the result's arrays.

    The geometry is that of :func:`contact_geometry`, bit for bit: the periodic term
    ``shift @ cell.T`` is added only to the rows with a nonzero shift (x + 0.0 == x),
    ``|l|`` is ``np.linalg.norm``'s sum of squares, and the normals and arms are
    computed for the kept pairs only.
    """
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    shift = np.asarray(shift, dtype=np.int64).reshape(len(i), packing.dim)
    pos, radii = packing.positions, packing.radii
    branch = pos[j] - pos[i]
    through = np.flatnonzero(shift.any(axis=1))
    if through.size:
        branch[through] += shift[through] @ packing.cell.T
    sq = branch[:, 0] * branch[:, 0]
    for k in range(1, branch.shape[1]):
        sq += branch[:, k] * branch[:, k]
    dist = np.sqrt(sq)
    ri, rj = radii[i], radii[j]
    overlap = ri + rj - dist
    touching = None if keep_all else overlap >= -tolerance * (ri + rj)
    if touching is None or touching.all():
        sel = _sorted_order(i, j, shift, packing.n_particles)
    else:
        sel = np.flatnonzero(touching)
        order = _sorted_order(i[sel], j[sel], shift[sel], packing.n_particles)
        if order is not None:
            sel = sel[order]
    if sel is None:  # every pair, in the given order
        if owned:
            i, j, shift = (np.ascontiguousarray(a) for a in (i, j, shift))
        else:
            i, j, shift = i.copy(), j.copy(), shift.copy()
    else:
        i, j, shift, branch = i[sel], j[sel], shift[sel], branch[sel]
        ri, rj, dist, overlap = ri[sel], rj[sel], dist[sel], overlap[sel]
    return ContactSet(i, j, shift, branch, branch / dist[:, None], overlap,
                      ri - 0.5 * overlap, rj - 0.5 * overlap, packing.n_particles)


def refresh_geometry(packing: Packing, contacts: ContactSet) -> ContactSet:
    """The same pairs with their geometry recomputed for the (moved) packing."""
    branch, normal, overlap, arm_i, arm_j = contact_geometry(
        packing.positions, packing.radii, packing.cell, contacts.i, contacts.j, contacts.shift)
    return ContactSet(contacts.i, contacts.j, contacts.shift, branch, normal, overlap, arm_i,
                      arm_j, packing.n_particles)
