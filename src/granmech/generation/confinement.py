"""Exact static equilibrium at an isotropic confining stress (step 2 of the protocol of
:mod:`granmech.generation.compaction`): Newton on the particle translations and the
symmetric cell strain with the enthalpy's exact Hessian, solved by SuperLU or, above
6000 unknowns, a nested dissection of the cell (:mod:`granmech.mechanics.dissection`);
and the rattlers (step 3), found and settled off their cages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..contacts import ContactSet, candidate_pairs, contacts_from_pairs, detect_contacts
from ..errors import GranmechError, require
from ..laws import effective_radius
from ..laws.base import ContactState
from ..mechanics import dissection as _dissect
from ..mechanics.assembly import internal_forces, stress
from ..mechanics.kinematics import macro_basis, rotation_dofs, strain_tensor
from ..packing import Packing
from ..runtime.threads import one_blas_thread


# ------------------------------------------------------------------ Newton
@dataclass(frozen=True)
class ConfinementResult:
    """A packing in equilibrium under isotropic stress, with diagnostics."""

    packing: Packing
    contacts: ContactSet
    state: ContactState
    rattlers: np.ndarray
    stress: np.ndarray
    max_unbalanced_force: float
    mean_contact_force: float
    iterations: int
    info: dict = field(default_factory=dict)


def find_rattlers(contacts: ContactSet, carrying: np.ndarray, dim: int, minimum: int | None = None) -> np.ndarray:
    """Boolean mask of rattlers: fewer than ``minimum`` (default d+1, frictionless)
    force-carrying contacts, recursively.

    Parameters
    ----------
    contacts : ContactSet
    carrying : ndarray of bool, shape (C,)
        Contacts that carry force.
    minimum : int, optional
        Contacts a particle needs to be held: d+1 without friction; 2 with friction
        (two contacts whose forces lie inside their friction cones can balance).
    """
    n = contacts.n_particles
    rattler = np.zeros(n, dtype=bool)
    active = carrying.copy()
    while True:
        counts = contacts.contact_counts(active)
        new = (counts < (dim + 1 if minimum is None else minimum)) & ~rattler
        if not new.any():
            return rattler
        rattler |= new
        active &= ~(rattler[contacts.i] | rattler[contacts.j])


def _normal_state(law, contacts: ContactSet, radii):
    """Compaction forces: the law's normal force-overlap relation, without cohesion."""
    r = effective_radius(radii[contacts.i], radii[contacts.j])
    touching = contacts.overlap > 0
    fn = np.where(touching, law.normal_force(np.maximum(contacts.overlap, 0.0), r, contacts.dim), 0.0)
    kn = np.where(touching, law.normal_stiffness(fn, r, contacts.dim), 0.0)
    return fn, kn


@dataclass
class _Equilibrium:
    """Contacts, forces and out-of-balance of one Newton iterate of :func:`confine`."""

    packing: Packing
    contacts: ContactSet
    fn: np.ndarray
    kn: np.ndarray
    active: np.ndarray  # force-carrying contacts between non-rattlers
    rattler: np.ndarray
    unbalanced: np.ndarray  # net force on each non-rattler (N, d); zero on rattlers
    gap: np.ndarray  # V sigma : T_m - V P delta_m on the symmetric strain components
    virial: np.ndarray  # V sigma
    fmean: float
    fmax: float
    serr: float


def _symmetric_basis(d):
    basis, _, n_sym = macro_basis(d)
    return basis[:n_sym], n_sym


def _equilibrium(pk: Packing, law, pressure: float, rattler: np.ndarray) -> _Equilibrium:
    """Evaluate a Newton iterate; the rattler set only grows (a particle left with
    fewer than d+1 force-carrying contacts joins it, with the rattlers it leaves)."""
    n, d = pk.n_particles, pk.dim
    i, j, s = candidate_pairs(pk, 2 * pk.radii.max() * 1.02)
    cs = contacts_from_pairs(pk, i, j, s, keep_all=True)
    cs = cs.subset(cs.overlap > -0.01 * (pk.radii[cs.i] + pk.radii[cs.j]))
    fn, kn = _normal_state(law, cs, pk.radii)
    carrying = fn > 0
    with_rattler = rattler[cs.i] | rattler[cs.j]
    rattler = rattler | find_rattlers(cs, carrying & ~with_rattler, d)
    # rattlers are left out of the system (and settled afterwards): their contacts
    # must not load the backbone
    active = carrying & ~(rattler[cs.i] | rattler[cs.j])
    f = np.where(active, fn, 0.0)
    fvec = f[:, None] * cs.normal  # on j
    unbalanced = np.zeros((n, d))
    for a in range(d):
        unbalanced[:, a] = np.bincount(cs.j, fvec[:, a], minlength=n) - np.bincount(cs.i, fvec[:, a], minlength=n)
    unbalanced[rattler] = 0.0
    virial = cs.branch.T @ fvec
    basis, n_sym = _symmetric_basis(d)
    gap = np.tensordot(basis, virial, axes=([1, 2], [0, 1]))
    gap[:d] -= pk.volume * pressure
    fmean = float(fn[active].mean()) if active.any() else 0.0
    serr = float(np.abs(virial / pk.volume - pressure * np.eye(d)).max() / pressure)
    return _Equilibrium(pk, cs, fn, kn, active, rattler, unbalanced, gap, virial, fmean,
                        float(np.abs(unbalanced).max()), serr)


def _newton_system(eq: _Equilibrium, pressure: float):
    """The Newton system of :func:`_newton_step`.

    The system is the exact Hessian of the enthalpy ``sum_c U(delta_c) + P V`` over
    the translations of the non-rattlers (one held fixed) and the symmetric cell
    strain: per contact ``Q^T (k_n n n - (f_n/|l|)(I - n n)) Q`` with ``Q`` the map from
    the unknowns to the change of the branch vector, ``dl = du_j - du_i - eps l``, plus
    ``P d2V/de2``.  The geometric term ``f_n/|l|`` is what makes Newton converge in a
    few iterations from a relaxed (FIRE) state: the softest modes of a packing near
    jamming have a normal stiffness of its order.

    Returns
    -------
    matrix : scipy.sparse.csr_matrix, shape (nq + n_sym, nq + n_sym)
        Symmetric (to round-off); the translations (N / m), then the strain.
    rhs : ndarray, shape (nq + n_sym,)
        Out-of-balance forces (N), then the stress gaps ``-(V sigma : T_m - V P delta_m)`` (N m).
    free : ndarray of int
        The non-rattlers; the translations of ``free[1:]`` are the unknowns.
    nq : int
        Translation unknowns, ``d`` for each of ``free[1:]``.
    """
    pk, cs = eq.packing, eq.contacts
    n, d = pk.n_particles, pk.dim
    basis, n_sym = _symmetric_basis(d)
    free = np.flatnonzero(~eq.rattler)
    c = np.flatnonzero(eq.active)
    nc = len(c)
    normal, branch, ci, cj = cs.normal[c], cs.branch[c], cs.i[c], cs.j[c]
    # unknowns: translations of free[1:], then the strain; -1 for the fixed dofs
    index = np.full(n * d + n_sym, -1, dtype=np.int64)
    keep = np.concatenate([(free[1:, None] * d + np.arange(d)).ravel(), n * d + np.arange(n_sym)])
    index[keep] = np.arange(len(keep))
    nq = len(keep) - n_sym
    t_l = np.einsum("mab,cb->cma", basis, branch)  # T_m l, (C, n_sym, d)
    dof_i = ci[:, None] * d + np.arange(d)
    dof_j = cj[:, None] * d + np.arange(d)
    dof_e = np.broadcast_to(n * d + np.arange(n_sym), (nc, n_sym))
    # normal part: b . q = n . dl (the change of |l|)
    cols = index[np.concatenate([dof_i, dof_j, dof_e], axis=1)]
    vals = np.concatenate([-normal, normal, -np.einsum("cma,ca->cm", t_l, normal)], axis=1)
    rows = np.broadcast_to(np.arange(nc)[:, None], cols.shape)
    ok = cols >= 0
    b = sp.csr_matrix((vals[ok], (rows[ok], cols[ok])), shape=(nc, len(keep)))
    geo = eq.fn[c] / np.linalg.norm(branch, axis=1)
    mat = (b.T.multiply(eq.kn[c] + geo)).tocsr() @ b
    # geometric part: - g |dl|^2 (the components of dl, row (c, a))
    cols = index[np.concatenate([dof_i[:, :, None], dof_j[:, :, None],
                                 np.broadcast_to(dof_e[:, None, :], (nc, d, n_sym))], axis=2)]
    vals = np.concatenate([-np.ones((nc, d, 1)), np.ones((nc, d, 1)), -t_l.transpose(0, 2, 1)], axis=2)
    rows = np.broadcast_to(np.arange(nc * d).reshape(nc, d, 1), cols.shape)
    ok = cols >= 0
    q = sp.csr_matrix((vals[ok], (rows[ok], cols[ok])), shape=(nc * d, len(keep)))
    mat = mat - (q.T.multiply(np.repeat(geo, d))).tocsr() @ q
    # P d2V/de2: V = V0 det(I - eps), second order sum_{a<b} eps_aa eps_bb - eps_ab^2
    d2v = np.zeros((n_sym, n_sym))
    d2v[:d, :d] = 1.0 - np.eye(d)
    d2v[d:, d:] = -0.5 * np.eye(n_sym - d)
    diag = mat.diagonal()[:nq]
    reg = 1e-10 * (diag.mean() if nq else 1.0)
    r_macro = np.arange(nq, nq + n_sym)
    mat = (mat + sp.csr_matrix(((pk.volume * pressure * d2v).ravel(),
                                (np.repeat(r_macro, n_sym), np.tile(r_macro, n_sym))), shape=mat.shape)
           + sp.diags(np.concatenate([np.full(nq, reg), np.zeros(n_sym)])))
    rhs = np.concatenate([eq.unbalanced[free[1:]].ravel(), -eq.gap])
    return mat, rhs, free, nq


#: Newton systems with more unknowns than this (about 2000 spheres or 3000 disks) are
#: solved by :func:`_solve_by_dissection`; smaller ones by one SuperLU factorization of
#: the whole system, fast there (1000 spheres, 2931 unknowns: 0.28 s, against 0.09 s by
#: dissection), which keeps the packings of up to ~2000 spheres bit for bit what they were
_DISSECTION_SIZE = 6000

#: Most particles in a leaf of the nested dissection
#: (:func:`granmech.mechanics.dissection.nested_dissection`): 32, 64 and
#: 128 factorize an 8000-sphere system in 1.6, 1.5 and 2.1 s
_DISSECTION_LEAF = 64


def _solve_newton(mat: sp.spmatrix, rhs: np.ndarray, nq: int, pk: Packing, free: np.ndarray,
                  method: str | None = None) -> np.ndarray:
    """Solve the Newton system of :func:`_newton_system` (NaN where it is singular).

    ``method`` is ``"splu"`` (SuperLU on the whole system: small systems), or
    ``"dissection"`` (:func:`_solve_by_dissection`); by default the first up to
    :data:`_DISSECTION_SIZE` unknowns, the second above.
    """
    if method is None:
        method = "splu" if mat.shape[0] <= _DISSECTION_SIZE else "dissection"
    if method == "dissection":
        return _solve_by_dissection(mat, rhs, nq, pk.fractional_positions[free[1:]], pk.cell)
    # symmetric: a symmetric fill-reducing ordering, diagonal pivots preferred
    try:
        return spla.splu(sp.csc_matrix(mat), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True}).solve(rhs)
    except RuntimeError:  # exactly singular
        return np.full(len(rhs), np.nan)


def _solve_by_dissection(mat: sp.spmatrix, rhs: np.ndarray, nq: int, frac: np.ndarray, cell: np.ndarray,
                         info: dict | None = None) -> np.ndarray:
    """Solve the Newton system by a Schur complement on the strain unknowns, with the
    particle block factorized by nested dissection
    (:class:`granmech.mechanics.dissection.Multifrontal`).

    With ``A`` the particle block (``nq`` translations), ``B`` its coupling to the
    ``n_sym`` strain unknowns and ``C`` theirs: ``X = A^-1 [r_u, B]`` (one
    factorization, ``1 + n_sym`` right-hand sides), then the small dense system
    ``(C - B^T A^-1 B) e = r_e - B^T A^-1 r_u`` and ``u = A^-1 r_u - A^-1 B e`` -- the
    solution of the whole system.  The strain couples to every particle: in the whole
    matrix its rows are dense and ruin the sparse orderings.  A solution whose
    normwise backward error ``|r| / (|M| |x| + |rhs|)`` (infinity norms, ``r`` the
    residual of the whole system) exceeds 1e-12 is refined, up to twice (not seen:
    the residuals are those of SuperLU on the whole system, 1e-15 to 3e-9 of ``rhs``
    on the Newton systems of 3000 spheres, whose solutions are large along soft modes).

    Parameters
    ----------
    mat, rhs : sparse matrix, shape (nq + n_sym, nq + n_sym); ndarray, shape (nq + n_sym,)
        The system, symmetric to round-off (its symmetric part is factorized).
    nq : int
        Translation unknowns, ``d`` per particle, first in ``mat``.
    frac : ndarray, shape (nq / d, d)
        Fractional (cell) coordinates of those particles (for the dissection).
    cell : ndarray, shape (d, d)
        Lattice vectors as columns (m).
    info : dict, optional
        Filled with ``definite`` (``A`` positive definite: every front by Cholesky),
        ``fronts``, ``indefinite_fronts``, ``largest_front``, ``backward_error`` and
        ``residual`` (``|r| / |rhs|``, 2-norms).

    Returns
    -------
    ndarray, shape (nq + n_sym,)
        NaN where ``A`` or the Schur complement is singular.
    """
    d = cell.shape[0]
    csr = sp.csr_matrix(mat)
    a = csr[:nq, :nq]
    a = (0.5 * (a + a.T)).tocsr()
    b = csr[:nq, nq:].toarray()
    c = csr[nq:, nq:].toarray()
    c = 0.5 * (c + c.T)
    try:
        factor = _dissect.factorize_by_dissection(a, frac, cell, d, _DISSECTION_LEAF)
    except _dissect.SingularFront:
        return np.full(len(rhs), np.nan)
    x_b = factor.solve(b)
    schur = c - b.T @ x_b
    schur = 0.5 * (schur + schur.T)

    def solve(r):
        x_r = factor.solve(r[:nq])
        e = np.linalg.solve(schur, r[nq:] - b.T @ x_r)
        return np.concatenate([x_r - x_b @ e, e])

    # the normwise backward error |r| / (|M| |x| + |rhs|) (infinity norms) of a stable
    # solve is a few round-offs; a larger one (an unstable LU front) is refined
    scale = float(abs(csr).sum(axis=1).max())

    def residual(x):
        r = rhs - csr @ x
        return r, float(np.abs(r).max()) / max(scale * float(np.abs(x).max()) + float(np.abs(rhs).max()), 1e-300)

    try:
        sol = solve(rhs)
        res, backward = residual(sol)
        for _ in range(2):
            if not backward > 1e-12:
                break
            sol = sol + solve(res)
            res, backward = residual(sol)
    except np.linalg.LinAlgError:  # a singular Schur complement
        return np.full(len(rhs), np.nan)
    if info is not None:
        info.update(definite=factor.indefinite == 0, fronts=len(factor.nodes), indefinite_fronts=factor.indefinite,
                    largest_front=factor.largest, backward_error=backward,
                    residual=float(np.linalg.norm(res) / max(float(np.linalg.norm(rhs)), 1e-300)))
    return sol


def _newton_step(eq: _Equilibrium, pressure: float):
    """Newton increment (du (N, d), strain eps (d, d)) towards equilibrium at ``P I``:
    the system of :func:`_newton_system`, solved by :func:`_solve_newton`."""
    pk = eq.packing
    n, d = pk.n_particles, pk.dim
    _, n_sym = _symmetric_basis(d)
    mat, rhs, free, nq = _newton_system(eq, pressure)
    sol = _solve_newton(mat, rhs, nq, pk, free)
    du = np.zeros((n, d))
    du[free[1:]] = sol[:nq].reshape(-1, d)
    e = np.zeros(d * d)
    e[:n_sym] = sol[nq:]
    return du, strain_tensor(e, d)


@one_blas_thread()
def confine(packing: Packing, law, pressure: float, force_tolerance: float = 1e-9,
            max_iterations: int = 200, progress=None) -> ConfinementResult:
    """Bring a periodic packing to equilibrium at isotropic stress ``pressure`` (Pa).

    Newton on the translations of the non-rattlers and the symmetric cell strain with
    sigma (Eq. 13) = pressure * I, using the law's frictionless normal force (with
    the exact tangent of the equilibrium equations, see :func:`_newton_step`).
    Particles left with fewer than d+1 force-carrying contacts join the rattlers.

    Returns
    -------
    ConfinementResult

    Raises
    ------
    GranmechError
        If the packing cannot be brought to equilibrium (not jammed, or diverges), or
        if its rattlers cannot be moved off their cages (the result would not be in
        equilibrium).
    """
    return _confine(packing, law, pressure, force_tolerance, max_iterations, progress)


def _confine(packing: Packing, law, pressure: float, force_tolerance: float = 1e-9,
             max_iterations: int = 200, progress=None, patience: int | None = None) -> ConfinementResult:
    """:func:`confine`; with ``patience``, it gives up after that many iterations
    unless the last one cut the out-of-balance force by 4 (a try from a FIRE state)."""
    require(packing.periodic, "confinement needs a periodic cell")
    require(pressure > 0 and math.isfinite(pressure), f"confining pressure must be positive, got {pressure}")
    d = packing.dim
    n = packing.n_particles
    nd = d + rotation_dofs(d)
    eq = _equilibrium(packing, law, pressure, np.zeros(n, dtype=bool))
    history = []
    for it in range(max_iterations):
        history.append((eq.fmax / max(eq.fmean, 1e-300), eq.serr))
        if progress is not None:
            progress(f"confinement: iteration {it}, unbalanced/mean force {history[-1][0]:.2e}, "
                     f"stress error {eq.serr:.2e}")
        if eq.fmax <= force_tolerance * eq.fmean and eq.serr <= force_tolerance:
            break
        if patience is not None and it >= patience and history[-1][0] > 0.25 * history[-2][0]:
            raise GranmechError(f"confinement stalled after {it} Newton iterations "
                                f"(unbalanced/mean force {history[-1][0]:.2e})")
        if np.count_nonzero(~eq.rattler) < d + 1:
            raise GranmechError("packing is not jammed at this pressure: every particle is a rattler; "
                                "increase the pressure or the initial density")
        du, eps = _newton_step(eq, pressure)
        if not (np.all(np.isfinite(du)) and np.all(np.isfinite(eps))):
            raise GranmechError("confinement diverged: singular stiffness (packing not jammed?)")
        # limit the step: no particle moves more than 1% of the smallest radius per iteration
        pk = eq.packing
        scale = 1.0
        max_move = max(np.abs(du).max(), np.abs(eps).max() * np.abs(pk.cell).max())
        limit = 0.01 * pk.radii.min()
        if max_move > limit:
            scale = limit / max_move
        eq = _equilibrium(pk.deformed(np.eye(d) - scale * eps, scale * du), law, pressure, eq.rattler)
    else:
        raise GranmechError(f"confinement did not converge in {max_iterations} Newton iterations "
                            f"(last unbalanced/mean force {history[-1][0]:.2e})")
    pk = _settle_rattlers(eq.packing, law, eq.rattler, progress)
    contacts = detect_contacts(pk)
    fn, _ = _normal_state(law, contacts, pk.radii)
    carrying = fn > 0
    rattler = find_rattlers(contacts, carrying, d)
    forces = fn[:, None] * contacts.normal
    r_q, _ = internal_forces(contacts, forces, pk.volume)
    unbalanced = np.abs(r_q.reshape(n, nd)[:, :d]).max(axis=1)
    sig = stress(contacts.branch, forces, pk.volume)
    state = law.initial_state(contacts, pk.radii)
    fmean = float(fn[carrying].mean()) if carrying.any() else 0.0
    serr = float(np.abs(sig - pressure * np.eye(d)).max() / pressure)
    if not (float(unbalanced.max()) <= force_tolerance * fmean and serr <= 10 * force_tolerance):
        raise GranmechError(f"confinement: the rattlers could not be settled off their cages "
                            f"(unbalanced/mean force {float(unbalanced.max()) / max(fmean, 1e-300):.2e}, "
                            f"stress error {serr:.2e})")
    return ConfinementResult(pk.wrapped(), contacts, state, rattler, sig, float(unbalanced.max()), fmean,
                             len(history), {"history": history})


def _settle_rattlers(pk: Packing, law, rattler: np.ndarray, progress=None) -> Packing:
    """Move each rattler off the overlaps with its (fixed) neighbours.

    Each is pushed until its gaps exceed 1.5e-9 (R_i + R_j), beyond the default
    contact tolerance: a rattler then has no contact at all, rather than one of a
    round-off overlap (a force, however small) or gap (a bonded law's tension).
    """
    if not rattler.any():
        return pk
    d = pk.dim
    pos = pk.positions.copy()
    for sweep in range(100):
        cs = detect_contacts(pk.with_positions(pos), tolerance=1.5e-9)
        cs = cs.subset(rattler[cs.i] | rattler[cs.j])
        if cs.n_contacts == 0:
            break
        # push each rattler along its net overlap vector (geometric, law independent),
        # aiming at a gap of 2e-9 (R_i + R_j)
        push = np.zeros_like(pos)
        w = (0.55 * (cs.overlap + 2e-9 * (pk.radii[cs.i] + pk.radii[cs.j])))[:, None] * cs.normal
        for a in range(d):
            push[:, a] += (np.bincount(cs.j, w[:, a], minlength=len(pos))
                           - np.bincount(cs.i, w[:, a], minlength=len(pos)))
        pos[rattler] += push[rattler]
    return pk.with_positions(pos)


def _loaded_rattlers(pk: Packing, law):
    """Rattlers (:func:`find_rattlers`) that carry force, and a push for each.

    In a relaxed state such particles hold each other up: a disk pinched between two
    others on a line, or a cluster whose weakest member sits on contacts whose normals
    do not span space.  That is an equilibrium that FIRE can sit on for long (or for
    good), and one that Newton cannot use: its rattlers would carry force, and left
    out they would be squeezed by the backbone.  Each is pushed along the direction
    least restrained by its force-carrying contacts (the last right singular vector
    of their normals), towards the neighbour that it reaches first that way (so that
    it touches it: a third contact can make it part of the backbone), or by 2% of
    its radius if none is near.

    Returns
    -------
    index : ndarray of int
    displacement : ndarray, shape (len(index), d)
        In the length unit of ``pk``.
    """
    d = pk.dim
    cs = detect_contacts(pk, tolerance=0.1)
    fn, _ = _normal_state(law, cs, pk.radii)
    carrying = fn > 0
    rattler = find_rattlers(cs, carrying, d)
    loaded = np.flatnonzero(rattler & (cs.contact_counts(carrying) > 0))
    push = np.zeros((len(loaded), d))
    for k, p in enumerate(loaded):
        mine = (cs.i == p) | (cs.j == p)
        sign = np.where(cs.i == p, 1.0, -1.0)[:, None]  # normals from p
        _, _, vt = np.linalg.svd(np.vstack([cs.normal[mine & carrying], np.zeros((d, d))]))
        v = vt[-1]
        v = v if v[np.flatnonzero(np.abs(v) > 1e-12)[0]] > 0 else -v
        step = 0.02 * pk.radii[p]
        near = np.flatnonzero(mine & ~carrying)
        if near.size:
            along = (sign[near] * cs.normal[near]) @ v  # approach rate along +v
            reach = -cs.overlap[near] / np.maximum(np.abs(along), 1e-3)  # distance to touch
            first = int(np.argmin(reach))
            if reach[first] < 0.05 * pk.radii[p]:
                v = v if along[first] > 0 else -v
                step = reach[first] + 0.002 * pk.radii[p]
        push[k] = step * v
    return loaded, push
