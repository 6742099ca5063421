"""Stress, stiffness tensor and global stiffness assembly, shared by both methods.

* :func:`stress` -- Eq. 13, sigma_ij = (1/V) sum_c l_i f_j (each contact once).
* :func:`stiffness_tensor` -- Eq. 8, C_ijkl = (1/V) sum_c l_i K_jl l_k.
* :func:`assemble` -- the global tangent ``B^T K B`` over particle and macroscopic
  dofs; its macroscopic block is ``V T:C:T`` computed by the same Eq. 8 kernel.
* :func:`free_block` -- the free-dof block of the (stabilised) particle stiffness.
* :func:`diagonal_blocks`, :func:`matrix_blocks` -- particle (pair) blocks of an
  assembled matrix, read off its CSR arrays.
* :func:`internal_forces` -- ``B^T f``: minus the net force and moment that the
  contacts exert on every particle (Eqs. 32-33), and ``V sigma : T`` for the cell.

The paper's double sums over n and m with a factor 1/2 count every contact twice; the
kernels here sum over each contact once, which is the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..contacts import ContactSet
from .kinematics import macro_basis, macro_operator, particle_operators, rotation_dofs

#: Contacts per block in :func:`stiffness_tensor` (a block's l (x) l stays in L2 cache).
_CHUNK = 16384


def stress(branch: np.ndarray, forces: np.ndarray, volume: float) -> np.ndarray:
    """Average stress of Eq. 13 (Pa; compression positive).

    Parameters
    ----------
    branch : ndarray, shape (C, d)
        Branch vectors l (m).
    forces : ndarray, shape (C, d)
        Contact forces on j by i (N, or N/m in 2D).
    volume : float
        V (m^3, or m^2 in 2D).

    Returns
    -------
    ndarray, shape (d, d)
        sigma_ij = (1/V) sum_c l_i f_j; symmetric when the particles are in moment
        equilibrium.
    """
    return branch.T @ forces / volume


def stiffness_tensor(branch: np.ndarray, contact_stiffness: np.ndarray, volume: float) -> np.ndarray:
    """Uniform-strain stiffness tensor of Eq. 8 (Pa).

    Parameters
    ----------
    branch : ndarray, shape (C, d)
        Branch vectors l (m).
    contact_stiffness : ndarray, shape (C, d, d)
        Tangent contact stiffnesses K_jl (Eq. 4; N/m, or Pa in 2D).
    volume : float

    Returns
    -------
    ndarray, shape (d, d, d, d)
        C_ijkl = (1/V) sum_c l_i K_jl l_k, so that d sigma_ij = C_ijkl d eps_kl.
    """
    c, d = branch.shape
    # sum_c (l_i l_k) K_jl as one (d*d, C) @ (C, d*d) product per chunk of contacts:
    # the chunk's l (x) l stays in cache and K is used in place
    k_flat = contact_stiffness.reshape(c, d * d)
    acc = np.zeros((d * d, d * d))  # (ik, jl)
    for start in range(0, c, _CHUNK):
        l = branch[start:start + _CHUNK]
        ll = (l[:, :, None] * l[:, None, :]).reshape(len(l), d * d)
        acc += ll.T @ k_flat[start:start + _CHUNK]
    return acc.reshape(d, d, d, d).transpose(0, 2, 1, 3) / volume


def macro_stiffness(tensor: np.ndarray, volume: float) -> np.ndarray:
    """V T_m : C : T_p, the macroscopic block of the assembled stiffness (d*d, d*d)."""
    basis, _, _ = macro_basis(tensor.shape[0])
    return volume * np.einsum("mij,ijkl,pkl->mp", basis, tensor, basis)


def particle_loads(contacts: ContactSet, forces: np.ndarray, moments: np.ndarray | None = None):
    """Net contact force and moment on every particle (Eqs. 32-33 right-hand sides).

    Parameters
    ----------
    contacts : ContactSet
    forces : ndarray, shape (C, d)
        Contact forces on j by i.
    moments : ndarray, shape (C, rot), optional
        Contact couples on j by i (rotational springs).

    Returns
    -------
    force : ndarray, shape (N, d)
    moment : ndarray, shape (N, rot)
        About each centroid (N m, or N m/m in 2D; 2D moments are about z).
    """
    n, d = contacts.n_particles, contacts.dim
    force = np.zeros((n, d))
    for a in range(d):
        force[:, a] = (np.bincount(contacts.j, forces[:, a], minlength=n)
                       - np.bincount(contacts.i, forces[:, a], minlength=n))
    ri, rj = contacts.contact_vector_i, contacts.contact_vector_j
    mi, mj = _cross(ri, -forces), _cross(rj, forces)
    if moments is not None:
        mi, mj = mi - moments, mj + moments
    rot = rotation_dofs(d)
    moment = np.zeros((n, rot))
    for a in range(rot):
        moment[:, a] = (np.bincount(contacts.i, mi[:, a], minlength=n)
                        + np.bincount(contacts.j, mj[:, a], minlength=n))
    return force, moment


def particle_stress(contacts: ContactSet, forces: np.ndarray, particle_volumes: np.ndarray,
                    void_ratio: float) -> np.ndarray:
    """Stress of every particle, Eq. 20 (Pa, compression positive).

    ``sigma^n = -1/(V_s (1+e)) sum_c r^c (x) f^c`` with ``f^c`` the force *on* particle
    n at contact c and ``r^c`` the vector from its centroid to the contact; the minus
    sign makes it compression positive, like Eq. 13.  Because
    ``r_j - r_i = -l``, the volume-weighted mean of the particle stresses is exactly
    the stress of Eq. 13 (Eq. 21).

    Returns
    -------
    ndarray, shape (N, d, d)
    """
    n, d = contacts.n_particles, contacts.dim
    ri, rj = contacts.contact_vector_i, contacts.contact_vector_j
    ti = -(ri[:, :, None] * (-forces)[:, None, :]).reshape(-1, d * d)
    tj = -(rj[:, :, None] * forces[:, None, :]).reshape(-1, d * d)
    out = np.zeros((n, d * d))
    for a in range(d * d):
        out[:, a] = (np.bincount(contacts.i, ti[:, a], minlength=n)
                     + np.bincount(contacts.j, tj[:, a], minlength=n))
    return out.reshape(n, d, d) / (particle_volumes * (1.0 + void_ratio))[:, None, None]


def _cross(r: np.ndarray, f: np.ndarray) -> np.ndarray:
    if r.shape[1] == 2:
        return (r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0])[:, None]
    return np.cross(r, f)


@dataclass(frozen=True)
class Assembly:
    """Global tangent stiffness of a contact network, split by dof kind.

    Attributes
    ----------
    particle : scipy.sparse.csr_matrix, shape (N*(d+rot), N*(d+rot))
        K_qq; particle p owns dofs ``p*(d+rot) + [u..., w...]``.
    coupling : ndarray, shape (N*(d+rot), d*d)
        K_qe.
    coupling_t : ndarray, shape (N*(d+rot), d*d)
        K_eq^T (equal to ``coupling`` when the contact stiffnesses are symmetric).
    macro : ndarray, shape (d*d, d*d)
        K_ee = V T:C:T.
    tensor : ndarray, shape (d, d, d, d)
        C of Eq. 8 (Pa).
    """

    particle: sp.csr_matrix
    coupling: np.ndarray
    macro: np.ndarray
    tensor: np.ndarray
    coupling_t: np.ndarray | None = None

    @property
    def symmetric(self) -> bool:
        return self.coupling_t is None

    @property
    def coupling_eq_t(self) -> np.ndarray:
        """K_eq^T in every case: ``coupling_t``, or ``coupling`` for a symmetric tangent."""
        return self.coupling if self.coupling_t is None else self.coupling_t

    @property
    def dofs_per_particle(self) -> int:
        d = self.tensor.shape[0]
        return d + (1 if d == 2 else 3)

    @property
    def n_particles(self) -> int:
        return self.particle.shape[0] // self.dofs_per_particle


def assemble(contacts: ContactSet, contact_stiffness: np.ndarray, volume: float,
             rotational_stiffness: np.ndarray | None = None, particles: bool = True) -> Assembly:
    """Assemble ``B^T K B`` (Eqs. 32-33 linearised) straight into CSR.

    Every contact adds the four nd x nd blocks (i,i), (i,j), (j,i), (j,j) of its
    local ``B_c^T K_c B_c``; the block pattern is found once (:func:`_block_pattern`)
    and the local blocks are summed into the CSR data in chunks of contacts
    (:func:`block_matrix`), so no COO triplets (36 entries and two int64 indices per
    2D contact) and no CSR with duplicates are ever held: the transient memory is
    about that of the result.  The pattern is the full blocks of every carrying
    contact (explicit zeros included), with sorted column indices.

    Parameters
    ----------
    contacts : ContactSet
    contact_stiffness : ndarray, shape (C, d, d)
    volume : float
    rotational_stiffness : ndarray, shape (C, rot, rot), optional
        G_ij of Eq. 6 acting on the relative rotation w_i - w_j (Eq. 2).
    particles : bool
        False where no particle dof is free (uniform strain, every particle on the
        affine field): K_qq and K_qe are then left empty (no entry, all zero) and only
        the macroscopic blocks are assembled -- on a million particles K_qq alone would
        take gigabytes.
    """
    n, d = contacts.n_particles, contacts.dim
    rot = rotation_dofs(d)
    nd = d + rot
    carries = contact_stiffness.reshape(len(contact_stiffness), -1).any(axis=1)
    if rotational_stiffness is not None:
        carries |= rotational_stiffness.reshape(len(rotational_stiffness), -1).any(axis=1)
    if not carries.all():  # lost contacts add nothing (and no fill to the factorization)
        contacts, contact_stiffness = contacts.subset(carries), contact_stiffness[carries]
        if rotational_stiffness is not None:
            rotational_stiffness = rotational_stiffness[carries]
    tensor = stiffness_tensor(contacts.branch, contact_stiffness, volume)
    symmetric = np.array_equal(contact_stiffness, contact_stiffness.transpose(0, 2, 1))
    if not particles:
        size, m = n * nd, macro_basis(d)[0].shape[0]
        empty = np.broadcast_to(np.zeros(1), (size, m))
        return Assembly(sp.csr_matrix((size, size)), empty, macro_stiffness(tensor, volume), tensor,
                        None if symmetric else empty)
    b_i, b_j = particle_operators(contacts.contact_vector_i, contacts.contact_vector_j)
    kqq = block_matrix(contacts.i, contacts.j, n, nd, lambda part: _local_blocks(
        b_i[part], b_j[part], contact_stiffness[part],
        None if rotational_stiffness is None else rotational_stiffness[part], d))
    be = macro_operator(contacts.branch)  # (C, d, m)
    kqe = _coupling(contacts.i, contacts.j, b_i, b_j, contact_stiffness, be, n)
    keq_t = None if symmetric else _coupling(contacts.i, contacts.j, b_i, b_j,
                                             contact_stiffness.transpose(0, 2, 1), be, n)
    return Assembly(kqq, kqe, macro_stiffness(tensor, volume), tensor, keq_t)


#: Contacts per chunk in :func:`block_matrix` (a chunk's local blocks and their CSR
#: positions, 2 x 36 x 8 bytes per 2D contact, stay a few tens of MB).
_ASSEMBLY_CHUNK = 1 << 16

#: The four blocks of a contact, as (side of the row, side of the column): 0 = i, 1 = j.
_BLOCK_SIDES = ((0, 0), (0, 1), (1, 0), (1, 1))


def _block_pattern(i: np.ndarray, j: np.ndarray, n: int):
    """Block-CSR pattern of the particle stiffness: each contact's four blocks.

    Parameters
    ----------
    i, j : ndarray of int, shape (C,)
        The particles of each contact.
    n : int
        Number of particles.

    Returns
    -------
    block_ptr : ndarray of int64, shape (n + 1,)
        The blocks of block row p are ``block_ptr[p]:block_ptr[p + 1]``.
    block_col : ndarray of int64, shape (B,)
        Block column of every block, increasing within a block row.
    slot : ndarray of int64, shape (4, C)
        Index (into the B blocks) of the (i,i), (i,j), (j,i), (j,j) block of every
        contact, in the order of :data:`_BLOCK_SIDES`.
    """
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    ends = (i, j)
    keys = np.concatenate([ends[r] * n + ends[c] for r, c in _BLOCK_SIDES])
    unique, slot = np.unique(keys, return_inverse=True)
    del keys
    rows = unique // n
    block_ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=block_ptr[1:])
    return block_ptr, unique - rows * n, slot.reshape(4, len(i))


def _block_offsets(block_ptr: np.ndarray, nd: int):
    """Where each block's entries lie in the CSR arrays of :func:`_csr_pattern`.

    Entry (a, b) of block k lies at ``base[k] + a * stride[k] + b``.

    Returns
    -------
    base, stride : ndarray of int64, shape (B,)
    """
    counts = np.diff(block_ptr)
    rows = np.repeat(np.arange(len(counts)), counts)
    first = block_ptr[:-1][rows]
    base = nd * nd * first + nd * (np.arange(len(rows)) - first)
    return base, nd * counts[rows]


def _csr_pattern(block_ptr: np.ndarray, block_col: np.ndarray, nd: int, base: np.ndarray,
                 stride: np.ndarray) -> sp.csr_matrix:
    """The scalar CSR matrix (data zero) of a block pattern of nd x nd blocks.

    Row ``p*nd + a`` holds, block by block in column order, row a of each block of
    block row p, so its column indices are sorted and unique (canonical CSR).
    ``base, stride``: the blocks' offsets (:func:`_block_offsets`).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (N*nd, N*nd)
        int32 indices where they fit.
    """
    n = len(block_ptr) - 1
    nnz = nd * nd * int(block_ptr[-1])
    index = np.int32 if max(nnz, n * nd) < np.iinfo(np.int32).max else np.int64
    counts = np.diff(block_ptr)
    indptr = np.empty(n * nd + 1, dtype=index)
    indptr[:-1] = (nd * nd * block_ptr[:-1, None] + nd * counts[:, None] * np.arange(nd)).ravel()
    indptr[-1] = nnz
    indices = np.empty(nnz, dtype=index)
    a_off, b_off = np.arange(nd)[None, :, None], np.arange(nd)[None, None, :]
    for start in range(0, len(base), _ASSEMBLY_CHUNK):  # entry (a, b) of block k
        part = slice(start, start + _ASSEMBLY_CHUNK)
        indices[base[part, None, None] + a_off * stride[part, None, None] + b_off] = \
            nd * block_col[part, None, None] + b_off
    out = sp.csr_matrix((np.zeros(nnz), indices, indptr), shape=(n * nd, n * nd), copy=False)
    out.has_sorted_indices = True
    out.has_canonical_format = True
    return out


def block_matrix(i: np.ndarray, j: np.ndarray, n: int, nd: int, local_of) -> sp.csr_matrix:
    """Sum of per-contact local matrices over the dofs of the two particles, as CSR.

    The one scatter of the particle stiffness (:func:`assemble`) and of the geometric
    stiffness (:mod:`~granmech.mechanics.geometric`): the block pattern is found once
    (:func:`_block_pattern`), and the local matrices, computed by ``local_of`` a chunk
    of contacts at a time, are summed into the CSR data in place.

    Parameters
    ----------
    i, j : ndarray of int, shape (C,)
        The particles of each contact.
    n : int
        Number of particles.
    nd : int
        Dofs per particle.
    local_of : callable
        ``local_of(part)`` for a slice of the contacts returns their local matrices,
        shape (c, 2 nd, 2 nd) over the dofs ``[particle i, particle j]``.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n*nd, n*nd)
        Canonical (sorted, unique column indices); every block of every contact is in
        the pattern, explicit zeros included.
    """
    block_ptr, block_col, slot = _block_pattern(i, j, n)
    base, stride = _block_offsets(block_ptr, nd)
    out = _csr_pattern(block_ptr, block_col, nd, base, stride)
    a_off = np.arange(nd)[None, None, :, None]
    b_off = np.arange(nd)[None, None, None, :]
    for start in range(0, slot.shape[1], _ASSEMBLY_CHUNK):
        part = slice(start, start + _ASSEMBLY_CHUNK)
        local = local_of(part)
        # (c, 2nd, 2nd) -> the four blocks (c, 4, nd, nd) in the order of _BLOCK_SIDES
        blocks = local.reshape(-1, 2, nd, 2, nd).transpose(0, 1, 3, 2, 4).reshape(-1, 4, nd, nd)
        k = slot[:, part].T  # (c, 4)
        dest = base[k][:, :, None, None] + a_off * stride[k][:, :, None, None] + b_off
        np.add.at(out.data, dest.ravel(), blocks.ravel())
    return out


def end_rows(i: np.ndarray, j: np.ndarray, n: int, nd: int, local_of) -> np.ndarray:
    """Sum of per-contact local rows over the dofs of the two particles.

    The scatter of the particle-cell coupling blocks (:func:`assemble` and the
    geometric stiffness), a chunk of contacts at a time.

    Parameters
    ----------
    i, j : ndarray of int, shape (C,)
    n, nd : int
        Particles, dofs per particle.
    local_of : callable
        ``local_of(part)`` for a slice of the contacts returns shape (c, 2 nd, m):
        rows over the dofs ``[particle i, particle j]``.

    Returns
    -------
    ndarray, shape (n*nd, m)
    """
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    out = None
    for start in range(0, len(i), _ASSEMBLY_CHUNK):
        part = slice(start, start + _ASSEMBLY_CHUNK)
        local = local_of(part)
        m = local.shape[2]
        if out is None:
            out = np.zeros(n * nd * m)
        flat = np.arange(nd * m)
        for ends, rows in ((i, local[:, :nd]), (j, local[:, nd:])):
            np.add.at(out, (ends[part, None] * (nd * m) + flat).ravel(), rows.ravel())
    if out is None:
        return np.zeros((n * nd, 0))
    return out.reshape(n * nd, -1)


def _local_blocks(b_i: np.ndarray, b_j: np.ndarray, kmat: np.ndarray, gmat: np.ndarray | None,
                  d: int) -> np.ndarray:
    """Local stiffness ``B_c^T K_c B_c`` (+ the rotational springs) of each contact.

    Parameters
    ----------
    b_i, b_j : ndarray, shape (C, d, nd)
    kmat : ndarray, shape (C, d, d)
    gmat : ndarray, shape (C, rot, rot) or None
        Acting on the relative rotation w_i - w_j.
    d : int

    Returns
    -------
    ndarray, shape (C, 2 nd, 2 nd)
        Over the dofs [u_i, w_i, u_j, w_j] (N/m, N, N m per unit thickness in 2D).
    """
    nd = b_i.shape[2]
    b = np.concatenate([b_i, b_j], axis=2)  # (C, d, 2nd)
    local = np.matmul(b.transpose(0, 2, 1), np.matmul(kmat, b))
    if gmat is not None:
        rot = nd - d
        sel = np.zeros((2 * nd, rot))
        sel[d:nd] = np.eye(rot)
        sel[nd + d:] = -np.eye(rot)
        local += np.einsum("ar,crs,bs->cab", sel, gmat, sel)
    return local


def _coupling(i: np.ndarray, j: np.ndarray, b_i: np.ndarray, b_j: np.ndarray, kmat: np.ndarray,
              be: np.ndarray, n: int) -> np.ndarray:
    """K_qe = sum_c B_c^T K_c B_e,c summed onto the particles' dofs.

    Parameters
    ----------
    i, j : ndarray of int, shape (C,)
    b_i, b_j : ndarray, shape (C, d, nd)
    kmat : ndarray, shape (C, d, d)
    be : ndarray, shape (C, d, m)
        :func:`~granmech.mechanics.kinematics.macro_operator`.
    n : int

    Returns
    -------
    ndarray, shape (N*nd, m)
    """
    nd, m = b_i.shape[2], be.shape[2]
    if len(i) == 0:
        return np.zeros((n * nd, m))

    def local_of(part):
        kbe = np.matmul(kmat[part], be[part])  # (c, d, m)
        return np.concatenate([np.matmul(b_i[part].transpose(0, 2, 1), kbe),
                               np.matmul(b_j[part].transpose(0, 2, 1), kbe)], axis=1)

    return end_rows(i, j, n, nd, local_of)


def free_block(matrix: sp.csr_matrix, free: np.ndarray, add: sp.spmatrix | None = None) -> sp.csr_matrix:
    """``(matrix + add)[free][:, free]`` without the full-size copies on the way.

    The sum of two CSR matrices and a row selection each copy the whole matrix before
    the column selection copies it again; here one mask over the entries (row and
    column free, value not zero) selects the result straight from ``matrix``: the
    temporaries are a few bytes an entry.  As in SciPy's sum, explicit zeros are
    dropped.  ``add`` is summed at the size of its own free block (the particle
    stabiliser: empty, or a few particles' blocks).

    Parameters
    ----------
    matrix : scipy.sparse.csr_matrix, shape (M, M)
    free : ndarray of int, shape (F,)
        Increasing dof indices.
    add : sparse matrix, shape (M, M), optional

    Returns
    -------
    scipy.sparse.csr_matrix, shape (F, F)
        Canonical (sorted indices, no duplicates).
    """
    matrix = sp.csr_matrix(matrix)
    if not matrix.has_canonical_format:  # as the sum would: duplicates summed, indices sorted
        matrix = matrix.copy()
        matrix.sum_duplicates()
    m = matrix.shape[0]
    index = matrix.indices.dtype
    renumber = np.full(m, -1, dtype=index)
    renumber[free] = np.arange(len(free), dtype=index)
    lengths = np.diff(matrix.indptr)
    keep = renumber[matrix.indices] >= 0
    keep &= matrix.data != 0
    keep &= np.repeat(renumber >= 0, lengths)
    # kept entries of every row (reduceat over the non-empty rows: each segment then
    # ends where the row does)
    counts = np.zeros(m, dtype=np.int64)
    filled = np.flatnonzero(lengths)
    if len(filled):
        counts[filled] = np.add.reduceat(keep, matrix.indptr[filled], dtype=np.int64)
    indptr = np.zeros(len(free) + 1, dtype=index)
    np.cumsum(counts[free], out=indptr[1:])
    indices = renumber[matrix.indices[keep]]
    data = matrix.data[keep]
    del keep
    block = sp.csr_matrix((data, indices, indptr), shape=(len(free), len(free)), copy=False)
    block.has_sorted_indices = True
    block.has_canonical_format = True
    if add is not None and add.nnz:
        block = block + free_block(add, free)
    return block


def internal_forces(contacts: ContactSet, forces: np.ndarray, volume: float,
                    moments: np.ndarray | None = None):
    """Generalised internal forces ``B^T f`` (the gradient of the contact work).

    Returns
    -------
    particle : ndarray, shape (N*(d+rot),)
        Per particle [-(net contact force), -(net contact moment)].
    macro : ndarray, shape (d*d,)
        V sigma : T_m (Eq. 13 stress).
    """
    force, moment = particle_loads(contacts, forces, moments)
    particle = -np.concatenate([force, moment], axis=1).ravel()
    basis, _, _ = macro_basis(contacts.dim)
    sig = stress(contacts.branch, forces, volume)
    return particle, volume * np.tensordot(basis, sig, axes=([1, 2], [0, 1]))


# --------------------------------------------------------------------------- reading blocks
#: CSR entries handled at a time by :func:`matrix_blocks` (bounds its temporaries).
_BLOCK_CHUNK = 1 << 22


def _canonical(matrix: sp.spmatrix) -> sp.csr_matrix:
    csr = sp.csr_matrix(matrix)
    if not csr.has_canonical_format:
        csr = csr.copy()
        csr.sum_duplicates()
    return csr


def _row_chunks(csr: sp.csr_matrix):
    """(first row, last row, entry slice) over row ranges of about :data:`_BLOCK_CHUNK` entries."""
    rows = csr.shape[0]
    per_row = max(1.0, csr.nnz / max(1, rows))
    step = max(1, int(_BLOCK_CHUNK // per_row))
    for first in range(0, rows, step):
        last = min(rows, first + step)
        yield first, last, slice(int(csr.indptr[first]), int(csr.indptr[last]))


def matrix_blocks(matrix: sp.spmatrix, nd: int, block_rows: np.ndarray, block_cols: np.ndarray) -> np.ndarray:
    """The nd x nd blocks ``matrix[p*nd:(p+1)*nd, q*nd:(q+1)*nd]`` at given block positions.

    Parameters
    ----------
    matrix : scipy.sparse matrix, shape (n*nd, n*nd)
        Canonical CSR (as :func:`assemble` returns) or any
        sparse matrix (converted, duplicates summed).
    nd : int
        Dofs per particle.
    block_rows, block_cols : ndarray of int, shape (K,)
        Block positions (p, q), each at most once (the diagonal ones all at once:
        :func:`diagonal_blocks`).

    Returns
    -------
    ndarray, shape (K, nd, nd)
        Zero where the pattern has no entry.
    """
    csr = _canonical(matrix)
    n = csr.shape[0] // nd
    keys = np.asarray(block_rows, dtype=np.int64) * n + np.asarray(block_cols, dtype=np.int64)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    out = np.zeros(len(keys) * nd * nd)
    if len(keys) == 0 or csr.nnz == 0:
        return out.reshape(-1, nd, nd)
    lo_key, hi_key = sorted_keys[0], sorted_keys[-1]
    upper = bool(np.all(np.asarray(block_rows) < np.asarray(block_cols)))  # (pairs: half the entries)
    for first, last, entries in _row_chunks(csr):
        row = np.repeat(np.arange(first, last, dtype=np.int64), np.diff(csr.indptr[first:last + 1]))
        col = csr.indices[entries].astype(np.int64)
        key = (row // nd) * n + col // nd
        near = (key >= lo_key) & (key <= hi_key)
        if upper:
            near &= row // nd < col // nd
        key, row, col = key[near], row[near], col[near]
        at = np.searchsorted(sorted_keys, key)
        at[at == len(sorted_keys)] = 0
        hit = sorted_keys[at] == key
        k = order[at[hit]]
        out[k * nd * nd + (row[hit] % nd) * nd + col[hit] % nd] = csr.data[entries][near][hit]
    return out.reshape(-1, nd, nd)


def diagonal_blocks(matrix: sp.spmatrix, nd: int) -> np.ndarray:
    """The nd x nd diagonal blocks of every particle, shape (n, nd, nd), in one pass."""
    csr = _canonical(matrix)
    n = csr.shape[0] // nd
    out = np.zeros(n * nd * nd)
    for first, last, entries in _row_chunks(csr):
        row = np.repeat(np.arange(first, last, dtype=np.int64), np.diff(csr.indptr[first:last + 1]))
        col = csr.indices[entries].astype(np.int64)
        on = row // nd == col // nd
        out[(row[on] // nd) * nd * nd + (row[on] % nd) * nd + col[on] % nd] = csr.data[entries][on]
    return out.reshape(n, nd, nd)
