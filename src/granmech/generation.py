"""Random packings brought to an isotropic confining stress (Table 1 packings).

Protocol (frictionless, as YADE's compaction of the reference data):

1. **Structure.**  Particles are placed at random in a periodic cube (square) and
   relaxed with FIRE (Bitzek et al. 2006) under a *soft harmonic* repulsion in reduced
   units, with the cell size as one more degree of freedom driven by the difference
   between the internal and a small target pressure (a barostat).  The reduced
   pressure is lowered in stages to ``1e-4`` (overlaps ~1e-4 of a diameter), which
   gives a jammed, statistically isotropic structure close to the hard-particle limit.
2. **Confinement.**  The packing is scaled to SI units and solved for exact static
   equilibrium under the *chosen law's* normal force-overlap relation with Newton's
   method on the particle translations and the symmetric cell strain, the stress of
   Eq. 13 being held at ``P I`` (stress control on every cell component).  The
   tangent is the law's normal stiffness (Eq. 4 with k_t = 0: no friction during
   compaction).
3. **Rattlers** -- particles with fewer than d+1 force-carrying contacts, found
   recursively -- are excluded from the Newton system and then moved, one by one,
   off any overlap with their cage so that they carry no force.

The result is bitwise reproducible for a given seed (a NumPy ``default_rng``; no
threading in the kernels).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .contacts import ContactSet, candidate_pairs, contacts_from_pairs, detect_contacts
from .errors import GranmechError, require
from .laws import effective_radius
from .laws.base import ContactState
from .mechanics.assembly import assemble, internal_forces, stress
from .mechanics.kinematics import macro_basis, rotation_dofs, strain_tensor
from .packing import Packing

# ------------------------------------------------------------------ radii
def make_radii(n: int, dim: int, diameter: float, size_ratio: float = 1.0,
               small_fraction: float = 0.0, polydispersity: float = 0.0,
               rng: np.random.Generator | None = None) -> np.ndarray:
    """Particle radii (m) of a one-size, two-size or polydisperse assembly.

    Parameters
    ----------
    n : int
        Number of particles.
    diameter : float
        Diameter of the large (or only) particles (m).
    size_ratio : float
        Small/large diameter ratio in (0, 1]; 1 for one size.
    small_fraction : float
        Number fraction of small particles in [0, 1].
    polydispersity : float
        Relative standard deviation of a uniform spread of diameters (0 for none).
    """
    require(n >= 2, f"a packing needs at least 2 particles, got {n}")
    require(diameter > 0 and math.isfinite(diameter), f"diameter must be positive, got {diameter}")
    require(0 < size_ratio <= 1, f"size ratio (small/large) must be in (0, 1], got {size_ratio}")
    require(0 <= small_fraction <= 1, f"small fraction must be in [0, 1], got {small_fraction}")
    require(0 <= polydispersity < 0.5, f"polydispersity must be in [0, 0.5), got {polydispersity}")
    d = np.full(n, diameter)
    n_small = int(round(small_fraction * n))
    d[:n_small] *= size_ratio
    if polydispersity > 0:
        rng = rng or np.random.default_rng(0)
        half = polydispersity * math.sqrt(3.0)
        d *= 1.0 + rng.uniform(-half, half, n)
    return d / 2.0


# ------------------------------------------------------------------ FIRE
def _pair_forces(pos, radii, cell, i, j, normal_force):
    """Central repulsion in a periodic cell (minimum image).

    Returns the net forces (N, d), the virial sum_c l (x) f (d, d) and the number of
    force-carrying pairs.
    """
    inv = np.linalg.inv(cell)
    frac = (pos[j] - pos[i]) @ inv.T
    frac -= np.rint(frac)
    delta = frac @ cell.T
    dist = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    ov = radii[i] + radii[j] - dist
    on = ov > 0
    fn = np.where(on, normal_force(np.maximum(ov, 0.0), i, j), 0.0)
    fvec = (fn / np.where(dist > 0, dist, 1.0))[:, None] * delta  # on j
    force = np.zeros_like(pos)
    n = len(pos)
    for a in range(pos.shape[1]):
        force[:, a] = np.bincount(j, fvec[:, a], minlength=n) - np.bincount(i, fvec[:, a], minlength=n)
    return force, delta.T @ fvec, int(on.sum())


def _harmonic(overlap, i, j):
    return overlap


def _fire_barostat(pos, radii, cell, p_target, ftol, max_steps, progress=None,
                   normal_force=_harmonic, stol=1e-3):
    """FIRE 2.0 relaxation of positions and cell shape at isotropic stress ``p_target``.

    The cell deforms by a symmetric stretch whose generalised force is
    ``V (sigma - p_target I)`` (compression positive), so the whole stress tensor of
    Eq. 13 is driven to ``p_target I``.  Reduced units: lengths in mean diameters,
    forces such that the typical contact stiffness is 1 (``normal_force(overlap, i,
    j)``, harmonic by default).

    Returns
    -------
    pos, cell, stress, steps
    """
    n, d = pos.shape
    rmax = radii.max()
    skin = 0.3 * rmax
    dt, dt_max, dt_min = 0.05, 0.5, 1e-4
    alpha0, alpha, f_inc, f_dec, f_alpha, n_min = 0.1, 0.1, 1.1, 0.5, 0.99, 5
    mass_cell = float(n)
    sq = math.sqrt(mass_cell)
    weight = np.ones((d, d))  # off-diagonal strain-rate entries appear twice in the power
    v = np.zeros_like(pos)
    v_cell = np.zeros((d, d))
    since_neg = 0
    ref_pos, ref_cell = None, None
    sig = np.zeros((d, d))
    target = p_target * np.eye(d)
    for step in range(max_steps):
        if (ref_pos is None or np.max(np.abs(pos - ref_pos)) > 0.4 * skin
                or np.abs(cell - ref_cell).max() > 0.02 * np.abs(ref_cell).max()):
            pk = Packing.create(pos, radii, cell)
            pos = pk.positions
            i, j, _ = candidate_pairs(pk, 2 * rmax + skin)
            ref_pos, ref_cell = pos.copy(), cell.copy()
        force, virial, n_on = _pair_forces(pos, radii, cell, i, j, normal_force)
        vol = abs(np.linalg.det(cell))
        sig = virial / vol
        f_cell = vol * (0.5 * (sig + sig.T) - target) / sq
        fmax = np.abs(force).max()
        mean_f = np.trace(virial) / max(n_on, 1) / (2 * radii.mean())
        if (n_on > 0 and fmax <= ftol * max(mean_f, 1e-300)
                and np.abs(sig - target).max() <= stol * p_target):
            return pos, cell, sig, step
        power = float(np.sum(force * v) + np.sum(weight * f_cell * v_cell))
        if power > 0:
            since_neg += 1
            if since_neg > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            since_neg = 0
            dt = max(dt * f_dec, dt_min)
            alpha = alpha0
            pos = pos - 0.5 * dt * v
            v[:] = 0.0
            v_cell[:] = 0.0
        v = v + dt * force
        v_cell = v_cell + dt * f_cell
        vnorm = math.sqrt(float(np.sum(v * v) + np.sum(v_cell * v_cell)))
        fnorm = math.sqrt(float(np.sum(force * force) + np.sum(f_cell * f_cell)))
        if fnorm > 0:
            v = (1 - alpha) * v + alpha * force * (vnorm / fnorm)
            v_cell = (1 - alpha) * v_cell + alpha * f_cell * (vnorm / fnorm)
        pos = pos + dt * v
        stretch = np.clip(dt * v_cell / sq, -0.01, 0.01)
        grad = np.eye(d) + stretch
        pos = pos @ grad.T
        cell = grad @ cell
        if progress is not None and step % 5000 == 0 and step:
            progress(f"structure: step {step}, reduced pressure {np.trace(sig) / d:.3e}")
    return pos, cell, sig, max_steps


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


def find_rattlers(contacts: ContactSet, carrying: np.ndarray, dim: int) -> np.ndarray:
    """Boolean mask of rattlers: fewer than d+1 force-carrying contacts, recursively.

    Parameters
    ----------
    contacts : ContactSet
    carrying : ndarray of bool, shape (C,)
        Contacts that carry force.
    """
    n = contacts.n_particles
    rattler = np.zeros(n, dtype=bool)
    active = carrying.copy()
    while True:
        counts = contacts.contact_counts(active)
        new = (counts < dim + 1) & ~rattler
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


def confine(packing: Packing, law, pressure: float, force_tolerance: float = 1e-9,
            max_iterations: int = 200, progress=None) -> ConfinementResult:
    """Bring a periodic packing to equilibrium at isotropic stress ``pressure`` (Pa).

    Newton on the translations of the non-rattlers and the symmetric cell strain with
    sigma (Eq. 13) = pressure * I, using the law's frictionless normal force.

    Returns
    -------
    ConfinementResult

    Raises
    ------
    GranmechError
        If the packing cannot be brought to equilibrium (not jammed, or diverges).
    """
    require(packing.periodic, "confinement needs a periodic cell")
    require(pressure > 0 and math.isfinite(pressure), f"confining pressure must be positive, got {pressure}")
    d = packing.dim
    n = packing.n_particles
    nd = d + rotation_dofs(d)
    basis, _, n_sym = macro_basis(d)
    target = np.zeros(d * d)
    target[:d] = pressure
    cutoff_factor = 1.02
    pk = packing
    history = []
    for it in range(max_iterations):
        i, j, s = candidate_pairs(pk, 2 * pk.radii.max() * cutoff_factor)
        cs = contacts_from_pairs(pk, i, j, s, keep_all=True)
        cs = cs.subset(cs.overlap > -0.01 * (pk.radii[cs.i] + pk.radii[cs.j]))
        fn, kn = _normal_state(law, cs, pk.radii)
        carrying = fn > 0
        if it == 0:  # the rattler set is frozen during the Newton iterations
            rattler = find_rattlers(cs, carrying, d)
        # rattlers are left out of the system (and settled afterwards): their contacts
        # must not load the backbone
        with_rattler = rattler[cs.i] | rattler[cs.j]
        fn = np.where(with_rattler, 0.0, fn)
        kn = np.where(with_rattler, 0.0, kn)
        carrying &= ~with_rattler
        forces = fn[:, None] * cs.normal
        r_q, r_e = internal_forces(cs, forces, pk.volume)
        free_particles = np.flatnonzero(~rattler)
        if len(free_particles) < d + 1:
            raise GranmechError("packing is not jammed at this pressure: every particle is a rattler; "
                                "increase the pressure or the initial density")
        unbalanced = -r_q.reshape(n, nd)[:, :d]
        unbalanced[rattler] = 0.0
        fmean = float(fn[carrying].mean()) if carrying.any() else 0.0
        fmax = float(np.abs(unbalanced).max())
        sig = stress(cs.branch, forces, pk.volume)
        serr = float(np.abs(sig - pressure * np.eye(d)).max() / pressure)
        history.append((fmax / max(fmean, 1e-300), serr))
        if progress is not None:
            progress(f"confinement: iteration {it}, unbalanced/mean force {history[-1][0]:.2e}, stress error {serr:.2e}")
        if fmax <= force_tolerance * fmean and serr <= force_tolerance:
            break
        # linear system on translations of free particles (one fixed) + sym strain
        kc = kn[:, None, None] * cs.normal[:, :, None] * cs.normal[:, None, :]
        asm = assemble(cs, kc, pk.volume)
        tdofs = (free_particles[1:, None] * nd + np.arange(d)).ravel()
        kqq = asm.particle[tdofs][:, tdofs]
        kqe = asm.coupling[tdofs][:, :n_sym]
        kee = asm.macro[:n_sym, :n_sym]
        reg = 1e-10 * (kqq.diagonal().mean() if kqq.shape[0] else 1.0)
        mat = sp.bmat([[kqq + reg * sp.identity(kqq.shape[0]), sp.csr_matrix(kqe)],
                       [sp.csr_matrix(kqe.T), sp.csr_matrix(kee)]], format="csc")
        rhs = np.concatenate([-r_q[tdofs], pk.volume * target[:n_sym] - r_e[:n_sym]])
        sol = spla.spsolve(mat, rhs)
        if not np.all(np.isfinite(sol)):
            raise GranmechError("confinement diverged: singular stiffness (packing not jammed?)")
        du = np.zeros((n, d))
        du[free_particles[1:]] = sol[:len(tdofs)].reshape(-1, d)
        e = np.zeros(d * d)
        e[:n_sym] = sol[len(tdofs):]
        eps = strain_tensor(e, d)
        # limit the step: no particle moves more than 1% of the smallest radius per iteration
        scale = 1.0
        max_move = max(np.abs(du).max(), np.abs(eps).max() * np.abs(pk.cell).max())
        limit = 0.01 * pk.radii.min()
        if max_move > limit:
            scale = limit / max_move
        pk = pk.deformed(np.eye(d) - scale * eps, scale * du)
    else:
        raise GranmechError(f"confinement did not converge in {max_iterations} Newton iterations "
                            f"(last unbalanced/mean force {history[-1][0]:.2e})")
    pk = _settle_rattlers(pk, law, rattler, progress)
    contacts = detect_contacts(pk)
    fn, _ = _normal_state(law, contacts, pk.radii)
    carrying = fn > 0
    rattler = find_rattlers(contacts, carrying, d)
    forces = fn[:, None] * contacts.normal
    r_q, _ = internal_forces(contacts, forces, pk.volume)
    unbalanced = np.abs(r_q.reshape(n, nd)[:, :d]).max(axis=1)
    sig = stress(contacts.branch, forces, pk.volume)
    state = law.initial_state(contacts, pk.radii)
    fmean = float(fn[carrying].mean())
    return ConfinementResult(pk.wrapped(), contacts, state, rattler, sig, float(unbalanced.max()), fmean,
                             len(history), {"history": history})


def _settle_rattlers(pk: Packing, law, rattler: np.ndarray, progress=None) -> Packing:
    """Move each rattler off the overlaps with its (fixed) neighbours."""
    if not rattler.any():
        return pk
    d = pk.dim
    pos = pk.positions.copy()
    for sweep in range(100):
        cs = detect_contacts(pk.with_positions(pos), tolerance=0.0)
        involved = rattler[cs.i] | rattler[cs.j]
        cs = cs.subset(involved & (cs.overlap > 0))
        if cs.n_contacts == 0:
            break
        # push each rattler along its net overlap vector (geometric, law independent)
        push = np.zeros_like(pos)
        w = (cs.overlap * 0.55)[:, None] * cs.normal
        for a in range(d):
            push[:, a] += np.bincount(cs.j, w[:, a], minlength=len(pos)) - np.bincount(cs.i, w[:, a], minlength=len(pos))
        pos[rattler] += push[rattler]
    return pk.with_positions(pos)


# ------------------------------------------------------------------ driver
def generate_packing(n: int, dim: int, radii: np.ndarray, law, pressure: float, seed: int = 0,
                     initial_fraction: float | None = None, force_tolerance: float = 1e-9,
                     progress=None) -> ConfinementResult:
    """Random periodic packing compressed isotropically to ``pressure`` under ``law``.

    Parameters
    ----------
    n : int
    dim : int
        2 (disks) or 3 (spheres).
    radii : ndarray, shape (n,)
        Radii (m); shuffled with the seed.
    law : contact law
        Its frictionless normal force-overlap relation is used.
    pressure : float
        Confining stress (Pa).
    seed : int
        Same seed, same packing (bit for bit).

    Returns
    -------
    ConfinementResult
    """
    require(dim in (2, 3), f"dimension must be 2 or 3, got {dim}")
    radii = np.asarray(radii, dtype=float)
    require(radii.shape == (n,), "radii must have one entry per particle")
    rng = np.random.default_rng(seed)
    radii = rng.permutation(radii)
    unit = 2.0 * radii.mean()
    r_red = radii / unit
    phi0 = initial_fraction or (0.88 if dim == 2 else 0.68)
    solid = np.sum(np.pi * r_red**2) if dim == 2 else np.sum(4.0 / 3.0 * np.pi * r_red**3)
    side = (solid / phi0) ** (1.0 / dim)
    cell = np.eye(dim) * side
    pos = rng.uniform(0.0, side, size=(n, dim))
    t0 = time.perf_counter()
    steps = 0
    stage_steps = []
    for p_red in (1e-2, 1e-3, 1e-4):
        pos, cell, _, k = _fire_barostat(pos, r_red, cell, p_red, ftol=1e-3, max_steps=40000,
                                         progress=progress, stol=1e-2)
        steps += k
        stage_steps.append(k)
    # the chosen law, in reduced units (force unit: k_ref * unit)
    fn_ref = pressure * unit ** (dim - 1)
    r_all = np.full(1, unit / 2.0)
    k_ref = float(law.normal_stiffness(np.array([fn_ref]), r_all, dim)[0])
    f_unit = k_ref * unit

    def law_force(overlap, i, j):
        r = effective_radius(radii[i], radii[j])
        return law.normal_force(overlap * unit, r, dim) / f_unit

    p_law = pressure * unit ** (dim - 1) / f_unit
    # FIRE with the law until Newton converges from the FIRE state (tighter each try)
    result = None
    for ftol in (1e-4, 1e-5, 1e-6, 1e-7):
        pos, cell, _, k = _fire_barostat(pos, r_red, cell, p_law, ftol=ftol, max_steps=200000,
                                         progress=progress, normal_force=law_force, stol=10 * ftol)
        steps += k
        stage_steps.append(k)
        pk = Packing.create(pos * unit, radii, cell * unit)
        try:
            result = confine(pk, law, pressure, force_tolerance=force_tolerance, progress=progress,
                             max_iterations=40)
            break
        except GranmechError:
            continue
    if result is None:
        raise GranmechError("could not bring the packing to equilibrium at the target stress; "
                            "try another seed or more particles")
    result.info.update({"fire_steps": steps, "fire_stage_steps": stage_steps,
                        "generation_s": time.perf_counter() - t0, "seed": seed})
    return result
