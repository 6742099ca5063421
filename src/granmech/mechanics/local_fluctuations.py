"""Local fluctuation estimates: one particle, or one contacting pair, relaxes at a time.

Between the uniform strain model (no fluctuation) and the simulation (every particle
relaxed) lie estimates in which a small group of particles relaxes while the rest of
the packing follows the uniform strain.  Both are built on the shared assembly
(:func:`~granmech.mechanics.assembly.assemble`): the global tangent

    [ K_qq  K_qe ]      q: particle translations and rotations (fluctuations),
    [ K_eq  K_ee ]      e: the d*d macroscopic strain components (Eq. 9),

is assembled once, and the local problems are its diagonal (particle) and 2 x 2 block
(pair) sub-blocks, read off the CSR matrix (:func:`diagonal_blocks`, :func:`matrix_blocks`):

* ``particle`` -- every particle p relaxes with its neighbours affine:
  ``K_pp x_p = -K_pe e``, one nd x nd solve per particle.
* ``pair`` -- every contacting pair (a, b) relaxes with the rest affine (in the spirit of
  Jenkins, Johnson, La Ragione & Makse, J. Mech. Phys. Solids 53 (2005) 197-225), one
  2nd x 2nd solve per pair; a particle's fluctuation is the mean of its part of the
  solutions of the pairs it belongs to.

The local solutions, linear in e, form one fluctuation field per strain component, the
columns of Phi (nq x d*d).  The estimate is the Rayleigh-Ritz minimum of the energy over
the fluctuations ``q = Phi a`` (:func:`ritz_macro_stiffness`):

    V C_est = K_ee - (Phi^T K_qe)^T (Phi^T K_qq Phi)^+ (Phi^T K_qe),

then the mean rotation is condensed out by moment balance as for the uniform strain
model (:func:`~granmech.mechanics.moduli.condense`).  It is an energy minimum over a
subspace of fluctuations that contains zero, so for a symmetric positive semi-definite
tangent ``C_sim <= C_est <= C_us`` in the energy sense, whatever the local solutions
are: their accuracy decides how good the estimate is, never whether it is a bound.
See ``docs/hypotheses.md`` for the derivations and the choices.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..contacts import ContactSet
from ..errors import GranmechError, require
from ..laws.base import ContactState, contact_stiffness_matrices
from ..packing import Packing
from .assembly import Assembly, assemble, diagonal_blocks, matrix_blocks
from .kinematics import macro_basis, voigt_pairs
from .moduli import ModuliResult, condense, engineering_moduli

#: Shift of the Jacobi-scaled local matrices (unit diagonal) before the stacked solves:
#: removes the exact zero modes of a block (a rattler's rotation, the spin of a sphere
#: about the axis through its two contact points, the rigid translation of a pair that
#: is the whole packing); the loads have no component along them, so their amplitude is
#: zero, as with a pseudo-inverse, at a quarter of the cost of a stacked eigh.
LOCAL_SHIFT = 1e-12

#: Relative eigenvalue cut of the Ritz Gram matrix (Jacobi-scaled): directions of the
#: subspace below it are dropped, which keeps the estimate a minimum over a subspace.
RITZ_RCOND = 1e-12


# --------------------------------------------------------------------------- kernels
def local_solve(blocks: np.ndarray, loads: np.ndarray, shift: float = LOCAL_SHIFT) -> np.ndarray:
    """Stacked solves ``blocks[k] x[k] = loads[k]`` of symmetric positive semi-definite blocks.

    Each block is Jacobi-scaled to a unit diagonal and shifted by ``shift`` (rows with a
    zero diagonal -- dofs no contact holds -- give zero), then solved by one stacked LU
    (:func:`numpy.linalg.solve`).  Where the loads lie in the range of a block (they
    do for the local problems here) the result is its pseudo-inverse solution up to
    ``shift`` relative to the block's smallest non-zero scaled eigenvalue.

    Parameters
    ----------
    blocks : ndarray, shape (K, k, k)
        Overwritten (scaled in place: the stacks are large).
    loads : ndarray, shape (K, k, m)
        Overwritten likewise.
    shift : float

    Returns
    -------
    ndarray, shape (K, k, m)
    """
    k = blocks.shape[1]
    diag = np.einsum("kii->ki", blocks).copy()
    scale = np.zeros_like(diag)
    np.sqrt(diag, out=scale, where=diag > 0)
    np.divide(1.0, scale, out=scale, where=diag > 0)
    blocks *= scale[:, :, None]
    blocks *= scale[:, None, :]
    blocks[:, np.arange(k), np.arange(k)] += shift
    loads *= scale[:, :, None]
    out = np.linalg.solve(blocks, loads)
    out *= scale[:, :, None]
    return out


def ritz_macro_stiffness(asm: Assembly, fields: np.ndarray) -> np.ndarray:
    """Macroscopic stiffness after minimising the energy over the span of ``fields``.

    Parameters
    ----------
    asm : Assembly
        Symmetric tangent (no geometric stiffness).
    fields : ndarray, shape (N*nd, m)
        Fluctuation fields Phi (any; zero columns allowed).

    Returns
    -------
    ndarray, shape (d*d, d*d)
        ``K_ee - (Phi^T K_qe)^T (Phi^T K_qq Phi)^+ (Phi^T K_qe)`` (N m, or N m/m in 2D:
        V times a stiffness).  The Gram matrix is Jacobi-scaled and cut at
        :data:`RITZ_RCOND`, which restricts the minimum to a subspace: the result stays
        between the uniform strain and the fully relaxed stiffness.
    """
    gram = fields.T @ (asm.particle @ fields)
    gram = 0.5 * (gram + gram.T)
    cross = fields.T @ asm.coupling
    norm = np.sqrt(np.clip(np.diag(gram), 0.0, None))
    scale = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
    scaled = gram * scale[:, None] * scale[None, :]
    cross = cross * scale[:, None]
    if not np.any(scaled):
        return asm.macro.copy()
    correction = cross.T @ np.linalg.pinv(scaled, rcond=RITZ_RCOND, hermitian=True) @ cross
    return asm.macro - 0.5 * (correction + correction.T)


def voigt_tensor(voigt: np.ndarray) -> np.ndarray:
    """The minor- and major-symmetric C_ijkl of a Voigt stiffness (engineering shears).

    ``C_ijkl = D[a(ij), b(kl)]``, so that ``sigma_ij = C_ijkl eps_kl`` gives
    ``sigma_a = D_ab eps_b`` for engineering shear strains.

    Parameters
    ----------
    voigt : ndarray, shape (3, 3) or (6, 6)

    Returns
    -------
    ndarray, shape (d, d, d, d)
    """
    d = 2 if voigt.shape[0] == 3 else 3
    index = np.zeros((d, d), dtype=np.int64)
    for a, (k, l) in enumerate(voigt_pairs(d)):
        index[k, l] = index[l, k] = a
    return voigt[index[:, :, None, None], index[None, None, :, :]]


# --------------------------------------------------------------------------- fields
def particle_fields(asm: Assembly) -> np.ndarray:
    """Fluctuations of every particle relaxed alone, its neighbours affine.

    ``x_p = -K_pp^+ K_pe`` per particle (stacked), shape (N*nd, d*d): column m is the
    field of the unit strain component m.  Particles no contact holds get zero.
    """
    n, nd = asm.n_particles, asm.dofs_per_particle
    blocks = diagonal_blocks(asm.particle, nd)
    loads = asm.coupling.reshape(n, nd, -1).copy()
    return -local_solve(blocks, loads).reshape(n * nd, -1)


def pair_fields(asm: Assembly, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Fluctuations of every contacting pair relaxed alone, combined per particle.

    For each pair (a, b) the 2nd x 2nd problem ``[[K_aa, K_ab], [K_ba, K_bb]] [x_a; x_b]
    = -[K_ae; K_be]`` is solved (stacked); a particle's field is the mean of its parts
    of the solutions of its pairs.

    Parameters
    ----------
    asm : Assembly
    first, second : ndarray of int, shape (P,)
        The pairs, each once (``first < second``).

    Returns
    -------
    ndarray, shape (N*nd, d*d)
    """
    n, nd = asm.n_particles, asm.dofs_per_particle
    loads = asm.coupling.reshape(n, nd, -1)
    m = loads.shape[2]
    if len(first) == 0:
        return np.zeros((n * nd, m))
    diag = diagonal_blocks(asm.particle, nd)
    off = matrix_blocks(asm.particle, nd, first, second)
    local = np.empty((len(first), 2 * nd, 2 * nd))
    local[:, :nd, :nd] = diag[first]
    local[:, nd:, nd:] = diag[second]
    local[:, :nd, nd:] = off
    local[:, nd:, :nd] = off.transpose(0, 2, 1)
    x = -local_solve(local, np.concatenate([loads[first], loads[second]], axis=1))
    # mean over the pairs of each particle: one sparse incidence product
    ends = np.concatenate([first, second])
    incidence = sp.csr_matrix((np.ones(len(ends)), (ends, np.arange(len(ends)))), shape=(n, len(ends)))
    parts = np.concatenate([x[:, :nd], x[:, nd:]]).reshape(len(ends), nd * m)
    total = incidence @ parts
    count = np.bincount(ends, minlength=n).astype(float)
    np.divide(total, count[:, None], out=total, where=count[:, None] > 0)
    return total.reshape(n * nd, m)


# --------------------------------------------------------------------------- moduli
def _tangent_assembly(packing: Packing, contacts: ContactSet, state: ContactState, law, rotational):
    """The shared assembly at ``state`` and the carrying contacts' mask."""
    require(contacts.n_contacts > 0, "the packing has no contacts: nothing carries load")
    kn, kt = law.stiffness(state, contacts, packing.radii)
    kmat = contact_stiffness_matrices(kn, kt, contacts.normal)
    gmat = rotational.matrices(contacts.normal) if rotational is not None and rotational.active else None
    carries = (kn > 0) | (kt > 0)
    if gmat is not None:
        carries |= gmat.reshape(len(gmat), -1).any(axis=1)
    require(carries.any(), "no contact carries load (all are lost): the packing has no stiffness")
    return assemble(contacts, kmat, packing.volume, gmat), carries


def _result(asm: Assembly, fields: np.ndarray, volume: float, method: str) -> ModuliResult:
    d = asm.tensor.shape[0]
    _, _, n_sym = macro_basis(d)
    voigt = condense(ritz_macro_stiffness(asm, fields) / volume, n_sym)
    voigt = 0.5 * (voigt + voigt.T)
    if not np.all(np.isfinite(voigt)):  # pragma: no cover - NaN input
        raise GranmechError(f"the {method} estimate is not finite (NaN in the contact stiffnesses?)")
    return ModuliResult(voigt_tensor(voigt), voigt, engineering_moduli(voigt), method)


def particle_moduli(packing: Packing, contacts: ContactSet, state: ContactState, law,
                    rotational=None) -> ModuliResult:
    """Moduli with every particle relaxed alone (single-particle fluctuation, Ritz-combined).

    Parameters
    ----------
    packing : Packing
    contacts : ContactSet
    state : ContactState
        The tangent is taken at it (Eq. 4; k_t = 0 on sliding contacts, nothing on lost
        ones).
    law : contact law
    rotational : RotationalSprings, optional
        Contact couples on the relative rotations (Eqs. 5-6).

    Returns
    -------
    ModuliResult
        ``voigt`` (Pa) between the simulation's and the uniform strain's; ``tensor`` is
        the minor-symmetric C_ijkl of ``voigt`` (:func:`voigt_tensor`).
    """
    asm, _ = _tangent_assembly(packing, contacts, state, law, rotational)
    return _result(asm, particle_fields(asm), packing.volume, "particle")


def contact_pairs(contacts: ContactSet, mask: np.ndarray | None = None):
    """The distinct particle pairs of the (masked) contacts, ``first < second``.

    Returns
    -------
    first, second : ndarray of int64, shape (P,)
        Sorted by (first, second); two contacts of the same particles through different
        periodic images are one pair.
    """
    i, j = (contacts.i, contacts.j) if mask is None else (contacts.i[mask], contacts.j[mask])
    lo = np.minimum(i, j).astype(np.int64)
    hi = np.maximum(i, j).astype(np.int64)
    keys = lo * contacts.n_particles + hi
    if len(keys) and np.all(keys[1:] >= keys[:-1]):  # detect_contacts' order: no sort needed
        keys = keys[np.r_[True, keys[1:] != keys[:-1]]]
    else:
        keys = np.unique(keys)
    return keys // contacts.n_particles, keys % contacts.n_particles


def pair_moduli(packing: Packing, contacts: ContactSet, state: ContactState, law,
                rotational=None) -> ModuliResult:
    """Moduli with every contacting pair relaxed alone (pair fluctuation, Ritz-combined).

    Parameters and result as :func:`particle_moduli`.
    """
    asm, carries = _tangent_assembly(packing, contacts, state, law, rotational)
    first, second = contact_pairs(contacts, carries)
    return _result(asm, pair_fields(asm, first, second), packing.volume, "pair")


# --------------------------------------------------------------------------- loading paths
#: A field column whose norm (translations in units of the mean radius, rotations in
#: rad, per unit strain) is below this times sqrt(N) is round-off of a zero field (the
#: particles of a lattice that are centres of symmetry) and is dropped.
FIELD_CUT = 1e-10


def loading_fields(method: str, packing: Packing, contacts: ContactSet, state: ContactState, law,
                   rotational=None) -> np.ndarray:
    """The fluctuation fields Phi of ``particle`` or ``pair`` for an increment of a path.

    The fields of :func:`particle_fields` / :func:`pair_fields` on the tangent at
    ``state`` (as :func:`particle_moduli` takes it), made relative to their mean over
    the particles that carrying contacts hold: the mean rotation of a field is the
    skew strain's, which a path keeps free (moment balance, as the uniform strain
    model), and its mean translation a rigid translation, which stores no energy.
    Removing both leaves ``span(Phi) (+) {uniform rotation}`` -- hence the Ritz
    estimate -- unchanged, and removes the one direction Phi can share with the skew
    strain (on a lattice whose particles are centres of symmetry, Phi is then zero).
    Columns that are round-off of zero (:data:`FIELD_CUT`) are dropped.

    Parameters
    ----------
    method : {'particle', 'pair'}
    packing, contacts, state, law, rotational
        As :func:`particle_moduli`.

    Returns
    -------
    ndarray, shape (N*nd, m), m <= d*d
        Column k is a fluctuation field (m, rad per unit amplitude); rattlers' rows zero.

    Raises
    ------
    GranmechError
        No contact carries load.
    """
    require(method in ("particle", "pair"), f"no fluctuation fields for method {method!r}; use particle or pair")
    asm, carries = _tangent_assembly(packing, contacts, state, law, rotational)
    if method == "particle":
        fields = particle_fields(asm)
    else:
        fields = pair_fields(asm, *contact_pairs(contacts, carries))
    n, nd, d = asm.n_particles, asm.dofs_per_particle, packing.dim
    held = np.zeros(n, dtype=bool)
    held[contacts.i[carries]] = held[contacts.j[carries]] = True
    per_particle = fields.reshape(n, nd, -1)
    per_particle[held] -= per_particle[held].mean(axis=0)
    units = np.where(np.arange(nd) < d, float(packing.radii.mean()), 1.0)
    norm = np.sqrt(np.einsum("pkm,k->m", per_particle**2, 1.0 / units**2))
    return per_particle.reshape(n * nd, -1)[:, norm > FIELD_CUT * np.sqrt(n)]
