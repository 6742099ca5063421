"""FIRE (Bitzek et al. 2006) with a barostat on the cell: steps 1 and 2 of the protocol of
:mod:`granmech.generation.compaction` (the soft harmonic repulsion in reduced units, then
the chosen law's normal force at the target stress), on the compiled kernels of
:mod:`granmech.generation.kernels`.

Structure of :func:`_fire_steps`.  The pairs of a neighbour list keep the periodic image
they had at its rebuild (their centres move less than the skin between rebuilds), so a
step is one pass over the pairs and one gather of the net forces, with no matrix
inverse: the coordinates, the cell vectors and the image offsets are the columns of one
(d, M) array that each step's stretch maps at once (:func:`_neighbour_lists` builds it).
Particle and cell dofs share one state vector.  The steps between two rebuilds run in
compiled chunks (:func:`granmech.generation.kernels.fire_run`, parallel on the threads
of :class:`granmech.runtime.threads.kernel_threads`; :func:`_fire_steps` rebuilds the
lists, reports progress and notices Ctrl-C between chunks), with the floating-point
operations of the NumPy formulation they replaced in the same order -- the net forces
summed as ``np.bincount`` sums them, the virial, the dot products and the cell map as
OpenBLAS's Haswell kernels sum them -- so the relaxation is bit for bit what it was on
the development machine, and the same on any number of threads.  (The 2D Hertz-Mindlin
law and a generic law are evaluated in NumPy, once a step.)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba
import numpy as np

from . import kernels as _kernels
from ..contacts import candidate_pairs
from ..runtime.interrupts import check as check_interrupt, compiled
from ..laws import effective_radius
from ..packing import Packing
from ..runtime.threads import kernel_threads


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


@dataclass
class _Lists:
    """A neighbour list of :func:`_fire_steps` and the work arrays of its chunks."""

    cols: np.ndarray  # (d, N + d + images): coordinates, cell vectors, image offsets
    i: np.ndarray
    j: np.ndarray
    n_pairs: int
    image_col: np.ndarray
    rsum: np.ndarray
    kind: int
    scale: object
    pre: object
    pair_force: object
    blocks: np.ndarray
    vpart: np.ndarray
    counts: np.ndarray
    lists: tuple
    fvec: np.ndarray
    delta: np.ndarray
    dist: np.ndarray
    ov: np.ndarray
    coef: np.ndarray
    ref_x: np.ndarray
    ref_cell: np.ndarray


def _neighbour_lists(xt, cell, radii, cutoff: float, normal_force) -> _Lists:
    """The pairs within ``cutoff`` of the particles at ``xt`` (d, N) in ``cell``, each at
    its periodic image, in the columns layout of :func:`granmech.generation.kernels.fire_run`."""
    d, n = xt.shape
    pk = Packing.create(xt.T, radii, cell)
    i, j, shift = candidate_pairs(pk, cutoff)
    n_pairs = len(i)
    images, image_of = _image_table(shift)
    image_col = n + d + image_of
    cols = np.concatenate([pk.positions.T, cell, cell @ images.T.astype(float)], axis=1)
    kind, scale, pre = normal_force.compiled(i, j)
    pair_force = normal_force.pairs(i, j) if kind < 0 else None
    blocks = _kernels.gemm_blocks(n_pairs)
    if kind < 0:  # (the law's forces from NumPy: the geometry is kept for them)
        delta, dist, ov, coef = np.empty((d, n_pairs)), np.empty(n_pairs), np.empty(n_pairs), np.empty(n_pairs)
    else:
        delta, dist, ov, coef = np.empty((d, 0)), np.empty(0), np.empty(0), np.empty(0)
    return _Lists(cols, i, j, n_pairs, image_col, radii[i] + radii[j], kind, scale, pre, pair_force, blocks,
                  np.empty((len(blocks) - 1, d * d)), np.empty(len(blocks) - 1, dtype=np.int64),
                  _kernels.pair_lists(i, j, n), np.empty((d, n_pairs)),  # (fvec: force / |l| times l, on j)
                  delta, dist, ov, coef, cols[:, :n].copy(), cell.copy())


def _fire_start(n: int, d: int, harmonic: bool, resume: dict | None):
    """The velocities (d N + d d: the particles', then the cell's) and the FIRE scalars
    and counters that go on from chunk to chunk (kernels.F_*, I_*) at the start of
    :func:`_fire_steps`: fresh, or those ``resume`` carries over."""
    # with the chosen law, a larger time step is tried, and lowered by 10% whenever
    # FIRE restarts (power <= 0) more than 20 times in 400 steps: the signature of a
    # step beyond the stability limit of the stiffest contacts (a stable relaxation
    # restarts some 25 times in 20,000 steps)
    dt, dt_max = _FIRE["dt0"], _FIRE["dt_max" if harmonic else "law_dt_max"]
    alpha = _FIRE["alpha0"]
    state_v = np.zeros(n * d + d * d)
    since_neg = 0
    if resume:
        dt_max = resume.get("dt_max", dt_max)
        if "v" in resume:
            state_v, dt, alpha, since_neg = resume["v"].copy(), resume["dt"], resume["alpha"], resume["since_neg"]
    fs = np.zeros(_kernels.F_S_ERR + d * d)
    fs[[_kernels.F_DT, _kernels.F_DT_MAX, _kernels.F_ALPHA]] = dt, dt_max, alpha
    ints = np.zeros(5, dtype=np.int64)
    ints[_kernels.I_SINCE_NEG] = since_neg
    return state_v, fs, ints


def _structure_line(progress, reported, ints, fs, p_target, d):
    """The structure stage's progress line: its step, the steps per second since the line
    before (``reported``: its clock and step) and the reduced pressure.  Returns this
    line's (clock, step)."""
    now, step = time.perf_counter(), int(ints[_kernels.I_STEP]) - 1
    rate = (step - reported[1]) / (now - reported[0]) if now > reported[0] else 0.0
    s_err = fs[_kernels.F_S_ERR:]
    progress(f"structure: step {step} ({rate:,.0f} steps/s), reduced pressure "
             f"{p_target + sum(s_err[a * d + a] for a in range(d)) / d:.3e}")
    return now, step


def _fire_steps(pos, radii, cell, p_target, ftol, max_steps, progress=None,
                normal_force=_HARMONIC, stol=1e-3, resume=None):
    """FIRE 2.0 relaxation of positions and cell shape at isotropic stress ``p_target``.

    The cell deforms by a symmetric stretch whose generalised force is
    ``V (sigma - p_target I)`` (compression positive), so the whole stress tensor of
    Eq. 13 is driven to ``p_target I``.  Reduced units: lengths in mean diameters,
    forces such that the typical contact stiffness is 1 (``normal_force``, a
    :class:`_ReducedForce`, harmonic by default).

    The structure of the loop is described in the module docstring.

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
    dt_min = 1e-4
    alpha0, f_inc, f_dec, f_alpha, n_min = _FIRE["alpha0"], 1.1, 0.5, _FIRE["f_alpha"], _FIRE["n_min"]
    sq = math.sqrt(_FIRE["mass_cell"] * n)
    cell = np.array(cell, dtype=float)
    state_v, fs, ints = _fire_start(n, d, harmonic, resume)
    if max_steps <= 0:
        return np.array(pos, dtype=float), cell, np.full((d, d), np.nan), 0
    max_move = 0.4 * skin
    state_f = np.zeros(nd + dd)  # net forces (d, N), then the cell's generalised forces
    restarts = np.zeros(_kernels.N_RESTARTS, dtype=np.int64)
    moves = np.empty(-(-n // _kernels._MOVE_BLOCK))
    xt = np.ascontiguousarray(pos.T, dtype=float)  # (d, N)
    cols = None
    next_report = time.perf_counter() + 1.0
    reported = (time.perf_counter(), int(ints[_kernels.I_STEP]) - 1)  # (clock, step) of the last line
    pool = numba.get_num_threads()  # (the caller's: generate_packing(threads=))
    limit = 8  # steps a chunk: doubled or halved towards 0.05-0.2 s a call
    code = _kernels.REBUILD
    while True:
        check_interrupt()
        if code == _kernels.REBUILD:
            # a new neighbour list (at the first step: of the given cell)
            cell = np.array(cols[:, n:n + d]) if cols is not None else cell
            nl = _neighbour_lists(xt, cell, radii, 2 * rmax + skin, normal_force)
            cols, xt = nl.cols, nl.cols[:, :n]
            fs[_kernels.F_REF_SIZE] = float(np.abs(cell).max())
            fs[_kernels.F_VOL] = abs(float(np.linalg.det(cell)))
            fs[_kernels.F_MOVED] = fs[_kernels.F_STRAINED] = 0.0
        elif code == _kernels.NEED_FORCES:
            nl.coef[:] = nl.pair_force(np.maximum(nl.ov, 1e-300))
        start = time.perf_counter()
        # at most one thread per PARALLEL_FROM pairs (as the relaxation engine's loops)
        with kernel_threads(max(1, min(pool, nl.n_pairs // _kernels.PARALLEL_FROM))):
            code = _kernels.fire_run(cols, n, nl.i, nl.j, nl.image_col, nl.rsum, nl.kind, nl.scale, nl.pre, nl.coef,
                                     nl.delta, nl.dist, nl.ov, nl.fvec, nl.blocks, nl.vpart, nl.counts, *nl.lists,
                                     state_v, state_f, nl.ref_x, nl.ref_cell, moves, restarts, fs, ints, p_target,
                                     ftol, stol, max_steps, harmonic, sq, two_rmean, max_move, dt_min, alpha0, f_inc,
                                     f_dec, f_alpha, n_min, limit, nl.n_pairs >= _kernels.PARALLEL_FROM)
        if code == _kernels.CONVERGED or code == _kernels.MAX_STEPS:
            break
        if code == _kernels.CHUNK:
            took = time.perf_counter() - start
            limit = limit * 2 if took < 0.05 else (max(1, limit // 2) if took > 0.2 else limit)
        # (also between a rebuild's chunks: a compaction far from jamming rebuilds often)
        if progress is not None and time.perf_counter() >= next_report:  # (every second)
            reported = _structure_line(progress, reported, ints, fs, p_target, d)
            next_report = reported[0] + 1.0
    sig = fs[_kernels.F_S_ERR:].reshape(d, d) + p_target * np.eye(d)
    if resume is not None:
        resume.update(v=state_v, dt=float(fs[_kernels.F_DT]), alpha=float(fs[_kernels.F_ALPHA]),
                      since_neg=int(ints[_kernels.I_SINCE_NEG]), dt_max=float(fs[_kernels.F_DT_MAX]))
    return np.ascontiguousarray(cols[:, :n].T), np.array(cols[:, n:n + d]), sig, int(ints[_kernels.I_STEP])
