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
from dataclasses import dataclass, field, replace

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import kernels as _kernels
from ..contacts import ContactSet, candidate_pairs, contacts_from_pairs, detect_contacts, match_pairs
from ..errors import CellTooSmallError, GranmechError, require
from ..runtime.interrupts import check as check_interrupt, compiled
from ..laws import effective_radius
from ..laws.base import ContactState
from ..mechanics import dissection as _dissect
from ..mechanics.assembly import internal_forces, stress
from ..mechanics.kinematics import macro_basis, macro_coordinates, rotation_dofs, strain_tensor
from ..packing import Packing
from ..plausibility import check_packing
from ..runtime.threads import kernel_threads, one_blas_thread

#: largest seed of a generated packing, declared once for the command line (--seed) and
#: the run configuration (packing.seed): NumPy's ``default_rng`` takes any non-negative
#: integer, and 2^63 - 1 keeps a seed an int64 in every file that records it
MAX_SEED = 2**63 - 1

#: fewest particles of any packing (:func:`make_radii`, ``granmech pack --n``); a
#: periodic cell needs more, how many depends on the sizes: :func:`minimum_particles`
MIN_PARTICLES = 2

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


# ------------------------------------------------------------------ FIRE
class _ReducedForce:
    """A normal force-overlap relation in the reduced units of the FIRE relaxation.

    ``pairs(i, j)`` (called at each neighbour-list rebuild) returns the function that
    maps the overlaps of all the pairs of that list, clamped to a tiny positive value
    (the caller zeroes the separated pairs), to their normal forces.  ``law=None`` is
    the soft harmonic repulsion ``f = overlap``; a law is evaluated by a closed form
    where one is known (checked against ``law.normal_force`` to 1e-12; the law itself
    otherwise).  FIRE only needs a close approximation of the law: the exact law is
    solved by Newton afterwards.
    """

    def __init__(self, law=None, radii=None, unit=1.0, f_unit=1.0, dim=2):
        self.law, self.radii, self.unit, self.f_unit, self.dim = law, radii, unit, f_unit, dim
        self.kind = "harmonic" if law is None else "generic"
        if law is None:
            return
        from ..laws import HertzMindlin, LinearBonded

        if type(law) is LinearBonded:
            self.kind = "linear"
            self.scale = law.kn * unit / f_unit
        elif type(law) is HertzMindlin and dim == 2:
            # f = (2 / c) delta / L with L - ln L = ln(2 r / delta) (the Lambert-W
            # inversion of the law, solved by Newton in real arithmetic)
            self.kind = "disk-hertz"
            self.scale = 2.0 / law._disk_compliance_scale() * unit / f_unit
        elif type(law) is HertzMindlin and dim == 3:
            self.kind = "sphere-hertz"
            self.scale = 4.0 / 3.0 * law.contact_modulus * unit**1.5 / f_unit
        if self.kind != "generic" and not self._agrees():
            self.kind = "generic"

    def _agrees(self) -> bool:
        """The closed form matches ``law.normal_force`` (relative 1e-12) on a range of
        overlaps, from 1e-10 to 1e-2 of the diameter."""
        r = self.radii
        ii = np.arange(len(r))
        jj = np.roll(ii, 1)
        r_eff = effective_radius(r[ii], r[jj])
        ov = np.geomspace(1e-10, 1e-2, len(r)) * 2.0 * r_eff / self.unit
        fast = self.pairs(ii, jj, accurate=True)(ov)
        ref = self.law.normal_force(ov * self.unit, r_eff, self.dim) / self.f_unit
        return bool(np.all(np.abs(fast - ref) <= 1e-12 * np.abs(ref)))

    def pairs(self, i, j, accurate: bool = False):
        kind = self.kind
        if kind == "harmonic":
            return lambda ov: ov
        if kind == "linear":
            scale = self.scale
            return lambda ov: scale * ov
        r_eff = effective_radius(self.radii[i], self.radii[j])
        if kind == "sphere-hertz":
            pre = self.scale * np.sqrt(0.5 * r_eff)
            return lambda ov: pre * (ov * np.sqrt(ov))
        if kind == "disk-hertz":
            two_r = 2.0 * r_eff / self.unit
            scale = self.scale
            memory = []  # L of the previous call: a warm start for one Newton step

            def disk(ov):
                u = np.log(two_r / ov)
                if u.min() < 4.0:  # overlap > 2% of the diameter: never in practice
                    return self._generic(r_eff, ov)
                if accurate or not memory:
                    lu = np.log(u)
                    big_l = u + lu + lu / u  # asymptotic start (relative error < 2e-3)
                    # Newton: two steps leave < 1e-13 (relative), three < 3e-16
                    for _ in range(2 if u.min() >= 6.0 else 3):
                        big_l -= big_l * (big_l - np.log(big_l) - u) / (big_l - 1.0)
                    if not accurate:
                        memory.append(big_l)
                else:
                    # one Newton step from the previous L: the error e of the start
                    # becomes ~e^2 / (2 L^2), so L is exact once the overlaps settle
                    # (the state FIRE stops at); meanwhile the force is within the
                    # square of its relative change in a step
                    big_l = memory[0]
                    big_l -= big_l * (big_l - np.log(big_l) - u) / (big_l - 1.0)
                return scale * ov / big_l

            return disk
        return lambda ov: self._generic(r_eff, ov)

    def compiled(self, i, j):
        """``(kind, scale, pre)`` of :func:`generation_kernels.pair_forces` for the pairs
        ``(i, j)``: the same numbers as :meth:`pairs`, or ``kind = -1`` for a law the
        kernels do not evaluate (the 2D Hertz-Mindlin law, whose logarithms NumPy takes,
        and a generic law: :meth:`pairs` gives their forces)."""
        none = np.zeros(0)
        if self.kind == "harmonic":
            return _kernels.HARMONIC, 0.0, none
        if self.kind == "linear":
            return _kernels.LINEAR, float(self.scale), none
        if self.kind == "sphere-hertz":
            r_eff = effective_radius(self.radii[i], self.radii[j])
            return _kernels.SPHERE_HERTZ, 0.0, np.ascontiguousarray(self.scale * np.sqrt(0.5 * r_eff), dtype=float)
        return -1, 0.0, none

    def _generic(self, r_eff, ov):
        return self.law.normal_force(ov * self.unit, r_eff, self.dim) / self.f_unit


_HARMONIC = _ReducedForce()


#: FIRE parameters (reduced units: unit masses, contact stiffness ~1): the initial
#: and largest time steps (the largest with the harmonic repulsion, which sets the
#: structure, and the first one tried with the chosen law, lowered as needed), the
#: mixing alpha and its decay, the steps of positive power before dt grows, and the
#: mass of the cell dof per particle.
_FIRE = {"dt0": 0.05, "dt_max": 0.5, "law_dt_max": 0.7, "alpha0": 0.1, "f_alpha": 0.99,
         "n_min": 5, "mass_cell": 1.0}


def _det(m, d):
    """Determinant of a d x d matrix given as a flat list (d = 2 or 3)."""
    if d == 2:
        return m[0] * m[3] - m[1] * m[2]
    return (m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
            + m[2] * (m[3] * m[7] - m[4] * m[6]))


def _image_table(shift):
    """``np.unique(shift, axis=0, return_inverse=True)`` for the integer image shifts of a
    neighbour list (N, d): the distinct rows in lexicographic order and the row of each.

    One integer key per row, ordered like the rows (mixed radix over the range of each
    component), counted with ``np.bincount``: the same arrays as ``np.unique``, whose
    sort of rows as records took 60 ms of every rebuild of an 8000-sphere list.
    """
    shift = np.asarray(shift)
    n_rows, d = shift.shape
    if n_rows == 0:
        return np.zeros((0, d), dtype=shift.dtype), np.zeros(0, dtype=np.intp)
    low = shift.min(axis=0)
    span = shift.max(axis=0) - low + 1
    radix = np.ones(d, dtype=np.int64)  # the weight of each component in the key
    for a in range(d - 2, -1, -1):
        radix[a] = radix[a + 1] * span[a + 1]
    size = int(radix[0] * span[0])
    if size > 1 << 20:  # (never for the shifts of a neighbour list: entries -2..2)
        images, image_of = np.unique(shift, axis=0, return_inverse=True)
        return images, image_of.ravel()
    key = _kernels.image_keys(shift, low, radix)
    present = np.bincount(key, minlength=size) > 0
    codes = np.flatnonzero(present)
    image_of = (np.cumsum(present) - 1)[key].astype(np.intp)
    images = np.empty((len(codes), d), dtype=shift.dtype)
    for a in range(d):
        images[:, a] = codes // radix[a] % span[a] + low[a]
    return images, image_of


def _fire_barostat(*args, **kwargs):
    """:func:`_fire_steps`, with Ctrl-C noticed between its steps, never inside a
    compiled call (:mod:`granmech.runtime.interrupts`)."""
    with compiled():
        return _fire_steps(*args, **kwargs)


def _fire_steps(pos, radii, cell, p_target, ftol, max_steps, progress=None,
                normal_force=_HARMONIC, stol=1e-3, resume=None):
    """FIRE 2.0 relaxation of positions and cell shape at isotropic stress ``p_target``.

    The cell deforms by a symmetric stretch whose generalised force is
    ``V (sigma - p_target I)`` (compression positive), so the whole stress tensor of
    Eq. 13 is driven to ``p_target I``.  Reduced units: lengths in mean diameters,
    forces such that the typical contact stiffness is 1 (``normal_force``, a
    :class:`_ReducedForce`, harmonic by default).

    The pairs of a neighbour list keep the periodic image they had at its rebuild
    (their centres move less than the skin between rebuilds), so a step is one pass
    over the pairs and one gather of the net forces, with no matrix inverse: the
    coordinates, the cell vectors and the image offsets are the columns of one (d, M)
    array that each step's stretch maps at once.  Particle and cell dofs share one
    state vector.  The steps between two rebuilds run in compiled chunks
    (:func:`granmech.generation.kernels.fire_run`, parallel on the threads of
    :class:`granmech.runtime.threads.kernel_threads`; this function rebuilds the lists, reports
    progress and notices Ctrl-C between chunks), with the floating-point operations of
    the NumPy formulation they replaced in the same order -- the net forces summed as
    ``np.bincount`` sums them, the virial, the dot products and the cell map as
    OpenBLAS's Haswell kernels sum them -- so the relaxation is bit for bit what it was
    on the development machine, and the same on any number of threads.  (The 2D
    Hertz-Mindlin law and a generic law are evaluated here, in NumPy, once a step.)

    ``resume`` (a dict, filled on return) carries the velocities and the FIRE
    parameters over to a next call that continues from the returned state.

    Returns
    -------
    pos, cell, stress, steps
    """
    n, d = pos.shape
    nd = n * d
    dd = d * d
    rmax = radii.max()
    skin = 0.3 * rmax
    two_rmean = 2.0 * radii.mean()
    harmonic = normal_force.kind == "harmonic"
    # with the chosen law, a larger time step is tried, and lowered by 10% whenever
    # FIRE restarts (power <= 0) more than 20 times in 400 steps: the signature of a
    # step beyond the stability limit of the stiffest contacts (a stable relaxation
    # restarts some 25 times in 20,000 steps)
    dt, dt_max, dt_min = _FIRE["dt0"], _FIRE["dt_max" if harmonic else "law_dt_max"], 1e-4
    alpha0, f_inc, f_dec, f_alpha, n_min = _FIRE["alpha0"], 1.1, 0.5, _FIRE["f_alpha"], _FIRE["n_min"]
    alpha = alpha0
    mass_cell = _FIRE["mass_cell"] * n
    sq = math.sqrt(mass_cell)
    cell = np.array(cell, dtype=float)
    state_v = np.zeros(nd + dd)  # particle velocities (d, N), then the cell's
    since_neg = 0
    if resume:
        dt_max = resume.get("dt_max", dt_max)
        if "v" in resume:
            state_v, dt, alpha, since_neg = resume["v"].copy(), resume["dt"], resume["alpha"], resume["since_neg"]
    if max_steps <= 0:
        return np.array(pos, dtype=float), cell, np.full((d, d), np.nan), 0
    max_move = 0.4 * skin
    state_f = np.zeros(nd + dd)  # net forces (d, N), then the cell's generalised forces
    # the FIRE scalars and counters that go on from chunk to chunk (kernels.F_*, I_*)
    fs = np.zeros(_kernels.F_S_ERR + dd)
    fs[[_kernels.F_DT, _kernels.F_DT_MAX, _kernels.F_ALPHA]] = dt, dt_max, alpha
    ints = np.zeros(5, dtype=np.int64)
    ints[_kernels.I_SINCE_NEG] = since_neg
    restarts = np.zeros(_kernels.N_RESTARTS, dtype=np.int64)
    moves = np.empty(-(-n // _kernels._MOVE_BLOCK))
    xt = np.ascontiguousarray(pos.T, dtype=float)  # (d, N)
    cols = None
    next_report = time.perf_counter() + 1.0
    pool = numba.get_num_threads()  # (the caller's: generate_packing(threads=))
    limit = 8  # steps a chunk: doubled or halved towards 0.05-0.2 s a call
    code = _kernels.REBUILD
    while True:
        check_interrupt()
        if code == _kernels.REBUILD:
            # a new neighbour list (at the first step: of the given cell)
            cell = np.array(cols[:, n:n + d]) if cols is not None else cell
            pk = Packing.create(xt.T, radii, cell)
            i, j, shift = candidate_pairs(pk, 2 * rmax + skin)
            n_pairs = len(i)
            images, image_of = _image_table(shift)
            image_col = n + d + image_of
            cols = np.concatenate([pk.positions.T, cell, cell @ images.T.astype(float)], axis=1)
            xt = cols[:, :n]
            rsum = radii[i] + radii[j]
            kind, scale, pre = normal_force.compiled(i, j)
            if kind < 0:
                pair_force = normal_force.pairs(i, j)
            blocks = _kernels.gemm_blocks(n_pairs)
            vpart = np.empty((len(blocks) - 1, dd))
            counts = np.empty(len(blocks) - 1, dtype=np.int64)
            lists = _kernels.pair_lists(i, j, n)
            fvec = np.empty((d, n_pairs))  # force / |l| times l, on j
            if kind < 0:  # (the law's forces from NumPy: the geometry is kept for them)
                delta, dist, ov, coef = np.empty((d, n_pairs)), np.empty(n_pairs), np.empty(n_pairs), np.empty(n_pairs)
            else:
                delta, dist, ov, coef = np.empty((d, 0)), np.empty(0), np.empty(0), np.empty(0)
            ref_x, ref_cell = xt.copy(), cell.copy()
            fs[_kernels.F_REF_SIZE] = float(np.abs(cell).max())
            fs[_kernels.F_VOL] = abs(float(np.linalg.det(cell)))
            fs[_kernels.F_MOVED] = fs[_kernels.F_STRAINED] = 0.0
        elif code == _kernels.NEED_FORCES:
            coef[:] = pair_force(np.maximum(ov, 1e-300))
        start = time.perf_counter()
        # at most one thread per PARALLEL_FROM pairs (as the relaxation engine's loops)
        with kernel_threads(max(1, min(pool, n_pairs // _kernels.PARALLEL_FROM))):
            code = _kernels.fire_run(cols, n, i, j, image_col, rsum, kind, scale, pre, coef, delta, dist, ov, fvec,
                                     blocks, vpart, counts, *lists, state_v, state_f, ref_x, ref_cell, moves,
                                     restarts, fs, ints, p_target, ftol, stol, max_steps, harmonic, sq, two_rmean,
                                     max_move, dt_min, alpha0, f_inc, f_dec, f_alpha, n_min, limit,
                                     n_pairs >= _kernels.PARALLEL_FROM)
        if code == _kernels.CONVERGED or code == _kernels.MAX_STEPS:
            break
        if code == _kernels.CHUNK:
            took = time.perf_counter() - start
            limit = limit * 2 if took < 0.05 else (max(1, limit // 2) if took > 0.2 else limit)
        # (also between a rebuild's chunks: a compaction far from jamming rebuilds often)
        if progress is not None and time.perf_counter() >= next_report:  # (every second)
            next_report = time.perf_counter() + 1.0
            s_err = fs[_kernels.F_S_ERR:]
            progress(f"structure: step {int(ints[_kernels.I_STEP]) - 1}, reduced pressure "
                     f"{p_target + sum(s_err[a * d + a] for a in range(d)) / d:.3e}")
    sig = fs[_kernels.F_S_ERR:].reshape(d, d) + p_target * np.eye(d)
    if resume is not None:
        resume.update(v=state_v, dt=float(fs[_kernels.F_DT]), alpha=float(fs[_kernels.F_ALPHA]),
                      since_neg=int(ints[_kernels.I_SINCE_NEG]), dt_max=float(fs[_kernels.F_DT_MAX]))
    return np.ascontiguousarray(cols[:, :n].T), np.array(cols[:, n:n + d]), sig, int(ints[_kernels.I_STEP])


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
    mat : sparse matrix, shape (nq + n_sym, nq + n_sym)
        Symmetric (to round-off: its symmetric part is factorized).
    rhs : ndarray, shape (nq + n_sym,)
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


# ------------------------------------------------------------------ driver
#: Out-of-balance force (relative to the mean contact force) of the FIRE states from
#: which Newton is tried: from 1e-3 down to 1e-7, halving below 1e-4.
_NEWTON_TRIES = (1e-3, 3e-4) + tuple(1e-4 * 0.5**k for k in range(11))
#: Below this out-of-balance force, a failed try pushes out the rattlers that carry force.
_KICK_BELOW = 3e-5
#: Most FIRE steps with the chosen law between two tries.
_LAW_STEPS = 60000


# ------------------------------------------------------------------ pressure vs stiffness
#: The plausible range of the overlap scale delta/d (see :func:`overlap_scale`) a
#: confining pressure gives, checked before generating.
#:
#: * Upper, 0.1: an overlap of a tenth of the diameter is far outside the small-overlap
#:   premise of both laws (Hertz needs delta << R; the bonded law's branch vectors are
#:   taken as the radii sums).  The brief of this check suggested ~5 %; 10 % keeps the
#:   paper's stiffest case -- packings A/B with the bonded law, P/k_n = 0.99 % (measured
#:   mean overlap 0.80 % of the diameter) -- a factor 10 inside, not 5.
#: * Lower, 1e-6: measured, generation fails below it (80 disks or 60 spheres, each
#:   law: fine at delta/d = 3e-6, "could not bring the packing to equilibrium" after 6-60
#:   s at 1e-6 and below): the overlaps are then within 1e-9 -- the force tolerance of
#:   the equilibrium -- of the round-off of the positions (2.2e-16 times the cell side,
#:   ~10 diameters), so the contact forces are numerically meaningless.  The paper's
#:   softest cases sit 24x and 30x above it: packing C with the bonded law (P d/k_n =
#:   2.4e-5) and A/B with Hertz-Mindlin (3.0e-5).
#:
#: The paper's presets against (low, high): A/B bonded 9.9e-3 (9900x, 10x), C bonded
#: 2.4e-5 (24x, 4200x), A/B Hertz-Mindlin 3.0e-5 (30x, 3300x), C Hertz-Mindlin 1.5e-4
#: (150x, 650x); the tests' packings are these parameters with other particle counts.
OVERLAP_SCALE_RANGE = (1e-6, 0.1)


def overlap_scale(law, pressure: float, diameter: float, dim: int) -> float:
    """Rough mean overlap / diameter of contacts confined at ``pressure`` (Pa).

    A contact carries about ``f = P d`` (2D, per unit thickness) or ``P d^2`` (3D):

    * bonded: ``delta/d = P/k_n`` in 2D (k_n per unit thickness, Pa), ``P d/k_n`` in 3D;
    * Hertz-Mindlin, 3D: ``(P/E*)^(2/3)`` with ``E* = G/(1-nu)``; 2D: the law's own
      ``delta/d = -x ln x`` with ``x = P/(pi E*)`` (``inf`` past its branch point).

    Within a factor 1.3 of the measured mean overlaps of the paper's presets (and
    within 4 in 2D Hertz-Mindlin of the plain ``P/E*``).
    """
    if law.name == "bonded":
        return float(pressure / law.kn * (1.0 if dim == 2 else diameter))
    e_star = law.contact_modulus
    if dim == 3:
        return float((pressure / e_star) ** (2.0 / 3.0))
    x = pressure / (math.pi * e_star)
    return float(-x * math.log(x)) if x < 1.0 / math.e else math.inf


def _law_text(law, dim: int) -> str:
    if law.name == "bonded":
        return f"kn = {law.kn:.4g} N/m" + (" per metre of thickness" if dim == 2 else "")
    return f"G = {law.shear_modulus:.4g} Pa, nu = {law.poisson_ratio:g} (E* = {law.contact_modulus:.4g} Pa)"


def check_confinement(law, pressure: float, diameter: float, dim: int, what: str = "a confining pressure of") -> None:
    """Refuse a pressure that the contact stiffness makes implausible (see
    :data:`OVERLAP_SCALE_RANGE`), in one line with the numbers and the fix.

    Raises
    ------
    GranmechError
    """
    scale = overlap_scale(law, pressure, diameter, dim)
    low, high = OVERLAP_SCALE_RANGE
    if low <= scale <= high:
        return
    given = f"{what} {pressure:.4g} Pa"
    amount = f"~{100 * scale:.3g} %" if math.isfinite(scale) else "more than a third"
    if scale > high:
        raise GranmechError(f"{given} would overlap the particles by {amount} of their diameter with "
                            f"{_law_text(law, dim)} (at most {100 * high:g} % is plausible): lower the pressure "
                            "or stiffen the contacts")
    raise GranmechError(f"{given} would overlap the particles by only {scale:.2g} of their diameter with "
                        f"{_law_text(law, dim)}: below {low:g} the contact forces are lost in the round-off of "
                        "the positions; raise the pressure or soften the contacts")


#: The neighbour lists of the FIRE relaxation reach 2.3 largest radii (contact plus
#: skin); a periodic cell must be more than twice that across

_MIN_CELL_IN_RADII = 2.0 * (2.0 + 0.3)

#: solid fraction of the random start, by protocol and dimension: the overlapping
#: start of the frictionless FIRE compaction (unless the caller gives one) and the
#: random sequential addition of the frictional protocol
START_FRACTION = {"frictionless": {2: 0.88, 3: 0.68}, "frictional": {2: 0.4, 3: 0.3}}


def _start_side(radii: np.ndarray, dim: int, fraction: float) -> float:
    """Edge (in the units of ``radii``) of the square/cube that holds the particles at
    solid ``fraction``."""
    solid = np.sum(np.pi * radii**2) if dim == 2 else np.sum(4.0 / 3.0 * np.pi * radii**3)
    return float((solid / fraction) ** (1.0 / dim))


def _cell_admits(radii: np.ndarray, dim: int, fraction: float) -> bool:
    return _start_side(radii, dim, fraction) > _MIN_CELL_IN_RADII * float(np.max(radii))


def minimum_particles(dim: int, radii_of, initial_fraction: float | None = None,
                      protocol: str = "frictionless") -> int:
    """The fewest particles whose periodic start cell admits them.

    The start cell of :func:`generate_packing` holds the particles at the solid
    fraction of :data:`START_FRACTION` (or ``initial_fraction``); it must be wider than
    ``2 x 2.3`` largest radii (the relaxation's neighbour lists), and it grows as
    ``n^(1/d)``.  One size, frictionless: 6 disks, 16 spheres.

    Parameters
    ----------
    dim : int
        2 or 3.
    radii_of : callable
        ``radii_of(n)`` -> the radii (m), shape (n,), of ``n`` particles of the sizes
        in question (e.g. :func:`make_radii` with the size options).
    initial_fraction : float, optional
        Solid fraction of the frictionless start (the preset's); the frictional
        protocol's start is always that of :data:`START_FRACTION`.
    protocol : str
        One of :data:`PROTOCOLS`.

    Returns
    -------
    int
        At least :data:`MIN_PARTICLES`.
    """
    fraction = (protocol == "frictionless" and initial_fraction) or START_FRACTION[protocol][dim]
    n = MIN_PARTICLES
    while not _cell_admits(radii_of(n), dim, fraction):
        radii = radii_of(n)
        estimate = int(n * (_MIN_CELL_IN_RADII * float(np.max(radii)) / _start_side(radii, dim, fraction)) ** dim)
        n = max(n + 1, estimate - 2)  # (the cell's volume grows as n: the estimate is close)
        require(n < 10**8, "no number of particles below 1e8 fits these sizes in a periodic cell")
    while n - 1 >= MIN_PARTICLES and _cell_admits(radii_of(n - 1), dim, fraction):
        n -= 1
    return n


def _check_cell_size(n: int, dim: int, radii: np.ndarray, fraction: float) -> None:
    """Refuse, in metres of the real packing, a particle count too small for its start
    cell (:func:`minimum_particles`; the count said is that of these sizes: the radii
    given, resampled by their quantiles)."""
    if _cell_admits(radii, dim, fraction):
        return
    ordered = np.sort(np.asarray(radii, dtype=float))

    def resampled(m: int) -> np.ndarray:
        return ordered[np.minimum(((np.arange(m) + 0.5) * n / m).astype(int), n - 1)] if m < n else \
            np.concatenate([ordered, ordered[np.linspace(0, n - 1, m - n).astype(int)]])

    side = _start_side(radii, dim, fraction)
    needed = _MIN_CELL_IN_RADII * float(ordered[-1])
    raise GranmechError(
        f"{n} particles are too few for a periodic cell: its side would be {side:.3g} m, and the "
        f"particles of radius up to {ordered[-1]:.3g} m need more than {needed:.3g} m (each must not meet "
        f"its own periodic image); use at least {minimum_particles(dim, resampled, fraction)} particles")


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


# ------------------------------------------------------------------ cost estimate
#: Measured cost of :func:`generate_packing`, by protocol and dimension:
#: ``(a, beta, c, alpha)`` for a peak resident memory of ``a n^beta`` bytes above the
#: interpreter's and a CPU time of ``c n^alpha`` seconds (one core; the wall time on an
#: idle one).  Measured with ``benchmarks/bench_generation_cost.py`` on the 2-core
#: development machine (2026-12-22): VmHWM of /proc/self/status in a fresh process
#: that has generated a 60-particle packing first, then the measured one; user + sys
#: CPU time; the first seed that generates (0, else 1, 2); one-size spheres
#: (d = 0.6 mm, 69 kPa, G = 29 GPa, nu = 0.2, 15 degrees) and two-size disks (12.7 mm
#: and 1/1.4 of it, half each, 17.25 kPa, G = 2.1 GPa, nu = 0.1).  Measured (n: peak
#: above the interpreter, CPU time):
#:
#: * frictionless, spheres: 500: 9.8 MB, 2.0 s; 2000: 82 MB, 33.5 s; 8000: 448 MB, 182.5 s;
#: * frictionless, disks:   500: 2.3 MB, 2.1 s; 2000: 12.7 MB, 7.8 s; 8000: 71 MB, 40.8 s;
#: * frictional, spheres:   500: 148 MB, 20.2 s; 2000: 192 MB, 142 s;
#: * frictional, disks:     500: 25 MB, 19.2 s; 2000: 64 MB, 120 s.
#:
#: The power laws pass through the two largest sizes, the regime that extrapolates (up
#: to ~2000 spheres one SuperLU factorization solves each Newton system, above it the
#: nested dissection: the module docstring); the frictionless ones overestimate the
#: smallest size (500 spheres: 3.0x the time, 1.5x the memory).  The frictional peaks
#: include the relaxation engine's start-up (the 500-particle peak is mostly that), so
#: their memory is the larger of the frictionless law and the measured increase per
#: particle from 500 to 2000 (29 kB a sphere, below the frictionless law above 450; 26 kB
#: a disk, above it up to 620,000).  An hour of CPU time is about 92,000 spheres (8.8 GB)
#: or 340,000 disks frictionless, 20,000 spheres or 26,000 disks frictional; 10 million
#: spheres, 2.8 TB and 13 days: an extrapolation over three decades, far beyond either
#: limit.
GENERATION_COST = {"frictionless": {2: (969.8, 1.2467, 8.767e-4, 1.1959), 3: (7458.0, 1.2243, 3.103e-3, 1.2220)},
                   "frictional": {2: (26.0e3, 1.0, 5.277e-3, 1.3197), 3: (7458.0, 1.2243, 3.200e-3, 1.4079)}}

#: Generations estimated to run longer than this (CPU seconds; an hour) are refused
#: unless forced (``granmech pack --force``)
GENERATION_TIME_LIMIT_S = 3600.0


@dataclass(frozen=True)
class GenerationCost:
    """Estimated peak memory (bytes, above the interpreter's) and CPU time (s) of a
    generation of ``n`` particles in ``dim`` dimensions (:data:`GENERATION_COST`)."""

    n: int
    dim: int
    memory_bytes: float
    cpu_seconds: float


def generation_cost(n: int, dim: int, protocol: str = "frictionless") -> GenerationCost:
    """The estimate of :data:`GENERATION_COST` for ``n`` particles (``dim`` 2 or 3) and
    the generation ``protocol`` (:data:`PROTOCOLS`)."""
    a, beta, c, alpha = GENERATION_COST[protocol][dim]
    return GenerationCost(int(n), int(dim), a * float(n) ** beta, c * float(n) ** alpha)


def available_memory() -> int | None:
    """Memory this process can still take (bytes): MemAvailable of /proc/meminfo, less
    what a cgroup limit leaves, or the free physical pages of ``os.sysconf``; None
    where neither can be read."""
    import os

    found = None
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    found = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if found is None:
        try:
            found = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, OSError, ValueError):
            return None
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_file, encoding="ascii") as fh:
                limit = fh.read().strip()
            with open(usage_file, encoding="ascii") as fh:
                usage = int(fh.read().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit() and int(limit) < 2**60:
            found = min(found, max(int(limit) - usage, 0))
    return found


def _bytes_text(value: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if value >= size:
            return f"{value / size:.3g} {unit}"
    return f"{value / 1e3:.3g} kB"


def _seconds_text(value: float) -> str:
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if value >= size:
            return f"{value / size:.3g} {unit}"
    return f"{value:.2g} s"


def check_generation_cost(n: int, dim: int, protocol: str = "frictionless",
                          time_limit: float = GENERATION_TIME_LIMIT_S,
                          memory: int | None = None,
                          fix: str = "use fewer particles, or add --force to start it anyway") -> GenerationCost:
    """Refuse, in one line with the estimates and the limits, a generation that the
    machine cannot finish: more memory than is available (``memory``, bytes; default
    :func:`available_memory`) or more CPU time than ``time_limit`` (s).

    Returns
    -------
    GenerationCost
        The estimate, when it fits.

    Raises
    ------
    GranmechError
    """
    cost = generation_cost(n, dim, protocol)
    memory = available_memory() if memory is None else memory
    over = []
    if memory is not None and cost.memory_bytes > memory:
        over.append(f"about {_bytes_text(cost.memory_bytes)} of memory, and this machine has "
                    f"{_bytes_text(memory)} available")
    if cost.cpu_seconds > time_limit:
        over.append(f"about {_seconds_text(cost.cpu_seconds)} of CPU time, beyond the limit of "
                    f"{_seconds_text(time_limit)}")
    if over:
        what = "disks" if dim == 2 else "spheres"
        how = " by frictional compaction" if protocol == "frictional" else ""
        raise GranmechError(f"generating {n} {what}{how} would need {'; and '.join(over)} (estimated from the measured "
                            f"costs, granmech.generation.compaction.GENERATION_COST); {fix}")
    return cost
