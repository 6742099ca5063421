"""Stress, stiffness tensor and global stiffness assembly, shared by both methods.

* :func:`stress` -- Eq. 13, sigma_ij = (1/V) sum_c l_i f_j (each contact once).
* :func:`stiffness_tensor` -- Eq. 8, C_ijkl = (1/V) sum_c l_i K_jl l_k.
* :func:`assemble` -- the global tangent ``B^T K B`` over particle and macroscopic
  dofs; its macroscopic block is ``V T:C:T`` computed by the same Eq. 8 kernel.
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
    def dofs_per_particle(self) -> int:
        d = self.tensor.shape[0]
        return d + (1 if d == 2 else 3)

    @property
    def n_particles(self) -> int:
        return self.particle.shape[0] // self.dofs_per_particle


def assemble(contacts: ContactSet, contact_stiffness: np.ndarray, volume: float,
             rotational_stiffness: np.ndarray | None = None) -> Assembly:
    """Assemble ``B^T K B`` (Eqs. 32-33 linearised) as COO triplets -> CSR once.

    Parameters
    ----------
    contacts : ContactSet
    contact_stiffness : ndarray, shape (C, d, d)
    volume : float
    rotational_stiffness : ndarray, shape (C, rot, rot), optional
        G_ij of Eq. 6 acting on the relative rotation w_i - w_j (Eq. 2).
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
    b_i, b_j = particle_operators(contacts.contact_vector_i, contacts.contact_vector_j)
    b = np.concatenate([b_i, b_j], axis=2)  # (C, d, 2nd)
    kb = np.einsum("cde,ceb->cdb", contact_stiffness, b)
    local = np.einsum("cda,cdb->cab", b, kb)  # (C, 2nd, 2nd)
    if rotational_stiffness is not None:
        sel = np.zeros((2 * nd, rot))
        sel[d:nd] = np.eye(rot)
        sel[nd + d:] = -np.eye(rot)
        local = local + np.einsum("ar,crs,bs->cab", sel, rotational_stiffness, sel)
    idx = np.concatenate([contacts.i[:, None] * nd + np.arange(nd),
                          contacts.j[:, None] * nd + np.arange(nd)], axis=1)
    rows = np.broadcast_to(idx[:, :, None], local.shape).ravel()
    cols = np.broadcast_to(idx[:, None, :], local.shape).ravel()
    kqq = sp.coo_matrix((local.ravel(), (rows, cols)), shape=(n * nd, n * nd)).tocsr()
    be = macro_operator(contacts.branch)  # (C, d, m)
    flat_idx = idx.ravel()
    m = be.shape[2]

    def coupling(kmat):
        local_qe = np.einsum("cda,cdm->cam", b, np.einsum("cde,cem->cdm", kmat, be))  # (C, 2nd, m)
        out = np.zeros((n * nd, m))
        for col in range(m):
            out[:, col] = np.bincount(flat_idx, local_qe[:, :, col].ravel(), minlength=n * nd)
        return out

    kqe = coupling(contact_stiffness)
    symmetric = np.array_equal(contact_stiffness, contact_stiffness.transpose(0, 2, 1))
    keq_t = None if symmetric else coupling(contact_stiffness.transpose(0, 2, 1))
    tensor = stiffness_tensor(contacts.branch, contact_stiffness, volume)
    return Assembly(kqq, kqe, macro_stiffness(tensor, volume), tensor, keq_t)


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
