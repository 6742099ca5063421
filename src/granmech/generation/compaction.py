"""Random packings brought to an isotropic confining stress (Table 1 packings).

Protocol (frictionless, as YADE's compaction of the reference data):

1. **Structure.**  Particles are placed at random in a periodic cube (square) and
   relaxed with FIRE (Bitzek et al. 2006) under a *soft harmonic* repulsion in reduced
   units, with the cell size as one more degree of freedom driven by the difference
   between the internal and a small target pressure (a barostat).  The reduced
   pressure is lowered in stages to ``1e-4`` (overlaps ~1e-4 of a diameter), which
   gives a jammed, statistically isotropic structure close to the hard-particle limit.
2. **Confinement.**  FIRE goes on with the *chosen law's* normal force-overlap
   relation at the target stress, and from its state, each time its out-of-balance
   force has halved, the packing is scaled to SI units and solved for exact static
   equilibrium with Newton's method on the particle translations and the symmetric
   cell strain, the stress of Eq. 13 being held at ``P I`` (stress control on every
   cell component).  The tangent is the exact Hessian of the enthalpy: the law's
   normal stiffness (Eq. 4 with k_t = 0: no friction during compaction) plus the
   geometric term of the contact forces, so that Newton converges in a few
   iterations once FIRE has found the contact network.  Each Newton system is solved
   directly.  Up to 6000 unknowns (about 2000 spheres) one SuperLU factorization of
   the whole system does it (1000 spheres: 0.3 s).  Above, the 6 (3 in 2D) strain
   unknowns, which couple to every particle (dense rows that ruin any sparse
   ordering), are eliminated by a Schur complement, and the particle block is
   factorized along a nested dissection of the periodic cell by planes, by a
   multifrontal Cholesky whose fronts are dense LAPACK/BLAS work; a front that is not
   positive definite is eliminated by LU.  Measured on 2 cores, one BLAS thread: 8000
   spheres (23,691 unknowns), 1.8 s a system, where SuperLU took 84 s (and CHOLMOD,
   as cholespy ships it, with the reference BLAS, 13.5 s, and only for a positive
   definite matrix); 3000 spheres, 0.38 s against 5.4 s.  The Hessian at a Newton
   iterate is often indefinite (1 to 6 negative eigenvalues: the geometric term, off
   a stable equilibrium): 14 of the 30 systems of an 8000-sphere generation and 7 of
   18 at 3000, all in tries from FIRE states that then stall; those of the try that
   converges were positive definite.
3. **Rattlers** -- particles with fewer than d+1 force-carrying contacts, found
   recursively -- are excluded from the Newton system and then moved, one by one,
   off any overlap with their cage so that they carry no force.  Rattlers that hold
   each other up in a relaxed state (an unstable equilibrium FIRE can sit on) are
   pushed out sideways and FIRE goes on.

The result is bitwise reproducible for a given seed (a NumPy ``default_rng``; no
threading in the kernels) and number of BLAS threads: OpenBLAS splits a dot product of
more than 10,000 entries (the FIRE force norms of more than ~3300 spheres or 5000 disks)
between its threads, which sums it in another order (the ``granmech`` command runs one).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..contacts import ContactSet, match_pairs
from ..errors import CellTooSmallError, GranmechError, require
from ..laws.base import ContactState
from ..mechanics.assembly import stress
from ..mechanics.kinematics import macro_basis, macro_coordinates
from ..packing import Packing
from ..plausibility import check_packing
from ..runtime.threads import kernel_threads, one_blas_thread
from .feasibility import (MIN_PARTICLES, START_FRACTION, _MIN_CELL_IN_RADII, _check_cell_size, _start_side,
                          check_confinement)
from .confinement import ConfinementResult, _confine, _loaded_rattlers, find_rattlers
from .fire import _ReducedForce, _fire_barostat


#: largest seed of a generated packing, declared once for the command line (--seed) and
#: the run configuration (packing.seed): NumPy's ``default_rng`` takes any non-negative
#: integer, and 2^63 - 1 keeps a seed an int64 in every file that records it
MAX_SEED = 2**63 - 1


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
    require(n >= MIN_PARTICLES, f"a packing needs at least {MIN_PARTICLES} particles, got {n}")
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


# ------------------------------------------------------------------ driver
#: Out-of-balance force (relative to the mean contact force) of the FIRE states from
#: which Newton is tried: from 1e-3 down to 1e-7, halving below 1e-4.
_NEWTON_TRIES = (1e-3, 3e-4) + tuple(1e-4 * 0.5**k for k in range(11))

#: Below this out-of-balance force, a failed try pushes out the rattlers that carry force.
_KICK_BELOW = 3e-5

#: Most FIRE steps with the chosen law between two tries.
_LAW_STEPS = 60000

#: The generation protocols: the frictionless FIRE compaction of the module docstring,
#: and compaction with the law's own friction by the relaxation engine
PROTOCOLS = ("frictionless", "frictional")


@one_blas_thread()
def generate_packing(n: int, dim: int, radii: np.ndarray, law, pressure: float, seed: int = 0,
                     initial_fraction: float | None = None, force_tolerance: float = 1e-9,
                     progress=None, protocol: str = "frictionless", threads: int | None = None) -> ConfinementResult:
    """Random periodic packing compressed isotropically to ``pressure`` under ``law``.

    ``protocol="frictional"`` (:func:`frictional_packing`) compacts with the law's
    friction instead (one-size disks: a random packing, not a crystal).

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
    threads : int, optional
        Threads of the compiled FIRE loop (:class:`granmech.runtime.threads.kernel_threads`;
        default every usable core).  The packing is the same bits on any count.

    Returns
    -------
    ConfinementResult

    Raises
    ------
    GranmechError
        Also for a packing that a reader would refuse
        (:func:`granmech.plausibility.check_packing`: at the high end of the plausible
        pressures a dense 2D packing may come out with a negative void ratio).
    """
    require(protocol in PROTOCOLS, f"unknown generation protocol {protocol!r}; use one of {', '.join(PROTOCOLS)}")
    pool = kernel_threads(threads)  # (checked before any work)
    if progress is not None:  # (at once: the first steps of a large packing take a while)
        progress(f"placing {n} {'disks' if dim == 2 else 'spheres'} ({protocol} compaction)")
    with pool:
        try:
            if protocol == "frictional":
                result = frictional_packing(n, dim, radii, law, pressure, seed, force_tolerance, progress)
            else:
                result = _generate_packing(n, dim, radii, law, pressure, seed, initial_fraction, force_tolerance,
                                           progress)
        except CellTooSmallError:
            # contact detection reports the cell in the reduced units of the relaxation
            # (lengths in mean diameters): say it in metres, with the cause and the fix
            rmax = float(np.max(radii))
            raise GranmechError(
                f"{n} particles are too few for a periodic cell: during the compression the cell became "
                f"narrower than {_MIN_CELL_IN_RADII * rmax:.3g} m, where a particle of radius {rmax:.3g} m would "
                "meet its own periodic image; use more particles") from None
    # what a reader of the packing file would refuse, refused here (the same check)
    check_packing(result.packing, "the generated packing", fix="lower the pressure or stiffen the contacts")
    return result


def _generate_packing(n, dim, radii, law, pressure, seed, initial_fraction, force_tolerance, progress):
    """:func:`generate_packing` (whose errors about the cell are in reduced units)."""
    require(dim in (2, 3), f"dimension must be 2 or 3, got {dim}")
    require(math.isfinite(pressure) and pressure > 0, f"confining pressure must be positive (Pa), got {pressure}")
    radii = np.asarray(radii, dtype=float)
    require(radii.shape == (n,), "radii must have one entry per particle")
    check_confinement(law, pressure, 2.0 * float(np.mean(radii)), dim)
    require(isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and 0 <= seed <= MAX_SEED,
            f"seed must be a whole number from 0 to {MAX_SEED}, got {seed!r}")
    rng = np.random.default_rng(seed)
    radii = rng.permutation(radii)
    unit = 2.0 * radii.mean()
    r_red = radii / unit
    phi0 = initial_fraction or START_FRACTION["frictionless"][dim]
    side = _start_side(r_red, dim, phi0)
    _check_cell_size(n, dim, radii, phi0)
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

    law_force = _ReducedForce(law, radii, unit, f_unit, dim)
    p_law = pressure * unit ** (dim - 1) / f_unit
    # FIRE with the law, trying Newton from the FIRE state each time the out-of-balance
    # force halves (Newton converges in a few iterations once FIRE has found the
    # contact network; a failed try costs a few iterations)
    result = None
    resume = {}
    kicks = 0
    for ftol in _NEWTON_TRIES:
        pos, cell, _, k = _fire_barostat(pos, r_red, cell, p_law, ftol=ftol, max_steps=_LAW_STEPS,
                                         progress=progress, normal_force=law_force, stol=10 * ftol,
                                         resume=resume)
        steps += k
        stage_steps.append(k)
        pk = Packing.create(pos * unit, radii, cell * unit)
        try:
            result = _confine(pk, law, pressure, force_tolerance=force_tolerance, max_iterations=40,
                              progress=progress, patience=7 if ftol > 1e-6 else None)
            break
        except GranmechError:
            pass
        if ftol > _KICK_BELOW:
            continue
        # FIRE has relaxed, and Newton still fails: if under-connected particles hold
        # each other up, push them sideways and let FIRE find another structure
        loaded, push = _loaded_rattlers(pk, law)
        if len(loaded):
            pos[loaded] += push / unit
            resume = {"dt_max": resume["dt_max"]}  # the velocities are dropped
            kicks += len(loaded)
    if result is None:
        raise GranmechError("could not bring the packing to equilibrium at the target stress; "
                            "try another seed or more particles")
    result.info.update({"fire_steps": steps, "fire_stage_steps": stage_steps, "kicked_particles": kicks,
                        "generation_s": time.perf_counter() - t0, "seed": seed})
    return result


# ------------------------------------------------------------------ with friction
def random_loose(n: int, dim: int, radii: np.ndarray, fraction: float, rng: np.random.Generator) -> Packing:
    """Random sequential addition of non-overlapping particles in a periodic square/cube
    at solid ``fraction`` (below the RSA jamming limit, 0.547 in 2D, 0.38 in 3D)."""
    side = _start_side(radii, dim, fraction)
    _check_cell_size(n, dim, radii, fraction)
    order = np.argsort(-radii, kind="stable")  # the large ones first
    pos = np.zeros((n, dim))
    placed = 0
    for attempt in range(200 * n):
        k = order[placed]
        c = rng.uniform(0.0, side, dim)
        if placed:
            delta = pos[order[:placed]] - c
            delta -= side * np.round(delta / side)
            if np.any(np.einsum("ij,ij->i", delta, delta) < (radii[order[:placed]] + radii[k]) ** 2):
                continue
        pos[k] = c
        placed += 1
        if placed == n:
            return Packing.create(pos, radii, np.eye(dim) * side)
    raise GranmechError(f"could not place {n} particles at a solid fraction of {fraction}")


def frictional_packing(n: int, dim: int, radii: np.ndarray, law, pressure: float, seed: int = 0,
                       force_tolerance: float = 1e-9, progress=None) -> ConfinementResult:
    """A packing compacted with the law's own friction to ``pressure``, in exact equilibrium.

    Protocol: random sequential addition at a solid fraction of 0.4 (2D) or 0.3 (3D);
    isotropic compaction and relaxation by the relaxation engine with the frictional
    law (:meth:`~granmech.engines.relaxation.RelaxationSolver.compact`, inertial number
    1e-3); then one Newton increment at ``pressure I`` brings the relaxed state to exact
    static equilibrium (``force_tolerance``) with its tangential forces.  Friction keeps
    touching particles from sliding into a lattice: 276 one-size disks at 15 degrees
    come out random (|psi6| 0.02-0.34, no 5-degree normal bin above 21 %, seeds 0-5),
    looser than a frictionless packing (e 0.23-0.26, Z 2.9-3.2).
    """
    from ..engines.relaxation import RelaxationSolver

    require(dim in (2, 3), f"dimension must be 2 or 3, got {dim}")
    require(math.isfinite(pressure) and pressure > 0, f"confining pressure must be positive (Pa), got {pressure}")
    radii = np.asarray(radii, dtype=float)
    require(radii.shape == (n,), "radii must have one entry per particle")
    friction = float(getattr(law, "friction_coefficient", math.inf))
    require(math.isfinite(friction) and friction > 0,
            f"the frictional protocol compacts with friction: the {law.name} law has none (use a "
            "hertz-mindlin law with a friction angle, and load the packing with any law afterwards)")
    check_confinement(law, pressure, 2.0 * float(np.mean(radii)), dim)
    require(isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and 0 <= seed <= MAX_SEED,
            f"seed must be a whole number from 0 to {MAX_SEED}, got {seed!r}")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    loose = random_loose(n, dim, rng.permutation(radii), START_FRACTION["frictional"][dim], rng)
    engine = RelaxationSolver(law, inertial_number=1e-3)
    relaxed = engine.compact(loose, pressure, progress=progress)
    return _at_pressure(law, relaxed, pressure, force_tolerance,
                        {"protocol": "frictional compaction", "generation_s": time.perf_counter() - t0, "seed": seed})


def _at_pressure(law, start, pressure: float, force_tolerance: float, info: dict) -> ConfinementResult:
    """One Newton increment of ``law`` from the state ``start`` to exact equilibrium at
    ``pressure I``, as a :class:`ConfinementResult` (rattlers: fewer than 2 contacts)."""
    from ..engines.newton import IncrementSolver
    from ..mechanics.system import Control

    dim = start.packing.dim
    _, labels, n_sym = macro_basis(dim)
    newton = IncrementSolver(law, "simulation", tolerance=force_tolerance)
    # The paper's small-strain increment balances the forces on the start's branch
    # vectors: the stress of the end state's own contacts is off by the order of the
    # increment times the stress (1.5e-6 of the pressure for preset A, one size, seed 0).
    # A second increment from the updated geometry leaves round-off.
    ss = start
    for attempt in range(3):
        ss = replace(ss, stress=stress(ss.contacts.branch, ss.contact_state.forces(ss.contacts.normal),
                                       ss.packing.volume))
        gap = pressure * np.eye(dim) - ss.stress
        if attempt and np.abs(gap).max() <= force_tolerance * pressure:
            break
        d_stress = dict(zip(labels[:n_sym], macro_coordinates(gap)[:n_sym]))
        ss, rec = newton.step(ss, Control.stress_path(dim, d_stress))
        if not rec.converged:
            raise GranmechError(f"the compacted packing could not be brought to exact equilibrium under the "
                                f"{law.name} law ({rec.message}); try another seed or more particles")
    st = ss.contact_state
    carrying = ~st.lost
    rattlers = find_rattlers(ss.contacts, carrying, dim, minimum=2)
    forces = np.linalg.norm(st.forces(ss.contacts.normal), axis=1)
    mean_force = float(forces[carrying].mean()) if carrying.any() else 0.0
    return ConfinementResult(ss.packing, ss.contacts, st, rattlers, ss.stress, float(rec.residual * mean_force),
                             mean_force, rec.iterations, info)


def carry_state(law, contacts: ContactSet, radii: np.ndarray, result):
    """The state of ``contacts`` (re-detected on the same particles, e.g. after wrapping
    the positions into the cell) with the tangential forces and sliding flags of
    ``result``: the law's initial state (normal forces from the overlaps) plus the
    history a frictional compaction left.

    ``result`` is a :class:`ConfinementResult`, or a ``(keys, state)`` pair of a
    packing file (keys (C, 2 + d): i, j, shift); pairs are matched by (i, j), which a
    periodic cell that passes the size check makes unique.
    """
    state = law.initial_state(contacts, radii)
    if isinstance(result, ConfinementResult):
        old_i, old_j, old_state = result.contacts.i, result.contacts.j, result.state
    else:
        keys, old_state = result
        old_i, old_j = keys[:, 0], keys[:, 1]
    if len(old_i) == 0 or not np.any(old_state.tangential_force):
        return state
    src = match_pairs(old_i, old_j, contacts.i, contacts.j, contacts.n_particles)
    hit = src >= 0
    ft = state.tangential_force.copy()
    sliding = state.sliding.copy()
    ft[hit] = old_state.tangential_force[src[hit]]
    sliding[hit] = old_state.sliding[src[hit]]
    return ContactState(state.normal_force, ft, sliding, state.lost, state.moment)
