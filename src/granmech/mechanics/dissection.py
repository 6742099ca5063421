"""Nested dissection and a multifrontal factorization of sparse symmetric matrices.

For the Newton systems of large 3D packings (:mod:`granmech.generation.compaction`): their
sparse factors fill in as ``n^(4/3)`` and need a nested-dissection order, and their
matrices are often indefinite (a Newton iterate off a stable equilibrium), which
CHOLMOD refuses.  The dissection cuts the periodic cell by planes
(:func:`nested_dissection`); the factorization (:class:`Multifrontal`) eliminates the
nodes of the tree with dense LAPACK/BLAS fronts, by Cholesky, or by LU where a front
is not positive definite.  Measured on the 2-core development machine, one BLAS
thread: an 8000-sphere system (23,691 unknowns) in 1.7 s, where SuperLU took 84 s.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.linalg import blas, lapack


def factorize_by_dissection(a: sp.csr_matrix, frac: np.ndarray, cell: np.ndarray, d: int,
                            leaf: int = 64) -> Multifrontal:
    """:class:`Multifrontal` factorization of a symmetric particle block ``a`` (``d``
    unknowns a particle, in particle order) in the order of :func:`nested_dissection`."""
    coo = a.tocoo()
    m = a.shape[0] // d
    graph = sp.csr_matrix((np.ones(coo.nnz), (coo.row // d, coo.col // d)), shape=(m, m))
    nodes, parent = nested_dissection(frac, np.linalg.norm(cell, axis=0), graph, leaf)
    order = np.concatenate(nodes) if nodes else np.zeros(0, dtype=np.int64)
    perm = (order[:, None] * d + np.arange(d)).ravel()
    return Multifrontal(a, perm, np.array([d * len(v) for v in nodes], dtype=np.int64), parent)


def nested_dissection(frac: np.ndarray, lengths: np.ndarray, graph: sp.csr_matrix, leaf: int):
    """Nested dissection of the contact graph of particles in a periodic cell, by planes.

    A part (at first the whole cell, periodic along every axis) is cut across the axis
    that gives the smallest separator area: a periodic axis by two planes, half a cell
    apart (a torus takes two cuts to fall apart; the halves are no longer periodic
    along it), any other at the median coordinate.  The separator is the particles on
    one side (the side with fewer) that touch the other; the two sides, less the
    separator, are cut in turn, down to ``leaf`` particles.  Eliminated leaves first
    and separators last, the factor of a 3D packing fills in as ``n^(4/3)``.

    Parameters
    ----------
    frac : ndarray, shape (m, d)
        Fractional coordinates (any real values: taken modulo 1).
    lengths : ndarray, shape (d,)
        Lengths of the lattice vectors (m), to weigh the axes.
    graph : scipy.sparse.csr_matrix, shape (m, m)
        Symmetric adjacency (the pattern of the matrix, by particle).
    leaf : int

    Returns
    -------
    nodes : list of ndarray of int
        The particles of each node (a separator or a leaf) in postorder: every node
        after its children.
    parent : ndarray of int, shape (len(nodes),)
        The parent node, -1 for the root.
    """
    m, d = frac.shape
    nodes: list[np.ndarray] = []
    parent: list[int] = []

    def cut(verts, coords, periodic):
        k = len(verts)
        kids = []
        sep = verts
        if k > leaf:
            span = np.where(periodic, 1.0, coords.max(axis=0) - coords.min(axis=0)) * lengths
            area = [(2.0 if periodic[a] else 1.0) * float(np.prod(np.delete(span, a))) for a in range(d)]
            axis = min(range(d), key=lambda a: (area[a], -span[a]))
            x = coords[:, axis]
            left = x < (0.5 if periodic[axis] else np.median(x))
            sub = graph[verts][:, verts].tocoo()
            across = left[sub.row] & ~left[sub.col]
            on_left, on_right = np.unique(sub.row[across]), np.unique(sub.col[across])
            in_sep = np.zeros(k, dtype=bool)
            in_sep[on_left if len(on_left) <= len(on_right) else on_right] = True
            sides = [side for side in (left & ~in_sep, ~left & ~in_sep) if side.any()]
            if all(side.sum() < k for side in sides):  # (else: no cut; a leaf)
                new = coords.copy()
                if periodic[axis]:
                    new[~left, axis] -= 0.5
                now = tuple(p and a != axis for a, p in enumerate(periodic))
                kids = [cut(verts[side], new[side], now) for side in sides]
                sep = verts[in_sep]
        nodes.append(sep)
        parent.append(-1)
        for kid in kids:
            parent[kid] = len(nodes) - 1
        return len(nodes) - 1

    if m:
        cut(np.arange(m), np.asarray(frac, dtype=float) % 1.0, (True,) * d)
    return nodes, np.array(parent, dtype=np.int64)


class SingularFront(ArithmeticError):
    """A front of :class:`Multifrontal` is exactly singular."""


@njit(cache=True)
def _extend_add(f11, n11, f21, n21, f22, n22, u, nu, p1, p2):  # pragma: no cover - compiled
    """Add the lower triangle of a child's update ``u`` (nu x nu) to its parent's front.

    Every array is the flat column-major storage of a matrix with the given number of
    rows (leading dimension).  The child's unknowns ``k < len(p1)`` are the parent's
    separator unknowns ``p1[k]``, the others its boundary unknowns ``p2[k - len(p1)]``
    (both increasing, so lower entries go to lower entries).
    """
    ns = p1.shape[0]
    for j in range(ns):
        col, pj = j * nu, p1[j]
        for i in range(j, ns):
            f11[pj * n11 + p1[i]] += u[col + i]
        for i in range(ns, nu):
            f21[pj * n21 + p2[i - ns]] += u[col + i]
    for j in range(ns, nu):
        col, pj = j * nu, p2[j - ns]
        for i in range(j, nu):
            f22[pj * n22 + p2[i - ns]] += u[col + i]


class Multifrontal:
    """Multifrontal factorization of a sparse symmetric matrix along a dissection tree,
    with dense LAPACK/BLAS kernels on the fronts; ``solve(b)``.

    Each node (a separator or a leaf, unknowns ``lo:hi`` of the elimination order)
    has a dense front over its own unknowns and its boundary: the later unknowns its
    own rows reach, or its children's boundaries reach.  Children's updates are added
    in, the node's unknowns are eliminated -- Cholesky ``F11 = L L^T``,
    ``V = F21 L^-T``, update ``F22 - V V^T`` (dpotrf, dtrsm, dsyrk; lower triangles
    only) -- and the update goes to the parent.  A front whose ``F11`` is not positive
    definite (an indefinite matrix: a Newton iterate off a stable equilibrium) is
    eliminated by LU with partial pivoting instead; by Sylvester's law of inertia the
    matrix is positive definite exactly when every front is.

    Parameters
    ----------
    matrix : sparse matrix, shape (n, n)
        Symmetric: its lower triangle in the new order is read.
    perm : ndarray of int, shape (n,)
        The elimination order: new unknown ``k`` is old unknown ``perm[k]``.
    sizes : ndarray of int
        Unknowns of each node, in postorder (``perm`` is their concatenation).
    parent : ndarray of int
        Parent node of each node, -1 for a root.

    Attributes
    ----------
    indefinite : int
        Fronts eliminated by LU.
    largest : int
        Largest front (unknowns).
    """

    def __init__(self, matrix, perm, sizes, parent):
        low = sp.tril(sp.csr_matrix(matrix)[perm][:, perm], format="csc")
        low.sort_indices()
        self.perm = perm
        self.n = len(perm)
        bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        children = [[] for _ in sizes]
        for kid, p in enumerate(parent):
            if p >= 0:
                children[p].append(kid)
        self.nodes = []
        self.indefinite = 0
        self.largest = 0
        pending = {}  # node -> (its boundary, its update: F-ordered, lower triangle)
        for k in range(len(sizes)):
            lo, hi = int(bounds[k]), int(bounds[k + 1])
            s = hi - lo
            start, stop = low.indptr[lo], low.indptr[hi]
            rows = low.indices[start:stop].astype(np.int64)
            vals = low.data[start:stop]
            cols = np.repeat(np.arange(s), np.diff(low.indptr[lo:hi + 1]))
            reach = [rows[rows >= hi]] + [pending[kid][0][pending[kid][0] >= hi] for kid in children[k]]
            bnd = np.unique(np.concatenate(reach))
            nb = len(bnd)
            self.largest = max(self.largest, s + nb)
            f11 = np.zeros((s, s), order="F")
            f21 = np.zeros((nb, s), order="F")
            f22 = np.zeros((nb, nb), order="F")
            own = rows < hi
            f11[rows[own] - lo, cols[own]] = vals[own]
            f21[np.searchsorted(bnd, rows[~own]), cols[~own]] = vals[~own]
            for kid in children[k]:
                kid_bnd, u = pending.pop(kid)
                if not len(kid_bnd):
                    continue
                ns = int(np.searchsorted(kid_bnd, hi))
                _extend_add(f11.ravel(order="F"), s, f21.ravel(order="F"), nb, f22.ravel(order="F"), nb,
                            u.ravel(order="F"), len(kid_bnd), kid_bnd[:ns] - lo,
                            np.searchsorted(bnd, kid_bnd[ns:]).astype(np.int64))
            node = None
            if s:
                chol, info = lapack.dpotrf(f11, lower=1, clean=1)
                if info == 0:
                    v = blas.dtrsm(1.0, chol, f21, side=1, lower=1, trans_a=1) if nb else f21
                    u = blas.dsyrk(-1.0, v, beta=1.0, c=f22, trans=0, lower=1, overwrite_c=1) if nb else f22
                    node = (True, lo, hi, bnd, chol, v, None)
            if node is None and s:
                self.indefinite += 1
                full = np.tril(f11) + np.tril(f11, -1).T
                lu, piv, info = lapack.dgetrf(full, overwrite_a=1)
                if info != 0:
                    raise SingularFront(f"singular front ({s} unknowns)")
                g = lapack.dgetrs(lu, piv, np.asfortranarray(f21.T))[0] if nb else f21.T
                u = np.asfortranarray(f22 - f21 @ g) if nb else f22
                node = (False, lo, hi, bnd, (lu, piv), f21, g)
            if node is None:  # an empty separator: the update passes through
                node, u = (True, lo, hi, bnd, None, None, None), f22
            self.nodes.append(node)
            if parent[k] >= 0:
                pending[k] = (bnd, u)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``x`` with ``matrix @ x = b``; ``b`` of shape (n,) or (n, k)."""
        b = np.asarray(b, dtype=np.float64)
        y = np.array(b[self.perm][:, None] if b.ndim == 1 else b[self.perm], order="F")
        for chol, lo, hi, bnd, factor, off, _ in self.nodes:  # forward: L z = b
            if hi == lo:
                continue
            if chol:
                z = blas.dtrsm(1.0, factor, y[lo:hi], lower=1)
            else:
                z = lapack.dgetrs(factor[0], factor[1], y[lo:hi])[0]
            y[lo:hi] = z
            if len(bnd):
                y[bnd] -= off @ z
        for chol, lo, hi, bnd, factor, off, g in reversed(self.nodes):  # backward
            if hi == lo:
                continue
            if chol:
                t = y[lo:hi] - off.T @ y[bnd] if len(bnd) else y[lo:hi]
                y[lo:hi] = blas.dtrsm(1.0, factor, t, lower=1, trans_a=1)
            elif len(bnd):
                y[lo:hi] -= g @ y[bnd]
        x = np.empty_like(y)
        x[self.perm] = y
        return x.reshape(b.shape)
