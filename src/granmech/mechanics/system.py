"""One system, two kinematics, two engines: what the solvers of the simulation share.

Unknowns (see :mod:`granmech.mechanics.kinematics`): particle translations and
rotations ``q`` and the macroscopic strain components ``e``.  The contact approach of
an increment is ``B_q dq + B_e de``; the contact law turns it into forces; the residual
is the external load minus ``B^T f`` (Eqs. 32-33 for the particles, Eq. 13 for the
cell).  The two methods differ only in which unknowns are free (the uniform strain
model: no particle unknowns); the simulation method has two engines that take the same
increments:

* :mod:`granmech.engines.newton` -- :class:`IncrementSolver`, exact equilibrium by
  Newton with the sparse tangent (the paper's static method, the reference);
* :mod:`granmech.engines.relaxation` -- :class:`~granmech.engines.relaxation.
  RelaxationSolver`, matrix-free damped dynamics to relaxed states.

This module holds what they share: the :class:`Control` of an increment, the
:class:`SystemState` carried from one increment to the next, the :class:`Increment`
record, and the bookkeeping of free dofs, rattlers and the stress volume.
:class:`~granmech.engines.newton.IncrementSolver` and
:func:`~granmech.hypotheses.simulation.relaxed_macro_stiffness` are Newton's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..contacts import ContactSet, match_pairs
from ..errors import require
from ..laws.base import ContactState
from ..packing import Packing
from .assembly import diagonal_blocks, stress
from .kinematics import macro_basis, rotation_dofs, voigt_pairs

METHODS = ("simulation", "uniform-strain")

#: Gap, as a fraction of the radii sum, below which a pair enters an increment as a
#: (lost) contact that the increment can close; covers the reach of one increment
NEAR_GAP = 0.03


# --------------------------------------------------------------------------- control
@dataclass(frozen=True)
class Control:
    """Mixed stress/strain control of one increment, per macroscopic component.

    Components follow :func:`~granmech.mechanics.kinematics.macro_basis` (Voigt order,
    then the skew parts); the method decides the skew parts itself.

    Attributes
    ----------
    stress_controlled : ndarray of bool, shape (d*d,)
    increment : ndarray, shape (d*d,)
        Stress increment (Pa) on stress-controlled components, strain increment
        (compression positive, engineering shear) on strain-controlled ones.
    """

    stress_controlled: np.ndarray
    increment: np.ndarray

    @classmethod
    def stress_path(cls, dim: int, d_stress: dict) -> "Control":
        """All components stress controlled; ``d_stress`` maps labels ('yy', ...) to Pa."""
        _, labels, _ = macro_basis(dim)
        inc = np.zeros(dim * dim)
        for key, value in d_stress.items():
            require(key in labels, f"unknown stress component {key!r}; use one of {labels}")
            inc[labels.index(key)] = value
        return cls(np.ones(dim * dim, dtype=bool), inc)

    @classmethod
    def mixed(cls, dim: int, d_stress: dict, d_strain: dict) -> "Control":
        """Strain control on the components in ``d_strain``, stress control elsewhere."""
        base = cls.stress_path(dim, d_stress)
        _, labels, _ = macro_basis(dim)
        mask = base.stress_controlled.copy()
        inc = base.increment.copy()
        for key, value in d_strain.items():
            require(key in labels, f"unknown strain component {key!r}; use one of {labels}")
            k = labels.index(key)
            mask[k] = False
            inc[k] = value
        return cls(mask, inc)

    def for_method(self, method: str, dim: int) -> "Control":
        """The control with the skew components set as the method needs them."""
        _, _, n_sym = macro_basis(dim)
        mask = self.stress_controlled.copy()
        inc = self.increment.copy()
        mask[n_sym:] = method == "uniform-strain"  # moment balance / no rigid rotation
        inc[n_sym:] = 0.0
        return Control(mask, inc)


# --------------------------------------------------------------------------- state
@dataclass(frozen=True)
class SystemState:
    """Everything carried from one increment to the next (an immutable value).

    Attributes
    ----------
    packing : Packing
        Current configuration (periodic positions kept unwrapped).
    contacts : ContactSet
    contact_state : ContactState
    stress : ndarray, shape (d, d)
        Stress of Eq. 13 (Pa) reached by the last increment.  In the default
        small-strain increments it is evaluated on that increment's start
        configuration (the paper's incremental stress); recomputed on the updated
        coordinates it differs by O(sigma/E x strain increment), which the next
        increment's equilibrium iterations remove.  With ``geometric=True`` it is
        the stress of the current configuration itself.
    strain : ndarray, shape (d, d)
        Accumulated symmetric strain, compression positive.
    initial_volume : float
    rotation : ndarray, shape (N, rot)
        Accumulated particle rotations (rad).
    predictor : tuple of ndarray, optional
        ``(q, e, load)`` of the last converged increment: particle dofs (N*(d+rot),),
        macroscopic strain components (d*d,) and the control increment that produced
        them in stress units (d*d,; Pa: strain components times their elastic
        modulus).  The next increment starts its iterations from them,
        scaled to its own control (a secant predictor: about half the iterations on
        a smooth path).
    """

    packing: Packing
    contacts: ContactSet
    contact_state: ContactState
    stress: np.ndarray
    strain: np.ndarray
    initial_volume: float
    rotation: np.ndarray
    predictor: tuple | None = None


@dataclass(frozen=True)
class Increment:
    """Record of one increment (converged or not).

    Attributes
    ----------
    stress, strain : ndarray, shape (d, d)
        After the increment (Pa; accumulated strain, compression positive).
    volumetric_strain : float
        1 - V/V0 (compression positive).
    stress_ratio : float
        sigma_axial/sigma_lateral: yy/xx in 2D, zz/xx in 3D.
    sliding_fraction, lost_fraction : float
        Of the force-carrying contacts at the start of the increment: those that slid
        in it, those that carry no force at its end (:func:`increment_contact_fractions`;
        docs/conventions.md, "Contact states").
    iterations : int
    residual : float
        Largest of the relative unbalanced force, moment and stress.
    converged : bool
    message : str
    displacement : ndarray, shape (N, d)
        Particle displacement increments (affine + fluctuation), m.
    rotation : ndarray, shape (N, rot)
        Particle rotation increments (rad).
    held : ndarray of bool, shape (N,)
        Particles solved for (the others are rattlers/floaters that follow the cell).
    unstable : bool
        Not converged because no equilibrium is near (see :meth:`IncrementSolver.step`).
    unbalanced_ratio : float
        Relaxation engine: mean unbalanced force over mean contact force of the
        recorded state (nan for Newton, whose ``residual`` is the largest one).
    inertial_number : float
        Relaxation engine: the inertial number of the loading of the increment (nan
        for Newton, whose increments are static).
    polish_iterations : int
        Newton iterations of the polish of a relaxed state (0: not polished).
    """

    stress: np.ndarray
    strain: np.ndarray
    volumetric_strain: float
    stress_ratio: float
    sliding_fraction: float
    lost_fraction: float
    iterations: int
    residual: float
    converged: bool
    message: str = ""
    displacement: np.ndarray | None = None
    rotation: np.ndarray | None = None
    held: np.ndarray | None = None
    unstable: bool = False
    unbalanced_ratio: float = float("nan")
    inertial_number: float = float("nan")
    polish_iterations: int = 0
    #: contacts that carry force at the end and did not at the start, over the start's
    #: force-carrying contacts (:func:`increment_contact_fractions`)
    new_fraction: float = 0.0


def increment_contact_fractions(start: ContactSet, start_state: ContactState, end: ContactSet,
                                end_state: ContactState) -> tuple[float, float, float]:
    """Sliding, lost and new contacts of an increment, both engines' one definition.

    Fractions of the contacts that carry force at the start of the increment (``n0``):
    *sliding* -- those that carry force at its end and slid in it (their plastic
    tangential displacement grew: the law's sliding flag, Coulomb's return of the
    increment's trial force); *lost* -- those that carry none at its end (or left the
    contact list); *new* -- contacts that carry force at its end and did not at its
    start, over the same ``n0``.  Contacts are matched by their particles and periodic
    image.  (docs/conventions.md, "Contact states".)

    Returns
    -------
    (sliding, lost, new) : floats in [0, 1] (new may exceed 1); zeros when ``n0`` is 0.
    """
    a0, a1 = ~np.asarray(start_state.lost, dtype=bool), ~np.asarray(end_state.lost, dtype=bool)
    n0 = int(a0.sum())
    if n0 == 0:
        return 0.0, 0.0, 0.0

    def matched(frm: ContactSet, to: ContactSet) -> np.ndarray:
        """Index into ``frm`` of each contact of ``to`` (-1: none with its pair and image)."""
        k = match_pairs(frm.i, frm.j, to.i, to.j, to.n_particles)
        found = k >= 0
        found[found] = np.all(frm.shift[k[found]] == to.shift[found], axis=1)
        return np.where(found, k, -1)

    at_end = matched(end, start)
    carried = (at_end >= 0) & a0
    carried[carried] = a1[at_end[carried]]
    sliding = int(np.asarray(end_state.sliding, dtype=bool)[at_end[carried]].sum())
    at_start = matched(start, end)
    before = (at_start >= 0)
    before[before] = a0[at_start[before]]
    new = int((a1 & ~before).sum())
    return sliding / n0, 1.0 - int(carried.sum()) / n0, new / n0


def _stress_tensor(coords: np.ndarray, dim: int) -> np.ndarray:
    """The symmetric stress tensor whose work-conjugate coordinates are ``coords``."""
    sig = np.zeros((dim, dim))
    for k, (a, b) in enumerate(voigt_pairs(dim)):
        sig[a, b] = sig[b, a] = coords[k]
    return sig


def stress_ratio(sig: np.ndarray) -> float:
    """sigma_axial / sigma_lateral: yy/xx in 2D, zz/xx in 3D."""
    d = sig.shape[0]
    return float(sig[d - 1, d - 1] / sig[0, 0]) if sig[0, 0] != 0 else float("nan")


def start_state(packing: Packing, contacts: ContactSet, contact_state: ContactState) -> SystemState:
    sig = stress(contacts.branch, contact_state.forces(contacts.normal), stress_volume(packing))
    d = packing.dim
    return SystemState(packing, contacts, contact_state, sig, np.zeros((d, d)), packing.volume,
                       np.zeros((packing.n_particles, rotation_dofs(d))))


# --------------------------------------------------------------------------- dofs
def held_particles(contacts: ContactSet, kn: np.ndarray, kt: np.ndarray, dim: int, couples: bool = False):
    """Which particles are solved for, and which of them take rotations.

    A particle is solved for when it has at least one contact with normal stiffness
    (the others -- rattlers with no active contact -- carry no force and follow the
    cell); its rotation when at least one of those contacts is also tangentially
    stiff, or carries a rotational spring (``couples``).  Local mechanisms that
    remain (a sphere spinning about the axis through its only two contact points, a
    disk with one contact sliding off) are found per particle and stabilised
    explicitly (:func:`local_mechanism_stabiliser`).

    Returns
    -------
    held : ndarray of bool, shape (N,)
    rotating : ndarray of bool, shape (N,)
    """
    normal_active = kn > 0
    sticking = normal_active & ((kt > 0) | couples)
    held = contacts.contact_counts(normal_active) > 0
    rotating = contacts.contact_counts(sticking) > 0
    return held, rotating & held


def free_particle_dofs(contacts: ContactSet, kn: np.ndarray, kt: np.ndarray, periodic: bool,
                       couples: bool = False):
    """Held particles and the indices of their free dofs, periodic gauge removed.

    Translations of held particles and rotations of rotating ones (:func:`held_particles`;
    ``couples``: the active contacts carry rotational springs) are free; in a periodic
    cell the translation of the first held particle is fixed (the rigid translation
    mode).

    Returns
    -------
    held : ndarray of bool, shape (N,)
    free : ndarray of int
        Indices into the particle dofs ``p * (d + rot) + k``.
    """
    n, d = contacts.n_particles, contacts.dim
    nd = d + rotation_dofs(d)
    held, rotating = held_particles(contacts, kn, kt, d, couples)
    mask = np.zeros((n, nd), dtype=bool)
    mask[held, :d] = True
    mask[rotating, d:] = True
    if periodic and held.any():
        mask[int(np.flatnonzero(held)[0]), :d] = False
    return held, np.flatnonzero(mask.ravel())


def local_mechanism_stabiliser(kqq: sp.spmatrix, n: int, nd: int, factor: float = 1e-12) -> sp.csr_matrix:
    """Block-diagonal matrix that stiffens each particle's local zero-energy modes.

    For every particle the nd x nd diagonal block of the tangent (its stiffness with
    the neighbours held fixed) is diagonalised; eigen-directions with an eigenvalue
    below ``1e-13`` of the block's largest get ``factor`` times that largest
    eigenvalue.  Zero modes of a single particle cannot carry load, so this only
    removes the singularity (the response along them is of order ``factor``); it is
    not applied to the rigid-body modes of the assembly, which are removed by fixing
    dofs.  Both numbers stay far below real, if soft, modes: stiffening a mode of 1e-10
    of its block to 1e-8 (the earlier values) shortened Newton steps along it a
    hundredfold on post-peak sphere packings (exact Newton contracting at 0.99 per
    iteration; 4x slower triaxial tests).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n*nd, n*nd)
    """
    blocks = _particle_blocks(kqq, n, nd)
    w = np.linalg.eigvalsh(blocks)
    top = w[:, -1:]
    weak_particles = np.flatnonzero(((w < 1e-13 * top) & (top > 0)).any(axis=1))
    if weak_particles.size == 0:
        return sp.csr_matrix((n * nd, n * nd))
    # eigenvectors of the few blocks that need them
    w, v = np.linalg.eigh(blocks[weak_particles])
    top = w[:, -1:]
    weak = (w < 1e-13 * top) & (top > 0)
    add = np.einsum("pak,pk,pbk->pab", v, np.where(weak, factor * top, 0.0), v)
    dofs = weak_particles[:, None] * nd + np.arange(nd)  # (P, nd)
    rows = np.broadcast_to(dofs[:, :, None], add.shape)
    cols = np.broadcast_to(dofs[:, None, :], add.shape)
    return sp.coo_matrix((add.ravel(), (rows.ravel(), cols.ravel())), shape=(n * nd, n * nd)).tocsr()


def _particle_blocks(kqq, n, nd):
    """The symmetric part of every particle's nd x nd diagonal block, (n, nd, nd)
    (:func:`~granmech.mechanics.assembly.diagonal_blocks`)."""
    blocks = diagonal_blocks(kqq, nd)
    require(blocks.shape[0] == n, f"a {kqq.shape[0]}-dof matrix does not hold {n} particles of {nd} dofs")
    return 0.5 * (blocks + blocks.transpose(0, 2, 1))


# --------------------------------------------------------------------------- finite specimens
def boundary_areas(positions: np.ndarray):
    """Outward area vectors of the boundary particles of a finite specimen.

    The boundary is the convex hull of the centroids; each hull facet's area vector
    (an edge's outward normal times its length in 2D) is shared equally by its
    vertices.  A uniform traction ``-sigma n`` on the hull then becomes the particle
    forces ``F_p = -sigma a_p``, which balance exactly (sum a_p = 0, and no moment for
    a symmetric sigma) and make the Eq. 13 stress over the hull volume equal sigma.

    Returns
    -------
    areas : ndarray, shape (N, d)
        Zero for interior particles (m in 2D, m^2 in 3D).
    volume : float
        Hull area (2D) or volume (3D).
    """
    from scipy.spatial import ConvexHull

    n, d = positions.shape
    hull = ConvexHull(positions)
    areas = np.zeros((n, d))
    centre = positions[hull.vertices].mean(axis=0)
    for simplex in hull.simplices:
        pts = positions[simplex]
        if d == 2:
            edge = pts[1] - pts[0]
            normal = np.array([edge[1], -edge[0]])
        else:
            normal = 0.5 * np.cross(pts[1] - pts[0], pts[2] - pts[0])
        if np.dot(normal, pts.mean(axis=0) - centre) < 0:
            normal = -normal
        areas[simplex] += normal / d
    return areas, float(hull.volume)


def stress_volume(packing: Packing) -> float:
    """V of Eq. 13: the cell volume, or for a finite specimen its centroid hull."""
    if packing.periodic:
        return packing.volume
    return boundary_areas(packing.positions)[1]


def rigid_body_gauge(positions: np.ndarray, candidates: np.ndarray, nd: int) -> np.ndarray:
    """Dof indices whose fixing removes the rigid-body modes of a finite specimen.

    2D: both translations of the particle A nearest the centre and the translation
    of the farthest particle B across AB.  3D: A's three translations, B's two across
    AB and one of a third particle C along the normal of the plane ABC.
    """
    pts = positions[candidates]
    d = positions.shape[1]
    a = candidates[np.argmin(np.linalg.norm(pts - pts.mean(axis=0), axis=1))]
    b = candidates[np.argmax(np.linalg.norm(pts - positions[a], axis=1))]
    ab = positions[b] - positions[a]
    ab /= np.linalg.norm(ab)
    dofs = [a * nd + k for k in range(d)]
    order = np.argsort(np.abs(ab))  # axes least aligned with AB first
    dofs += [b * nd + int(k) for k in order[:d - 1]]
    if d == 3:
        rel = pts - positions[a]
        dist = np.linalg.norm(rel - np.outer(rel @ ab, ab), axis=1)
        c = candidates[int(np.argmax(dist))]
        normal = np.cross(ab, positions[c] - positions[a])
        dofs.append(c * nd + int(np.argmax(np.abs(normal))))
    return np.array(sorted(dofs), dtype=np.int64)


def fitted_strain(positions: np.ndarray, displacement: np.ndarray) -> np.ndarray:
    """Compression-positive strain of the least-squares linear displacement field
    (Eq. 17, ``du = a + H x``): ``-sym(H)``, shape (d, d)."""
    n, d = positions.shape
    x = np.concatenate([np.ones((n, 1)), positions - positions.mean(axis=0)], axis=1)
    coef, *_ = np.linalg.lstsq(x, displacement, rcond=None)
    grad = coef[1:].T  # du_a/dx_b
    return -0.5 * (grad + grad.T)

