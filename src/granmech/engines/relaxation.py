"""The relaxation engine: matrix-free quasi-static steps of the simulation method.

Beside Newton (:class:`~granmech.engines.newton.IncrementSolver`, the paper's static
method and the exact reference), this engine follows long frictional paths on large
packings.  It takes the same increments of a path (the driver of
:mod:`granmech.runs.loading` calls its :meth:`RelaxationSolver.step` as it calls Newton's),
with the same :class:`~granmech.mechanics.system.Control`, the same contact laws
(their compiled kernels, :mod:`granmech.laws.kernels`) and the same
:class:`~granmech.mechanics.system.SystemState`; an increment ends in a *relaxed*
state instead of an exact equilibrium.

Scheme (one increment)
----------------------
* **Dynamics with scaled masses.**  Translations and rotations of every particle are
  integrated by the central-difference (leapfrog) scheme with a unit time step; the
  masses are scaled from the contact stiffnesses, ``m_i = mass_scale * sum_c (k_n +
  k_t)`` over the particle's contacts (floored at the median particle's, so that a
  rattler that meets a neighbour is stable), and ``I_i = m_i R_i^2``
  (:data:`ROTATIONAL_INERTIA`).  Then ``omega^2 <= 2 K_i / m_i = 2 / mass_scale``: the
  critical time step is fixed (a density scaling), whatever the law and the pressure.
  Rotations are no slower than the translations: the row sums of their stiffness (each
  contact couples a spin to the two spins and the two translations through ``k_t``, arms
  ``~R``) bound their ``omega^2`` by ``4 sum k_t / sum (k_n + k_t) <= 2`` for ``k_t <=
  k_n``.  (``2 m_i R_i^2`` before: rotations slower than they need be, and the loading
  lags the quasi-static path by the slow modes -- the rolling of the particles is one: on
  the YADE triaxial test ``m_i R_i^2`` put the stress ratio at 0.1 % 0.2 % closer to
  Newton's, in 3 % fewer steps.)  :meth:`RelaxationSolver.compact` keeps ``2 m_i R_i^2``
  (the generated packings are unchanged).
* **Damping: Cundall's non-viscous local damping**, ``F - alpha |F| sign(v)`` per
  degree of freedom (alpha = 0.5: on the YADE packing's triaxial test it relaxed in
  0.8x the steps of 0.7 and 0.6x those of 0.8).  It damps every mode in proportion to
  the force, not the velocity, so it does not slow the slow collective modes of a granular
  packing, it adds no viscous stress, and it needs no tuning to the mode frequencies
  (FIRE, also matrix-free, restarts on every uphill step: with sliding contacts and a
  moving cell the power test fires often and loses the inertia that makes it fast).
* **Contacts**: a Verlet list with a skin of ``0.3 R_max`` (rebuilt when the largest
  fluctuating displacement plus the affine change of the pair distances could have
  used it up); a pair is in contact while it overlaps.  The tangential force is
  carried objectively: each step it is turned onto the new tangent plane by the
  rotation that takes the old normal to the new one (the contact frame rotates with
  the pair) and, in 3D, with the mean spin of the two particles about the normal
  (exact rotations: no projection back onto the plane);
  Bonded contacts keep the list of the start (no separation, no new contacts), as in
  Newton.
* **The contact law's increment is Newton's** (:func:`~granmech.laws.kernels.
  update_contact`, the same kernels): a contact's *trial* tangential force is its force
  at the start of the increment plus ``k_t`` (of the start state: Eq. 25/29, held) times
  the tangential approach since the start, carried with the pair like a force; every
  step its force is the Coulomb return of that trial at the present ``mu f_n``
  (:func:`~granmech.laws.kernels.coulomb_return`), and it *slides* when the trial is
  beyond the cone -- it slipped in the increment.  So a recorded state solves the
  equations of Newton's increment, whatever path the damped dynamics took to it.  A
  contact that is new in the increment (or separated within it) carries no tangential
  force until the next one starts, as in Newton (its ``k_t`` at zero force is zero).
  Why (measured on YADE's packing, no-slip, increments of 5e-4, I = 1.5e-4): with the
  law integrated step by step, as explicit DEM codes do, 40-46 % of the contacts were
  on the Coulomb cone at the end of an increment's loading -- Newton's 39-43 %, YADE's
  41 % -- and 0-18 % after the relaxation at fixed strain that makes the state
  quasi-static: the dynamic loading slips the contacts past the quasi-static path (by
  the lag of the inertial number), and the relaxation gives that slip back
  elastically, taking them off the cone.  The states' stresses were right (1.3 %);
  their sliding fractions 10-100x low.
  While a strain moves, the increment of the law spans :data:`COMMIT_STRAIN` of it:
  then the present state starts the next span (trial = force, ``k_t`` anew), and the
  last span takes the rest of the loading (at least :data:`COMMIT_STRAIN`) and the
  relaxation.  One span for a whole increment of 5e-4 let the contacts flow back and
  forth within all the slip of the increment without resistance (the trial stays
  beyond the cone), and near the peak the packing crept without end (unbalanced ratio
  1.5e-3 after 2e6 steps); spans of 5e-5 -- Newton's own increments on that path --
  keep 38-43 % on the cone after the relaxation, converged in 2,000-7,000 steps an
  increment.  Under stress control alone a span is :data:`COMMIT_STRAIN` of the
  servo's motion.  Creep can still start within one span near a peak (on Newton's own
  increments of YADE's path it did once, at 0.90 %: 2e6 steps without converging): the
  particles drift along directions of sliding contacts where the forces are nearly
  balanced, which Cundall's damping (proportional to the force) does not slow, and a
  sliding contact that the drift reverses does not resist it (its trial stays beyond the
  cone).  So after :data:`VISCOUS_AFTER` steps of a relaxation after a moving strain its
  damping gets a viscous part, :data:`STALL_VISCOUS` of the velocities taken each step
  (the path to the equilibrium changes, not its equations), and only where that has not
  converged after :data:`STALL_STEPS` more steps, or the servo has moved
  :data:`STALL_STRAIN` spans since the loading ended, does a new span start.  Measured:
  a new span at a stall of 2e4 steps put 15 of 99 states of YADE's 1000-sphere test 5-13
  points below YADE's fraction on the cone (their contacts came off it in the relaxation
  as with the step-by-step law: 19-28 % for YADE's 31-36 %), the viscous part after 2e4
  steps none (mean 1.2, largest 4.6 points); after 2e3 steps the YADE 100-sphere test to
  5 % takes 169k steps where after 2e4 it took 268k (viscous parts of 1 % and 5 %: 160k and
  172k steps; from the first step of the relaxation, 197k).
  (The Verlet list's rebuild carries trials and ``k_t`` with the pairs.)
  :meth:`RelaxationSolver.compact` integrates the law step by step (``rate_form``): its
  path is not an increment of Newton's, and its packings are unchanged.
* **Memory order**: a packing of at least :data:`SPATIAL_ORDER_FROM` (2000)
  particles runs each increment on a copy renumbered along a Morton curve of the cell
  (neighbours near in memory; the force loop of 1e5 spheres 1.1-1.3x faster), the
  numbering undone in the recorded state.
* **The periodic cell as a controlled body.**  Every step the cell and the particle
  centres follow a homogeneous strain increment ``x -> (I - de) x`` (compression
  positive).  A strain-controlled component moves to its target at the loading rate;
  a stress-controlled component is a servo: ``de = beta (sigma - target) / M``,
  ``M`` the uniform-strain stiffness of the contact network (the immediate response
  to an affine strain, an upper bound of the relaxed one, so the servo cannot
  overshoot), clipped at the loading rate -- or, while a strain-controlled component
  moves, at :data:`SERVO_FOLLOW` (4) times it: the servo then follows the response
  (the lateral strain of a dilating packing moves faster than the axial one), it is not
  the loading.  Clipped at the loading rate, the lateral stresses of the YADE triaxial
  test ran up to 23 % above the confinement during an increment (the servo asked for up
  to 74 times the rate), a stress path that is not the test's; the recorded states came
  out too soft (stress ratio 2.343 at 1 % for Newton's 2.387, volumetric strain -0.394 %
  for -0.373 %).  Followed, it asks for at most 3 times the rate (2.361 and -0.370 %).  The skew components
  stay zero (no rigid rotation of the cell).
* **Loading rate from an inertial number**: ``I = edot d sqrt(rho / p)`` (``rho``
  the scaled density, ``p`` the mean stress, d the mean diameter) is held at
  ``inertial_number`` (default 1.5e-4) while the strain moves (a servo that follows
  it may move faster; the ``inertial_number`` recorded is the loading's).  The
  recorded states lag the quasi-static path in proportion to ``I``, whatever the
  damping (alpha 0.2-0.7 alike), and the lag is made where the packing hardens: on the
  path of ``tests/test_relaxation.py`` (YADE triaxial, increments of 2.5e-4) the stress
  ratio about 0.1 % axial strain was 1.2, 2.3, 3.4 and 8.8 % below Newton's at ``I`` =
  1, 2, 3 and 10e-4 with the former inertia; now 1.3 % at 1.5e-4 (and 1.0 % at 1e-4).
  So the loading rate is the engine's accuracy, and most of its steps: an increment of
  1e-3 takes ~2,000 steps of loading and ~250 of relaxation.  Tried and dropped: a rate
  raised where the measured tangent stiffness of the increment falls (up to 10x) took
  half the steps but put the stress ratio at 0.1 % 7 % below Newton's (the packing
  hardens by sliding from the first 1e-4 of strain on); FIRE, or another damping, in the
  relaxation after the loading saved at most 1 % of the steps.  (Those figures are of
  the law integrated step by step.  With the contact law's increment, below, the states
  no longer lag in proportion to ``I``: on Newton's own increments of the YADE path
  the stress ratio before the first rearrangement is 0.06, 0.07 and 0.07 % from
  Newton's at ``I`` = 1.5e-4, 5e-4 and 1.5e-3, the sliding fraction 0.5-0.8 points:
  benchmarks/README.md, "Contact states".  The default is kept.)
* **Quasi-static states only.**  An increment ends once the strain-controlled
  components are at their targets, the stress-controlled ones within a tenth of
  ``tolerance`` (relative to the smallest stress-controlled normal target, the lateral
  confinement) of theirs and the unbalanced-force ratio -- the
  mean unbalanced force of the particles that carry contacts over the mean contact
  force -- at most ``tolerance`` (default 1e-4).  The recorded state is that state;
  velocities are dropped between increments (they are of the order of the
  tolerance), so an increment depends on its start state alone and a resumed run is
  bit-identical.
* **Failure**: under stress control, an increment whose strain runs past
  :data:`RUNAWAY_STRAIN` without reaching its targets has no quasi-static state near:
  it is not converged, the driver halves it, and at the smallest step the path ends
  "failure at stress ratio X", as with Newton.

``polish = True`` hands every relaxed state to one Newton increment at the same
stresses (tolerance 1e-6), so that the stage analyses use exact equilibria.

Where the steps go, and what did not remove them (benchmarks/README.md, "Fewer steps,
second round"): most steps relax an increment's end, where the sliding contacts of its
last span resist no reversal of their slip.

* Measured and not kept: spans held at their end until relaxed, faster loading,
  viscous damping, FIRE's uphill test and velocity mixing in the relaxation, a secant
  predictor of each span, and longer spans. Each took more steps than the default, or
  moved the answer.
* The tolerance buys steps: ``tolerance = 3e-3`` took half the steps on YADE's 1000
  spheres to 5 %, with states within the noise of the default's.

Units: SI throughout; time is in units of the (unit) time step and masses are scaled,
so velocities are displacements per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..contacts import candidate_pairs, contacts_from_pairs, match_pairs
from ..contacts import _sorted_order
from ..errors import GranmechError, require
from ..laws.base import ContactState
from ..laws.kernels import increment_shear_stiffnesses
from ..packing import Packing
from ..runtime.threads import check_threads, one_blas_thread
from ..mechanics.kinematics import macro_basis, macro_coordinates, rotation_dofs, strain_tensor, voigt_pairs
from ..mechanics.assembly import stress
from ..mechanics.system import Control, Increment, SystemState, increment_contact_fractions, stress_ratio, stress_volume
from .relaxation_integrator import VISCOUS_AFTER, _BUDGET, _CONVERGED, _REBUILD, _RUNAWAY, _integrate_chunk


#: The default inertial number of the loading (its accuracy and most of its steps: see
#: "Loading rate" above)
INERTIAL_NUMBER = 1.5e-4

#: Largest strain (any component) an increment may take without reaching its targets:
#: beyond it, the packing cannot carry the stress-controlled targets (failure)
RUNAWAY_STRAIN = 1e-2

#: Steps an increment may take before it is declared not converged
MAX_STEPS = 2_000_000

#: Tolerance of the increments that land a path on a stop criterion
#: (:meth:`RelaxationSolver.for_landing`): their stresses meet the targets to a tenth of
#: it, 1e-8 of the confinement, so a stress ratio or a stress-controlled strain lands
#: within 1e-6.  It costs 1.5-3.5 times the steps of a 1e-4 increment, once per path.
LANDING_RELAXATION = 1e-7

#: Rotational inertia in units of ``m_i R_i^2`` (see the module doc)
ROTATIONAL_INERTIA = 1.0

#: While a strain-controlled component moves, a stress-controlled one may move up to this
#: many times the loading rate (it follows the response: see the module doc)
SERVO_FOLLOW = 4.0

#: Largest strain (any component, summed over the steps) one span of the contact law's
#: increment takes: the trial tangential forces then start again from the present
#: state (see the module doc)
COMMIT_STRAIN = 5e-5

#: Packings of at least this many particles run each increment on a copy renumbered
#: along a Morton (Z-order) curve of the cell (see :func:`_morton_order`)
SPATIAL_ORDER_FROM = 2000


# --------------------------------------------------------------------------- ordering
def _morton_order(pk: Packing, bits: int = 10) -> np.ndarray:
    """Particles sorted along a Morton (Z-order) curve of their cell coordinates.

    The force loop gathers the two particles of each pair: in the order of a generated
    packing (random) the neighbours of a particle are anywhere in memory.  Renumbered
    along the curve, neighbours are near in memory (the cell's 2^bits grid per axis).
    Measured: the force evaluation of 1e5 spheres 1.1-1.3x faster; of 1e4 (whose
    particle arrays fit the last-level cache) no difference measurable; below
    :data:`SPATIAL_ORDER_FROM` the packing's own order is kept (its results unchanged).

    Returns
    -------
    ndarray of int, shape (N,)
        ``perm``: new particle k is old particle ``perm[k]``.
    """
    frac = pk.fractional_positions
    frac = frac - np.floor(frac)
    q = np.minimum((frac * (1 << bits)).astype(np.int64), (1 << bits) - 1)
    d = pk.dim
    key = np.zeros(pk.n_particles, dtype=np.int64)
    for b in range(bits):
        for a in range(d):
            key |= ((q[:, a] >> b) & 1) << (b * d + a)
    return np.argsort(key, kind="stable")


def _renumber(index, i, j, shift, *vectors):
    """Pairs ``(i, j, shift)`` with particle ``k`` renumbered ``index[k]``, turned so that
    ``i < j`` as the candidate pairs are: a turned pair's ``shift`` and ``vectors`` (branch
    vectors, tangential forces: quantities from i to j, or on j) change sign."""
    ni, nj = index[i], index[j]
    turn = ni > nj
    out = [np.where(turn, nj, ni), np.where(turn, ni, nj), np.where(turn[:, None], -shift, shift)]
    out += [np.where(turn[:, None], -v, v) for v in vectors]
    return out


# --------------------------------------------------------------------------- engine
@dataclass
class RelaxationSolver:
    """The relaxation engine, with the interface of Newton's increment solver.

    Parameters
    ----------
    law : contact law
        Any law of :mod:`granmech.laws` (its kernels, :mod:`granmech.laws.kernels`).
    tolerance : float
        Unbalanced-force ratio (mean unbalanced force / mean contact force) and
        relative stress error of a recorded state (default 1e-4).
    inertial_number : float
        Inertial number held while the strain moves (default 1.5e-4).
    damping : float
        Cundall's local damping coefficient alpha, in [0, 1) (default 0.5).
    mass_scale : float
        Masses in units of the contact stiffness (default 1: omega dt <= 1.41).
    polish : bool
        Finish each recorded state by a Newton increment at the same stresses
        (tolerance ``newton_tolerance``).
    rotational : RotationalSprings, optional
        Not supported by this engine (use Newton).
    commit_strain : float
        Strain one span of the contact law's increment takes (default
        :data:`COMMIT_STRAIN`, 5e-5; see the module doc).
    viscous_after : int
        Steps of a relaxation after a moving strain before its damping gets a viscous
        part (default :data:`VISCOUS_AFTER`).
    contact_law : {"increment", "step"}
        ``"increment"`` (default): the contact law's increment is Newton's; ``"step"``: the
        law integrated step by step as explicit DEM codes do (contacts come off the cone
        in the relaxation; kept to measure it: benchmarks/bench_contact_states.py).
    threads : int, optional
        Threads of the compiled loops (default: every usable core; a packing of fewer
        than :data:`PAIRS_PER_THREAD` pairs per thread runs on fewer).  The results are
        the same bits on any count (:func:`_forces3`).
    """

    law: object
    tolerance: float = 1e-4
    inertial_number: float = INERTIAL_NUMBER
    damping: float = 0.5
    mass_scale: float = 1.0
    polish: bool = False
    newton_tolerance: float = 1e-6
    rotational: object = None
    servo_gain: float = 0.5
    #: strain spanned by one increment of the contact law (:data:`COMMIT_STRAIN`)
    commit_strain: float = COMMIT_STRAIN
    #: ``"increment"``: the contact law's increment is Newton's (the engine's states);
    #: ``"step"``: the law integrated step by step, as explicit DEM codes do -- kept to
    #: measure what that does to the contact states (benchmarks/bench_contact_states.py)
    contact_law: str = "increment"
    #: steps of a relaxation after which its damping gets a viscous part (:data:`VISCOUS_AFTER`)
    viscous_after: int = VISCOUS_AFTER
    #: packings of at least this many particles run on a Morton-ordered copy
    spatial_order_from: int = SPATIAL_ORDER_FROM
    #: threads of the compiled loops (None: every usable core; :func:`kernel_threads_for`)
    threads: int | None = None
    method: str = "simulation"
    engine: str = "relaxation"

    def for_landing(self) -> "RelaxationSolver":
        """The engine that solves a path's last increment, the one sized to land on a
        stop criterion (:func:`granmech.runs.loading.run_path`): this one relaxed to
        :data:`LANDING_RELAXATION`.  At the path's tolerance (1e-4) a state meets its
        stress targets to a tenth of it, so its stress ratio is off by up to 2e-5 and a
        stress-controlled strain by as much: the last increment could not land within
        the driver's 1e-6 (:data:`granmech.runs.loading.LANDING_TOLERANCE`).  A polished
        state is Newton's, in equilibrium to ``newton_tolerance`` already."""
        if self.polish or self.tolerance <= LANDING_RELAXATION:
            return self
        return replace(self, tolerance=LANDING_RELAXATION)

    #: held stresses are taken back to their absolute targets at every increment
    #: (:func:`granmech.runs.loading._control`), however small their drift
    drift_tolerance: float = 0.0
    #: the driver grows a halved step again after an increment of at most a third of
    #: ``max_iterations`` iterations: a relaxation increment reports its steps, and
    #: always lets the step grow
    max_iterations: int = 3 * MAX_STEPS

    def __post_init__(self):
        require(0 < self.tolerance <= 1e-2, f"relaxation tolerance must be in (0, 0.01], got {self.tolerance}: "
                "beyond, a recorded state is not a static one")
        require(0 < self.inertial_number <= 1e-1,
                f"relaxation inertial number must be in (0, 0.1], got {self.inertial_number}")
        require(0 <= self.damping < 1, f"damping must be in [0, 1), got {self.damping}")
        require(self.mass_scale >= 1, f"mass scale must be at least 1, got {self.mass_scale}")
        require(self.contact_law in ("increment", "step"),
                f"contact_law must be 'increment' or 'step', got {self.contact_law!r}")
        require(self.commit_strain > 0, f"commit strain must be positive, got {self.commit_strain}")
        check_threads(self.threads, "solver.threads")
        if self.rotational is not None and getattr(self.rotational, "active", False):
            raise GranmechError("the relaxation engine has no rotational springs (Eqs. 5-6); use "
                                "engine = \"newton\"")
        self._newton = None

    @property
    def bonded(self) -> bool:
        return self.law.name == "bonded"

    def free_vibration(self, ss: SystemState, velocities: np.ndarray, steps: int) -> np.ndarray:
        """Kinetic and bond energy of ``steps`` undamped steps from ``velocities`` (bonded law).

        The cell is held, there is no damping and no convergence test: a check of the
        integrator (the total energy of a conservative system is constant to
        O((omega dt)^2)).

        Returns
        -------
        ndarray, shape (steps, 2)
            Kinetic and potential energy (J, J/m in 2D) at every step.
        """
        require(self.bonded, "free_vibration needs the bonded law (its energy is the springs' energy)")
        pk = ss.packing
        d = pk.dim
        _, _, n_sym = macro_basis(d)
        kind, params = self.law.kernel_parameters(d)
        cs = ss.contacts
        i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt = self._pairs(
            pk, (cs.i, cs.j, cs.shift), self._history_of(ss), 0.0)
        mass, inertia = self._masses(pk, i, j, shift, fn, ft, active)
        x = np.array(pk.positions, dtype=float)
        v = np.array(velocities, dtype=float)
        w = np.zeros((pk.n_particles, rotation_dofs(d)))
        energy = np.zeros((steps, 2))
        _integrate_chunk(self.threads, kind, params, x, v, w, np.zeros_like(w),
                         np.ascontiguousarray(pk.radii, dtype=float), mass, inertia, np.array(pk.cell, dtype=float), np.array(pk.origin, dtype=float), i, j, shift, True,
                   active, ov_old, l_old, ft, fn, sliding, voigt_pairs(d), np.zeros(n_sym, dtype=bool),
                   np.zeros(n_sym), np.zeros(n_sym), np.ones(n_sym), 0.0, 0.0, 0.0, -1.0, 1.0, steps, np.inf,
                   np.zeros(n_sym), True, energy, 1.0, SERVO_FOLLOW, trial, kt, False,
                   np.array([np.inf, 0.0, 0.0, 0.0, np.inf, 1.0]))
        return energy

    # ------------------------------------------------------------------ setup
    def _pairs(self, pk: Packing, ss_pairs, history, cutoff):
        """Verlet pairs of ``pk`` (the bonds ``ss_pairs`` of a bonded law) and their
        history: the arrays of :meth:`_history_of` or of earlier pairs, matched by (i, j)
        and the periodic image."""
        if self.bonded:
            i, j, shift = ss_pairs
        else:
            i, j, shift = candidate_pairs(pk, cutoff)
        i = np.ascontiguousarray(i, dtype=np.int64)
        j = np.ascontiguousarray(j, dtype=np.int64)
        shift = np.ascontiguousarray(shift, dtype=np.int64).reshape(len(i), pk.dim)
        m = len(i)
        d = pk.dim
        ft = np.zeros((m, d))
        fn = np.zeros(m)
        sliding = np.zeros(m, dtype=bool)
        active = np.zeros(m, dtype=bool)
        ov_old = np.zeros(m)
        l_old = np.zeros((m, d))
        trial = np.zeros((m, d))
        kt = np.zeros(m)
        c_i, c_j, c_shift, c_ft, c_fn, c_sl, c_act, c_ov, c_l, c_trial, c_kt = history
        src = match_pairs(c_i, c_j, i, j, pk.n_particles)
        k = np.flatnonzero(src >= 0)
        k = k[np.all(c_shift[src[k]] == shift[k], axis=1)]  # the same periodic image
        s = src[k]
        ft[k], fn[k], sliding[k] = c_ft[s], c_fn[s], c_sl[s]
        active[k], ov_old[k], l_old[k] = c_act[s], c_ov[s], c_l[s]
        trial[k], kt[k] = c_trial[s], c_kt[s]
        return i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt

    def _history_of(self, ss: SystemState):
        """The pair history of a state's contacts (those active, and the bonds), with the
        start of an increment: the trial tangential force (the start's force) and the
        increment's tangential stiffness (:func:`~granmech.laws.kernels.
        increment_shear_stiffness`, from the start state, as Newton's increment takes it)."""
        cs, st = ss.contacts, ss.contact_state
        keep = np.ones(cs.n_contacts, dtype=bool) if self.bonded else ~st.lost
        ft = st.tangential_force[keep].astype(float)
        overlap = cs.overlap[keep].astype(float)
        kind, params = self.law.kernel_parameters(cs.dim)
        radii = ss.packing.radii
        ri, rj = radii[cs.i[keep]], radii[cs.j[keep]]
        sliding = np.ascontiguousarray(st.sliding[keep])
        kt = increment_shear_stiffnesses(kind, params, overlap, np.linalg.norm(ft, axis=1), sliding,
                                         2.0 * ri * rj / (ri + rj))
        return (cs.i[keep], cs.j[keep], cs.shift[keep], ft, st.normal_force[keep].astype(float), sliding.copy(),
                np.ones(int(keep.sum()), dtype=bool), overlap, cs.branch[keep].astype(float), ft.copy(), kt)

    def _masses(self, pk: Packing, i, j, shift, fn, ft, active):
        """Scaled masses and inertias from the contact stiffnesses (see the module doc)."""
        n, d = pk.n_particles, pk.dim
        radii = pk.radii
        stiff = np.zeros(n)
        if len(i):
            kn, kt = self.law.stiffness(ContactState(fn, ft, np.zeros(len(i), dtype=bool), ~active),
                                        _Geometry(i, j, d, n), radii, consistent=False)
            k = np.where(active, kn + kt, 0.0)
            if self.bonded:
                k = np.full(len(i), float(self.law.kn + self.law.ks))
            stiff = np.bincount(i, k, minlength=n) + np.bincount(j, k, minlength=n)
        carrying = stiff > 0
        floor = float(np.median(stiff[carrying])) if carrying.any() else 1.0
        if floor <= 0:
            floor = 1.0
        mass = self.mass_scale * np.maximum(stiff, floor)
        inertia = ROTATIONAL_INERTIA * mass * radii**2
        return mass, inertia

    # ------------------------------------------------------------------ step
    @one_blas_thread()
    def step(self, ss: SystemState, control: Control, partial: bool = False) -> tuple[SystemState, Increment]:
        """One increment of the path: relax to the control's targets (see the module doc)."""
        pk0, cs0 = ss.packing, ss.contacts
        require(pk0.periodic, "the relaxation engine needs a periodic cell; a finite specimen is Newton's")
        d = pk0.dim
        kind, params = self.law.kernel_parameters(d)
        ctl = control.for_method("simulation", d)
        _, _, n_sym = macro_basis(d)
        stress_ctl = np.ascontiguousarray(ctl.stress_controlled[:n_sym])
        start_coords = macro_coordinates(ss.stress)[:n_sym]
        targets = np.where(stress_ctl, start_coords + ctl.increment[:n_sym], 0.0)
        remaining = np.where(stress_ctl, 0.0, ctl.increment[:n_sym]).astype(float)
        cell = np.array(pk0.cell, dtype=float)
        origin = np.array(pk0.origin, dtype=float)
        history = self._history_of(ss)
        bonds = (cs0.i, cs0.j, cs0.shift)
        perm, pk_run, history, bonds = self._spatially_ordered(pk0, history, bonds, cell, origin)
        radii = np.ascontiguousarray(pk_run.radii, dtype=float)
        x = np.array(pk_run.positions, dtype=float)
        rot = rotation_dofs(d)
        v = np.zeros_like(x)
        w = np.zeros((pk0.n_particles, rot))
        theta = np.zeros((pk0.n_particles, rot))
        strain_acc = np.zeros(n_sym)
        skin = 0.3 * float(radii.max())
        cutoff = 2.0 * float(radii.max()) + skin
        pairs = self._pairs(pk_run, bonds, history, cutoff)
        i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt = pairs
        mass, inertia = self._masses(pk_run, i, j, shift, fn, ft, active)
        stiffness = self._servo_stiffness(ss, n_sym)
        # stress errors relative to the smallest stress-controlled normal target (the
        # lateral confinement of a compression), else the largest stress
        normal_targets = np.abs(targets[:d][stress_ctl[:d]])
        normal_targets = normal_targets[normal_targets > 0]
        stress_scale = float(normal_targets.min()) if normal_targets.size else max(float(np.abs(ss.stress).max()),
                                                                                   1e-300)
        mean_p = max(float(np.trace(ss.stress)) / d, 1e-300)
        dmean = 2.0 * float(radii.mean())
        # inertial number I = edot d sqrt(rho/p): rho = m / V_particle, per step
        rho = float(np.mean(mass) / np.mean(pk0.particle_volumes))
        rate = self.inertial_number / (dmean * math.sqrt(rho / mean_p))
        steps = 0
        status = _BUDGET
        energy = np.zeros((0, 2))
        commit = np.array([self.commit_strain, 0.0, 0.0, 0.0, float(self.viscous_after), 1.0])
        while steps < MAX_STEPS:
            status, k, unbalanced, s_err, used, sig = _integrate_chunk(self.threads,
                kind, params, x, v, w, theta, radii, mass, inertia, cell, origin, i, j, shift, self.bonded, active,
                ov_old, l_old, ft, fn, sliding, voigt_pairs(d), stress_ctl, targets, remaining, stiffness, rate,
                self.servo_gain,
                self.damping, self.tolerance, skin, MAX_STEPS - steps, RUNAWAY_STRAIN, strain_acc, False, energy,
                stress_scale, SERVO_FOLLOW, trial, kt, self.contact_law == "step", commit)
            steps += k
            if status != _REBUILD:
                break
            pk = Packing.create(x, radii, cell, origin=origin, wrap=False)
            i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt = self._pairs(
                pk, None, (i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt), cutoff)
            mass, inertia = self._masses(pk, i, j, shift, fn, ft, active)
        if perm is not None:  # back to the packing's numbering
            x_run, theta_run = x, theta
            x, theta = np.empty_like(x_run), np.empty_like(theta_run)
            x[perm], theta[perm] = x_run, theta_run
            radii = np.ascontiguousarray(pk0.radii, dtype=float)
            i, j, shift, ft, l_old = _renumber(perm, i, j, shift, ft, l_old)
        pk_new = Packing.create(x, radii, cell, origin=origin, wrap=False)
        if status != _CONVERGED:
            return ss, self._not_relaxed(ss, status, steps, unbalanced)
        nxt, rec = self._record(ss, pk_new, i, j, shift, ft, fn, sliding, active, theta, strain_acc, steps,
                                float(unbalanced), float(s_err))
        rec = replace(rec, inertial_number=float(used * dmean * math.sqrt(rho / mean_p)),
                      unbalanced_ratio=float(unbalanced))
        if self.polish:
            polished, rec = self._polish(nxt, rec, ctl, targets, stress_ctl, n_sym)
            return (ss if polished is None else polished), rec
        return nxt, rec

    def _spatially_ordered(self, pk0: Packing, history: tuple, bonds: tuple, cell, origin):
        """(perm or None, the packing the increment runs on, its history, its bonds): a large
        packing runs on a copy renumbered along a Morton curve (:func:`_morton_order`)."""
        perm = _morton_order(pk0) if pk0.n_particles >= self.spatial_order_from else None
        if perm is None:
            return None, pk0, history, bonds
        new_of_old = np.empty_like(perm)
        new_of_old[perm] = np.arange(len(perm))
        h_i, h_j, h_shift, h_ft, h_l, h_trial = _renumber(new_of_old, history[0], history[1], history[2],
                                                          history[3], history[8], history[9])
        history = (h_i, h_j, h_shift, h_ft) + tuple(history[4:8]) + (h_l, h_trial, history[10])
        bonds = tuple(_renumber(new_of_old, *bonds))
        pk_run = Packing.create(pk0.positions[perm], pk0.radii[perm], cell, origin=origin, wrap=False)
        return perm, pk_run, history, bonds

    @staticmethod
    def _not_relaxed(ss: SystemState, status: int, steps: int, unbalanced: float) -> Increment:
        """The record of an increment that did not relax: the path fails at the state before it."""
        why = ("the strain ran past {:g} without reaching the targets: no quasi-static state near".format(
            RUNAWAY_STRAIN) if status == _RUNAWAY else f"not relaxed within {MAX_STEPS} steps")
        return Increment(ss.stress, ss.strain, 1.0 - ss.packing.volume / ss.initial_volume, stress_ratio(ss.stress),
                         0.0, 0.0, steps, float(unbalanced), False,
                         f"failure at stress ratio {stress_ratio(ss.stress):.4g}: {why}")

    def _servo_stiffness(self, ss: SystemState, n_sym: int) -> np.ndarray:
        """Uniform-strain stiffness of each stress component to its own strain (Pa)."""
        cs, st = ss.contacts, ss.contact_state
        d = cs.dim
        if cs.n_contacts == 0:
            return np.ones(n_sym)
        kn, kt = self.law.stiffness(st, cs, ss.packing.radii, consistent=False)
        act = ~st.lost if not self.bonded else np.ones(cs.n_contacts, dtype=bool)
        n, l = cs.normal[act], cs.branch[act]
        kn, kt = kn[act], kt[act]
        out = np.empty(n_sym)
        vol = stress_volume(ss.packing)
        for k, (a, b) in enumerate(voigt_pairs(d)):
            if a == b:
                out[k] = np.sum(kn * l[:, a] ** 2 * n[:, a] ** 2 + kt * l[:, a] ** 2 * (1 - n[:, a] ** 2)) / vol
            else:
                out[k] = np.sum((kn + kt) * 0.25 * (l[:, a] ** 2 + l[:, b] ** 2)) / vol
        return np.maximum(out, 1e-300)

    def _record(self, ss, pk_new, i, j, shift, ft, fn, sliding, active, theta, strain_acc, steps, unbalanced,
                s_err):
        """The relaxed state as a SystemState and its Increment record."""
        d = pk_new.dim
        keep = np.ones(len(i), dtype=bool) if self.bonded else active
        ii, jj, sh = i[keep], j[keep], shift[keep]
        order = _sorted_order(ii, jj, sh, pk_new.n_particles)
        if order is not None:
            ii, jj, sh = ii[order], jj[order], sh[order]
            sel = np.flatnonzero(keep)[order]
        else:
            sel = np.flatnonzero(keep)
        cs = contacts_from_pairs(pk_new, ii, jj, sh, keep_all=True)
        st = ContactState(fn[sel].copy(), ft[sel].copy(), sliding[sel].copy(), np.zeros(len(sel), dtype=bool))
        sig = stress(cs.branch, st.forces(cs.normal), stress_volume(pk_new))
        sig = 0.5 * (sig + sig.T)  # (a relaxed state's moments balance to the tolerance only)
        eps = strain_tensor(np.concatenate([strain_acc, np.zeros(d * d - len(strain_acc))]), d)
        nxt = SystemState(pk_new, cs, st, sig, ss.strain + eps, ss.initial_volume, ss.rotation + theta)
        sliding, lost, new = increment_contact_fractions(ss.contacts, ss.contact_state, cs, st)
        held = cs.contact_counts() > 0
        rec = Increment(sig, nxt.strain, 1.0 - pk_new.volume / ss.initial_volume, stress_ratio(sig),
                        sliding, lost, steps, max(unbalanced, s_err), True, "",
                        pk_new.positions - ss.packing.positions, theta.copy(), held, new_fraction=new)
        return nxt, rec

    def _polish(self, nxt, rec, ctl, targets, stress_ctl, n_sym):
        """One Newton increment from the relaxed state at the same stress targets."""
        from .newton import IncrementSolver

        if self._newton is None:
            self._newton = IncrementSolver(self.law, "simulation", self.newton_tolerance)
        d = nxt.packing.dim
        coords = macro_coordinates(nxt.stress)
        inc = np.zeros(d * d)
        inc[:n_sym] = np.where(stress_ctl, targets - coords[:n_sym], 0.0)
        mask = np.ones(d * d, dtype=bool)
        mask[:n_sym] = stress_ctl
        polished, prec = self._newton.step(nxt, Control(mask, inc))
        if not prec.converged:
            return None, replace(rec, converged=False, message=prec.message + " (polishing a relaxed state)")
        rec = replace(rec, stress=prec.stress, strain=polished.strain, stress_ratio=prec.stress_ratio,
                      volumetric_strain=prec.volumetric_strain, residual=prec.residual,
                      displacement=polished.packing.positions - nxt.packing.positions + rec.displacement,
                      rotation=rec.rotation + prec.rotation, polish_iterations=prec.iterations)
        return polished, rec

    def compact(self, packing: Packing, pressure: float, progress=None, chunk: int = 2000,
                max_steps: int = 20_000_000) -> SystemState:
        """Compress a loose periodic packing to the isotropic ``pressure`` (Pa) with this law.

        The generation protocol of frictional packings (:func:`granmech.generation.compaction.
        generate_packing`, ``protocol="frictional"``): the cell shrinks isotropically at
        the loading rate of ``inertial_number`` (its shape held) until the mean stress
        reaches ``pressure``, then every stress component is servo-controlled to
        ``pressure I`` until the state is relaxed to ``tolerance``.  Masses are floored at
        the stiffness of four contacts at that pressure (the first contacts of a loose
        packing integrated stably).  Friction acts throughout: one-size disks do not order
        into a crystal as under frictionless compaction (docs/conventions.md).

        Returns the relaxed :class:`SystemState` (stress of Eq. 13, tangential forces carried).
        """
        require(packing.periodic, "compaction needs a periodic cell")
        require(math.isfinite(pressure) and pressure > 0, f"pressure must be positive (Pa), got {pressure}")
        d, n = packing.dim, packing.n_particles
        _, _, n_sym = macro_basis(d)
        kind, params = self.law.kernel_parameters(d)
        radii = np.ascontiguousarray(packing.radii, dtype=float)
        floor, rate = self._compaction_scales(packing, pressure)
        skin = 0.3 * float(radii.max())
        cutoff = 2.0 * float(radii.max()) + skin
        x = np.array(packing.positions, dtype=float)
        cell = np.array(packing.cell, dtype=float)
        origin = np.array(packing.origin, dtype=float)
        rot = rotation_dofs(d)
        v, w, theta = np.zeros_like(x), np.zeros((n, rot)), np.zeros((n, rot))
        none = np.zeros(0, dtype=np.int64)
        empty = (none, none, np.zeros((0, d), dtype=np.int64), np.zeros((0, d)), np.zeros(0),
                 np.zeros(0, dtype=bool), np.zeros(0, dtype=bool), np.zeros(0), np.zeros((0, d)), np.zeros((0, d)),
                 np.zeros(0))
        pairs = self._pairs(packing, None, empty, cutoff)
        strain_acc = np.zeros(n_sym)
        energy = np.zeros((0, 2))
        phase_one = True
        stress_ctl = np.zeros(n_sym, dtype=bool)
        targets = np.zeros(n_sym)
        targets[:d] = pressure
        stiffness = np.ones(n_sym)
        steps = 0
        status = _BUDGET
        mean = 0.0
        while steps < max_steps:
            pk = Packing.create(x, radii, cell, origin=origin, wrap=False)
            mass, inertia = self._masses(pk, *pairs[:3], pairs[4], pairs[3], pairs[6])
            mass = np.maximum(mass, floor)
            inertia = 2.0 * mass * radii**2
            i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt = pairs
            remaining = np.zeros(n_sym)
            # a gas (mean stress below 1 % of the target) is compressed ten times faster
            now = 10.0 * rate if phase_one and mean < 0.01 * pressure else rate
            if phase_one:
                remaining[:d] = now * chunk
            status, k, unbalanced, s_err, _, sig = _integrate_chunk(self.threads,
                kind, params, x, v, w, theta, radii, mass, inertia, cell, origin, i, j, shift, self.bonded, active,
                ov_old, l_old, ft, fn, sliding, voigt_pairs(d), stress_ctl, targets, remaining, stiffness, now,
                self.servo_gain,
                self.damping, -1.0 if phase_one else self.tolerance, skin, chunk, math.inf, strain_acc, False,
                energy, pressure, SERVO_FOLLOW, trial, kt, True, np.array([np.inf, 0.0, 0.0, 0.0, np.inf, 1.0]))
            steps += k
            if status == _CONVERGED:
                break
            pk = Packing.create(x, radii, cell, origin=origin, wrap=False)
            pairs = self._pairs(pk, None, pairs, cutoff)
            mean = float(np.trace(sig)) / d
            if progress is not None:
                progress(f"compaction: step {steps}, mean stress {mean:.4g} Pa"
                         + ("" if phase_one else f", unbalanced ratio {unbalanced:.2e}"))
            if phase_one and mean >= pressure:
                phase_one = False
                stress_ctl[:] = True
                stiffness = self._network_stiffness(pk, pairs, n_sym)
        if status != _CONVERGED:
            raise GranmechError(f"compaction to {pressure:.6g} Pa did not relax within {max_steps} steps")
        pk = Packing.create(x, radii, cell, origin=origin, wrap=False)
        return self._compacted(pk, pairs, theta, strain_acc, steps, unbalanced, s_err)

    def _compaction_scales(self, packing: Packing, pressure: float) -> tuple[float, float]:
        """(mass floor, loading rate) of :meth:`compact`: the stiffness of four contacts at
        ``pressure``, and the rate of its inertial number with that density."""
        d = packing.dim
        dmean = 2.0 * float(np.mean(packing.radii))
        fn_ref = pressure * dmean ** (d - 1)
        k_ref = float(self.law.normal_stiffness(np.array([fn_ref]), np.array([0.5 * dmean]), d)[0])
        kt_ratio = self.law.ks / self.law.kn if self.bonded else self.law.stiffness_ratio
        floor = 4.0 * (1.0 + kt_ratio) * k_ref * self.mass_scale
        rho = floor / float(np.mean(packing.particle_volumes))
        return floor, self.inertial_number / (dmean * math.sqrt(rho / pressure))

    def _compacted(self, pk: Packing, pairs, theta, strain_acc, steps: int, unbalanced, s_err) -> SystemState:
        """The relaxed state of :meth:`compact` (its strain and rotations from itself: zero)."""
        d, n, rot = pk.dim, pk.n_particles, rotation_dofs(pk.dim)
        cs0 = contacts_from_pairs(pk, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
                                  np.zeros((0, d), dtype=np.int64), keep_all=True)
        start = SystemState(pk, cs0, ContactState.zeros(0, d), np.zeros((d, d)), np.zeros((d, d)), pk.volume,
                            np.zeros((n, rot)))
        i, j, shift, ft, fn, sliding, active = pairs[:7]
        nxt, _ = self._record(start, pk, i, j, shift, ft, fn, sliding, active, theta, strain_acc, steps,
                              float(unbalanced), float(s_err))
        return replace(nxt, strain=np.zeros((d, d)), rotation=np.zeros((n, rot)))

    def _network_stiffness(self, pk: Packing, pairs, n_sym: int) -> np.ndarray:
        """:meth:`_servo_stiffness` of the contacts of Verlet ``pairs`` on ``pk``."""
        i, j, shift, ft, fn, sliding, active = pairs[:7]
        keep = np.flatnonzero(active)
        cs = contacts_from_pairs(pk, i[keep], j[keep], shift[keep], keep_all=True)
        order = _sorted_order(i[keep], j[keep], shift[keep], pk.n_particles)
        sel = keep if order is None else keep[order]
        st = ContactState(fn[sel], ft[sel], sliding[sel], np.zeros(len(sel), dtype=bool))
        d = pk.dim
        return self._servo_stiffness(SystemState(pk, cs, st, np.zeros((d, d)), np.zeros((d, d)), pk.volume,
                                                 np.zeros((pk.n_particles, rotation_dofs(d)))), n_sym)

    def relax(self, ss: SystemState, control: Control, max_steps: int = 100, max_strain: float = 2e-3,
              progress=None):
        """No rearrangement stage: a relaxation increment that does not converge is a failure."""
        _, rec = self.step(ss, control)
        return ss, [rec], False


@dataclass(frozen=True)
class _Geometry:
    """The part of a ContactSet the laws' stiffness needs (i, j, dim)."""

    i: np.ndarray
    j: np.ndarray
    dim: int
    n_particles: int

    @property
    def n_contacts(self) -> int:
        return len(self.i)
