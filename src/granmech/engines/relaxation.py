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

Units: SI throughout; time is in units of the (unit) time step and masses are scaled,
so velocities are displacements per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit, prange

from ..contacts import candidate_pairs, contacts_from_pairs, match_pairs
from ..contacts import _sorted_order  # the order of a ContactSet, as contacts_from_pairs sorts
from ..errors import GranmechError, require
from ..runtime.interrupts import compiled
from ..laws.base import ContactState
from ..laws.kernels import (coulomb_return, coulomb_return3, increment_shear_stiffness, increment_shear_stiffnesses,
                            normal_force, update_contact, update_contact3)
from ..packing import Packing
from ..runtime.threads import check_threads, kernel_threads, one_blas_thread
from ..mechanics.kinematics import macro_basis, macro_coordinates, rotation_dofs, strain_tensor, voigt_pairs
from ..mechanics.assembly import stress
from ..mechanics.system import Control, Increment, SystemState, increment_contact_fractions, stress_ratio, stress_volume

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

#: Steps of the relaxation at the end of a moving strain after which the damping gets a
#: viscous part, STALL_VISCOUS of the velocities taken each step (module doc)
VISCOUS_AFTER = 2_000
STALL_VISCOUS = 0.02
#: Steps after those, or strain moved by the servo since the loading ended (in units of
#: the span), after which the present state starts a new span of the contact law's
#: increment (the packing creeps: module doc)
STALL_STEPS = 20_000
STALL_STRAIN = 5.0

#: Packings of at least this many particles run each increment on a copy renumbered
#: along a Morton (Z-order) curve of the cell (see :func:`_morton_order`)
SPATIAL_ORDER_FROM = 2000

# status codes of the compiled loop
_CONVERGED, _REBUILD, _BUDGET, _RUNAWAY = 0, 1, 2, 3


# --------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _damped(f, v, damping):
    """Cundall's non-viscous local damping of one degree of freedom: ``f - alpha |f| sign(v)``."""
    if v > 0:
        return f - damping * abs(f)
    if v < 0:
        return f + damping * abs(f)
    return f


@njit(cache=True, inline="always")
def _separate(c, active, fn, sliding, ft, trial, kt):
    """Contact ``c`` has separated: inactive, no force, no history (if it was active);
    should it close again within the increment, it is a new contact (``kt`` 0)."""
    if active[c]:
        active[c] = False
        fn[c] = 0.0
        sliding[c] = False
        kt[c] = 0.0
        for a in range(ft.shape[1]):
            ft[c, a] = 0.0
            trial[c, a] = 0.0


@njit(cache=True, inline="always")
def _arm_change(turn, k, n, arm, out, first):
    """``out = (or +=) arm (Rot - I) n``: the change of the arm ``arm n`` of particle
    ``k`` turned by ``Rot`` (``turn[k]`` = Rot - I, d x d, exact: :func:`_turns`).
    (Arrays and indices, not views: a view per contact costs reference counting.)

    The relative displacement of the material contact points of j and i is ``dl -
    a_j (Rot_j - I) n - a_i (Rot_i - I) n`` (the arms are ``a_i n`` and ``-a_j n``);
    the approach is minus that, so both changes enter with +.
    """
    d = n.shape[0]
    for a in range(d):
        c = 0.0
        for b in range(d):
            c += turn[k, a, b] * n[b]
        if first:
            out[a] = arm * c
        else:
            out[a] += arm * c


@njit(cache=True)
def _turns(dtheta, out):
    """``Rot(theta) - I`` of every particle's rotation increment (N, rot) -> (N, d, d).

    Exact (Rodrigues), so that a rigid rotation of the packing moves the material
    contact points with the pair and leaves no tangential approach.
    """
    for i in range(dtheta.shape[0]):
        _turn1(i, dtheta, out)


@njit(cache=True, inline="always")
def _turn1(i, dtheta, out):
    """Particle ``i``'s ``Rot(theta) - I`` (:func:`_turns`)."""
    d = out.shape[1]
    if d == 2:
        t = dtheta[i, 0]
        if abs(t) < 1e-3:
            t2 = t * t
            c, s = 1.0 - 0.5 * t2 + t2 * t2 / 24.0, t * (1.0 - t2 / 6.0 + t2 * t2 / 120.0)
        else:
            c, s = math.cos(t), math.sin(t)
        out[i, 0, 0] = c - 1.0
        out[i, 0, 1] = -s
        out[i, 1, 0] = s
        out[i, 1, 1] = c - 1.0
        return
    t0, t1, t2 = dtheta[i, 0], dtheta[i, 1], dtheta[i, 2]
    t = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    tt = t * t
    if t < 1e-4:  # sin t / t and (1 - cos t) / t^2 by their series
        a = 1.0 - tt / 6.0 + tt * tt / 120.0
        b = 0.5 - tt / 24.0 + tt * tt / 720.0
    else:
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / tt
    # Rot - I = a K + b K^2, K the cross-product matrix of theta, K^2 = theta theta^T - t^2 I
    out[i, 0, 0] = b * (t0 * t0 - tt)
    out[i, 0, 1] = -a * t2 + b * (t0 * t1)
    out[i, 0, 2] = a * t1 + b * (t0 * t2)
    out[i, 1, 0] = a * t2 + b * (t1 * t0)
    out[i, 1, 1] = b * (t1 * t1 - tt)
    out[i, 1, 2] = -a * t0 + b * (t1 * t2)
    out[i, 2, 0] = -a * t1 + b * (t2 * t0)
    out[i, 2, 1] = a * t0 + b * (t2 * t1)
    out[i, 2, 2] = b * (t2 * t2 - tt)


@njit(cache=True, inline="always")
def _carry_tangential(ft, l_old, c0, n, theta, i, j, out, n_old):
    """Carry the tangential force ``ft[c0]`` onto the tangent plane of the new normal ``n``.

    The contact frame turns with the pair: ``ft`` is rotated by the rotation that takes
    the old normal (``l_old / |l_old|``, written to ``n_old``) to ``n`` (Rodrigues,
    exact, about ``n_old x n``) and, in 3D, about ``n`` by the mean spin of the two
    particles about it.  Rotations keep ``|ft|``, so a rigid rotation of the packing
    changes no contact force.  (The rotated force is not projected back onto the plane
    nor rescaled: both rotations are exact for unit normals, so the round-off of a step
    is ~1e-16 of ``|ft|``, and the approach added to it is on the new plane; the
    projection cost a square root and a division per contact and step.)  Returns ``|ft|``.
    """
    d = n.shape[0]
    fs = 0.0
    for a in range(d):
        fs += ft[c0, a] * ft[c0, a]
    ln = 0.0
    for a in range(d):
        ln += l_old[c0, a] * l_old[c0, a]
    inv = 1.0 / math.sqrt(ln)
    for a in range(d):
        n_old[a] = l_old[c0, a] * inv
    if fs == 0.0:  # nothing to carry (a frictionless contact, or a new one)
        for a in range(d):
            out[a] = 0.0
        return 0.0
    fs = math.sqrt(fs)
    c = 0.0
    for a in range(d):
        c += n_old[a] * n[a]
    if d == 2:
        s = n_old[0] * n[1] - n_old[1] * n[0]
        out[0] = c * ft[c0, 0] - s * ft[c0, 1]
        out[1] = s * ft[c0, 0] + c * ft[c0, 1]
    else:
        k0 = n_old[1] * n[2] - n_old[2] * n[1]
        k1 = n_old[2] * n[0] - n_old[0] * n[2]
        k2 = n_old[0] * n[1] - n_old[1] * n[0]
        f0, f1, f2 = ft[c0, 0], ft[c0, 1], ft[c0, 2]
        kv = (k0 * f0 + k1 * f1 + k2 * f2) / (1.0 + c)
        v0 = c * f0 + (k1 * f2 - k2 * f1) + kv * k0
        v1 = c * f1 + (k2 * f0 - k0 * f2) + kv * k1
        v2 = c * f2 + (k0 * f1 - k1 * f0) + kv * k2
        phi = 0.5 * ((theta[i, 0] + theta[j, 0]) * n[0] + (theta[i, 1] + theta[j, 1]) * n[1]
                     + (theta[i, 2] + theta[j, 2]) * n[2])
        if abs(phi) < 1e-3:  # a step's spin: the series, exact in double precision
            p2 = phi * phi
            cp, sp = 1.0 - 0.5 * p2 + p2 * p2 / 24.0, phi * (1.0 - p2 / 6.0 + p2 * p2 / 120.0)
        else:
            cp, sp = math.cos(phi), math.sin(phi)
        out[0] = cp * v0 + sp * (n[1] * v2 - n[2] * v1)
        out[1] = cp * v1 + sp * (n[2] * v0 - n[0] * v2)
        out[2] = cp * v2 + sp * (n[0] * v1 - n[1] * v0)
    return fs


@njit(cache=True, inline="always")
def _pair3(c, kind, p, x, radii, cell, pi, pj, ps, bonded, active, ov_old, l_old, ft, fn, sliding, dtheta, turn,
           trial, kt_inc, rate_form, pw, con):
    """One pair of :func:`_forces3`: its contact law and history; writes only the pair's own
    entries -- its history, ``pw[c]`` = (force on j (3), ``n x f_t`` (3), arms a_i, a_j,
    ``|f|``) and ``con[c]`` (it carries a force) -- so pairs run in parallel."""
    con[c] = False
    c00, c01, c02 = cell[0, 0], cell[0, 1], cell[0, 2]
    c10, c11, c12 = cell[1, 0], cell[1, 1], cell[1, 2]
    c20, c21, c22 = cell[2, 0], cell[2, 1], cell[2, 2]
    i, j = pi[c], pj[c]
    q0, q1, q2 = ps[c, 0], ps[c, 1], ps[c, 2]
    if q0 == 0 and q1 == 0 and q2 == 0:
        h0 = h1 = h2 = 0.0  # (0.0 + cell[a, 0] * 0 + ... is +0.0)
    else:
        h0 = ((0.0 + c00 * q0) + c01 * q1) + c02 * q2
        h1 = ((0.0 + c10 * q0) + c11 * q1) + c12 * q2
        h2 = ((0.0 + c20 * q0) + c21 * q1) + c22 * q2
    l0 = x[j, 0] - x[i, 0] + h0
    l1 = x[j, 1] - x[i, 1] + h1
    l2 = x[j, 2] - x[i, 2] + h2
    dist2 = ((0.0 + l0 * l0) + l1 * l1) + l2 * l2
    ri, rj = radii[i], radii[j]
    rsum = ri + rj
    if not bonded and dist2 > rsum * rsum * (1.0 + 1e-12):  # apart
        _separate(c, active, fn, sliding, ft, trial, kt_inc)
        return
    dist = math.sqrt(dist2)
    ov = rsum - dist
    if not bonded and ov <= 0.0:
        _separate(c, active, fn, sliding, ft, trial, kt_inc)
        l_old[c, 0] = l0
        l_old[c, 1] = l1
        l_old[c, 2] = l2
        ov_old[c] = ov
        return
    inv_dist = 1.0 / dist
    n0 = l0 * inv_dist
    n1 = l1 * inv_dist
    n2 = l2 * inv_dist
    r = 2.0 * ri * rj / rsum
    ai = ri - 0.5 * ov
    aj = rj - 0.5 * ov
    if not active[c]:  # a new contact: its force from the overlap, no tangential force
        f_n, t0, t1, t2, slide, lost = update_contact3(kind, p, 0.0, 0.0, 0.0, False, r, ov, 0.0, 0.0, 0.0,
                                                       0.0, 0.0, 0.0, math.nan)
        trial[c, 0] = t0
        trial[c, 1] = t1
        trial[c, 2] = t2
    else:
        # the trial tangential force (the force itself in rate form) carried with the
        # pair (_carry_tangential)
        e0, e1, e2 = l_old[c, 0], l_old[c, 1], l_old[c, 2]
        if rate_form:
            g0, g1, g2 = ft[c, 0], ft[c, 1], ft[c, 2]
        else:
            g0, g1, g2 = trial[c, 0], trial[c, 1], trial[c, 2]
        fs = ((0.0 + g0 * g0) + g1 * g1) + g2 * g2
        ln = ((0.0 + e0 * e0) + e1 * e1) + e2 * e2
        inv = 1.0 / math.sqrt(ln)
        m0 = e0 * inv
        m1 = e1 * inv
        m2 = e2 * inv
        if fs == 0.0:
            fs0 = 0.0
            u0 = u1 = u2 = 0.0
        else:
            fs0 = math.sqrt(fs)
            cc = ((0.0 + m0 * n0) + m1 * n1) + m2 * n2
            k0 = m1 * n2 - m2 * n1
            k1 = m2 * n0 - m0 * n2
            k2 = m0 * n1 - m1 * n0
            kv = (k0 * g0 + k1 * g1 + k2 * g2) / (1.0 + cc)
            v0 = cc * g0 + (k1 * g2 - k2 * g1) + kv * k0
            v1 = cc * g1 + (k2 * g0 - k0 * g2) + kv * k1
            v2 = cc * g2 + (k0 * g1 - k1 * g0) + kv * k2
            phi = 0.5 * ((dtheta[i, 0] + dtheta[j, 0]) * n0 + (dtheta[i, 1] + dtheta[j, 1]) * n1
                         + (dtheta[i, 2] + dtheta[j, 2]) * n2)
            if abs(phi) < 1e-3:
                p2 = phi * phi
                cp, sp = 1.0 - 0.5 * p2 + p2 * p2 / 24.0, phi * (1.0 - p2 / 6.0 + p2 * p2 / 120.0)
            else:
                cp, sp = math.cos(phi), math.sin(phi)
            u0 = cp * v0 + sp * (n1 * v2 - n2 * v1)
            u1 = cp * v1 + sp * (n2 * v0 - n0 * v2)
            u2 = cp * v2 + sp * (n0 * v1 - n1 * v0)
        # approach of the material contact points (_arm_change)
        ai0 = ri - 0.5 * ov_old[c]
        aj0 = rj - 0.5 * ov_old[c]
        w0 = ai0 * (((0.0 + turn[i, 0, 0] * m0) + turn[i, 0, 1] * m1) + turn[i, 0, 2] * m2)
        w1 = ai0 * (((0.0 + turn[i, 1, 0] * m0) + turn[i, 1, 1] * m1) + turn[i, 1, 2] * m2)
        w2 = ai0 * (((0.0 + turn[i, 2, 0] * m0) + turn[i, 2, 1] * m1) + turn[i, 2, 2] * m2)
        w0 += aj0 * (((0.0 + turn[j, 0, 0] * m0) + turn[j, 0, 1] * m1) + turn[j, 0, 2] * m2)
        w1 += aj0 * (((0.0 + turn[j, 1, 0] * m0) + turn[j, 1, 1] * m1) + turn[j, 1, 2] * m2)
        w2 += aj0 * (((0.0 + turn[j, 2, 0] * m0) + turn[j, 2, 1] * m1) + turn[j, 2, 2] * m2)
        w0 = -(l0 - e0) + w0
        w1 = -(l1 - e1) + w1
        w2 = -(l2 - e2) + w2
        dn_dot = ((0.0 + w0 * n0) + w1 * n1) + w2 * n2
        w0 -= dn_dot * n0
        w1 -= dn_dot * n1
        w2 -= dn_dot * n2
        f_n = normal_force(kind, p, ov, r)
        kt = increment_shear_stiffness(kind, p, ov_old[c], fn[c], fs0, sliding[c], r) if rate_form else kt_inc[c]
        o0 = u0 + kt * w0
        o1 = u1 + kt * w1
        o2 = u2 + kt * w2
        trial[c, 0] = o0
        trial[c, 1] = o1
        trial[c, 2] = o2
        f_n, t0, t1, t2, slide, lost = coulomb_return3(kind, p, f_n, o0, o1, o2, math.nan)
    fn[c] = f_n
    sliding[c] = slide
    active[c] = not lost
    ov_old[c] = ov
    l_old[c, 0] = l0
    l_old[c, 1] = l1
    l_old[c, 2] = l2
    ft[c, 0] = t0
    ft[c, 1] = t1
    ft[c, 2] = t2
    if lost:
        return
    con[c] = True
    fa0 = f_n * n0 + t0
    fa1 = f_n * n1 + t1
    fa2 = f_n * n2 + t2
    pw[c, 0] = fa0
    pw[c, 1] = fa1
    pw[c, 2] = fa2
    pw[c, 3] = n1 * t2 - n2 * t1
    pw[c, 4] = n2 * t0 - n0 * t2
    pw[c, 5] = n0 * t1 - n1 * t0
    pw[c, 6] = ai
    pw[c, 7] = aj
    pw[c, 8] = math.sqrt(((0.0 + fa0 * fa0) + fa1 * fa1) + fa2 * fa2)


#: Pairs per thread of the compiled loops (:func:`kernel_threads_for`): a parallel region
#: costs a few microseconds on an idle machine, and up to a time slice (milliseconds) when
#: another process holds a core, so a thread needs this much work per step to pay for it
PAIRS_PER_THREAD = 2000


@njit(cache=True, parallel=True)
def _forces3(kind, p, x, radii, cell, pi, pj, ps, bonded, active, ov_old, l_old, ft, fn, sliding,
             dtheta, turn, force, torque, sig, has_contact, trial, kt_inc, rate_form, pw, con, adj_ptr, adj_c,
             adj_j, fnorm):
    """:func:`_forces` in 3D, a contact's vectors in scalars (registers); also marks
    ``has_contact`` (the particles of the active contacts) and writes each particle's
    ``|force|`` to ``fnorm``.

    Race-free in parallel (numba ``prange``, on numba's threads in effect): each pair
    writes its own entries (:func:`_pair3`), then each particle gathers its pairs'
    forces and torques over its list ``adj_c[adj_ptr[k]:adj_ptr[k + 1]]`` (increasing
    pair order, ``adj_j``: the particle is the pair's j), and the stress and the force
    sum are summed over the pairs in their order: the same floating-point operations in
    the same order as one serial loop over the pairs, so the results are bit-identical
    whatever the thread count.

    A pair farther apart than ``1 + 1e-12`` times the sum of the radii, squared, is
    skipped before its square root (it cannot overlap: the rounded square root is
    monotone); its ``l_old``/``ov_old`` are not updated (only an active contact reads them).
    """
    n_pairs = pi.shape[0]
    n_part = x.shape[0]
    for c in prange(n_pairs):
        _pair3(c, kind, p, x, radii, cell, pi, pj, ps, bonded, active, ov_old, l_old, ft, fn, sliding, dtheta,
               turn, trial, kt_inc, rate_form, pw, con)
    for k in prange(n_part):
        _gather3(k, pw, con, adj_ptr, adj_c, adj_j, force, torque, has_contact, fnorm)
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    total = 0.0
    n_active = 0
    for c in range(n_pairs):
        if not con[c]:
            continue
        n_active += 1
        l0, l1, l2 = l_old[c, 0], l_old[c, 1], l_old[c, 2]
        fa0, fa1, fa2 = pw[c, 0], pw[c, 1], pw[c, 2]
        s00 += l0 * fa0
        s01 += l1 * fa0
        s02 += l2 * fa0
        s10 += l0 * fa1
        s11 += l1 * fa1
        s12 += l2 * fa1
        s20 += l0 * fa2
        s21 += l1 * fa2
        s22 += l2 * fa2
        total += pw[c, 8]
    sig[0, 0], sig[0, 1], sig[0, 2] = s00, s01, s02
    sig[1, 0], sig[1, 1], sig[1, 2] = s10, s11, s12
    sig[2, 0], sig[2, 1], sig[2, 2] = s20, s21, s22
    return total, n_active


@njit(cache=True, inline="always")
def _gather3(k, pw, con, adj_ptr, adj_c, adj_j, force, torque, has_contact, fnorm):
    """Particle ``k``'s force and torque: the sum over its pairs in increasing pair order
    (a pair's force ``pw[c, :3]`` acts on j, minus it on i; the torque of each is minus
    its arm times ``n x f_t``), as one serial loop over the pairs adds them."""
    f0 = f1 = f2 = 0.0
    m0 = m1 = m2 = 0.0
    held = False
    for e in range(adj_ptr[k], adj_ptr[k + 1]):
        c = adj_c[e]
        if not con[c]:
            continue
        held = True
        if adj_j[e]:
            f0 += pw[c, 0]
            f1 += pw[c, 1]
            f2 += pw[c, 2]
            a = pw[c, 7]
        else:
            f0 -= pw[c, 0]
            f1 -= pw[c, 1]
            f2 -= pw[c, 2]
            a = pw[c, 6]
        m0 -= a * pw[c, 3]
        m1 -= a * pw[c, 4]
        m2 -= a * pw[c, 5]
    force[k, 0], force[k, 1], force[k, 2] = f0, f1, f2
    torque[k, 0], torque[k, 1], torque[k, 2] = m0, m1, m2
    has_contact[k] = held
    fnorm[k] = math.sqrt(((0.0 + f0 * f0) + f1 * f1) + f2 * f2) if held else 0.0


@njit(cache=True)
def _adjacency(pi, pj, n_part):
    """Each particle's pairs, in increasing pair order (a pair whose i and j are the same
    particle -- its periodic image -- listed as j, then as i: the serial loop's order).
    Returns ``(ptr (N + 1,), pair (2P,), is_j (2P,))``, a counting sort in O(P)."""
    n = pi.shape[0]
    ptr = np.zeros(n_part + 1, dtype=np.int64)
    for c in range(n):
        ptr[pi[c] + 1] += 1
        ptr[pj[c] + 1] += 1
    for k in range(n_part):
        ptr[k + 1] += ptr[k]
    fill = ptr[:-1].copy()
    pair = np.empty(2 * n, dtype=np.int64)
    is_j = np.empty(2 * n, dtype=np.bool_)
    for c in range(n):
        e = fill[pj[c]]
        pair[e] = c
        is_j[e] = True
        fill[pj[c]] += 1
        e = fill[pi[c]]
        pair[e] = c
        is_j[e] = False
        fill[pi[c]] += 1
    return ptr, pair, is_j


@njit(cache=True)
def _forces(kind, p, x, radii, cell, pi, pj, ps, bonded, active, ov_old, l_old, ft, fn, sliding,
            dtheta, turn, force, torque, sig, work, trial, kt_inc, rate_form):
    """Contact forces of every pair at the positions ``x``; updates the pair history.

    ``fn`` holds the normal forces of the last evaluation (those of ``ov_old``),
    which start each contact's increment.  Returns (sum |f|, active contacts).
    """
    n_part, d = x.shape
    if d == 3:
        ptr, pair, is_j = _adjacency(pi, pj, n_part)
        return _forces3(kind, p, x, radii, cell, pi, pj, ps, bonded, active, ov_old, l_old, ft, fn, sliding,
                        dtheta, turn, force, torque, sig, np.zeros(n_part, dtype=np.bool_), trial, kt_inc, rate_form,
                        np.empty((pi.shape[0], 9)), np.empty(pi.shape[0], dtype=np.bool_), ptr, pair, is_j,
                        np.empty(n_part))
    n_pairs = pi.shape[0]
    force[:, :] = 0.0
    torque[:, :] = 0.0
    sig[:, :] = 0.0
    l, nrm, dt, f0, fnew, n_old = work[0], work[1], work[2], work[3], work[4], work[5]
    total = 0.0
    n_active = 0
    for c in range(n_pairs):
        i, j = pi[c], pj[c]
        dist2 = 0.0
        for a in range(d):
            s = 0.0
            for b in range(d):
                s += cell[a, b] * ps[c, b]
            l[a] = x[j, a] - x[i, a] + s
            dist2 += l[a] * l[a]
        dist = math.sqrt(dist2)
        ov = radii[i] + radii[j] - dist
        if not bonded and ov <= 0.0:
            _separate(c, active, fn, sliding, ft, trial, kt_inc)
            for a in range(d):
                l_old[c, a] = l[a]
            ov_old[c] = ov
            continue
        inv_dist = 1.0 / dist
        for a in range(d):
            nrm[a] = l[a] * inv_dist
        r = 2.0 * radii[i] * radii[j] / (radii[i] + radii[j])
        ai = radii[i] - 0.5 * ov
        aj = radii[j] - 0.5 * ov
        if not active[c]:  # a new contact: its force from the overlap, no tangential force
            for a in range(d):
                f0[a] = 0.0
                dt[a] = 0.0
            f_n, slide, lost = update_contact(kind, p, 0.0, 0.0, 0.0, False, r, ov, dt, f0, math.nan, fnew)
            for a in range(d):
                trial[c, a] = fnew[a]
        else:
            fs0 = _carry_tangential(ft if rate_form else trial, l_old, c, nrm, dtheta, i, j, f0, n_old)
            # approach of the material contact points: their relative displacement,
            # the arms turned with their particles to second order, with a minus sign
            ai0 = radii[i] - 0.5 * ov_old[c]
            aj0 = radii[j] - 0.5 * ov_old[c]
            _arm_change(turn, i, n_old, ai0, dt, True)
            _arm_change(turn, j, n_old, aj0, dt, False)
            dn_dot = 0.0
            for a in range(d):
                dt[a] = -(l[a] - l_old[c, a]) + dt[a]
                dn_dot += dt[a] * nrm[a]
            for a in range(d):
                dt[a] -= dn_dot * nrm[a]
            f_n = normal_force(kind, p, ov, r)
            kt = increment_shear_stiffness(kind, p, ov_old[c], fn[c], fs0, sliding[c], r) if rate_form else kt_inc[c]
            for a in range(d):
                fnew[a] = f0[a] + kt * dt[a]
                trial[c, a] = fnew[a]
            f_n, slide, lost = coulomb_return(kind, p, f_n, fnew, math.nan)
        fn[c] = f_n
        sliding[c] = slide
        active[c] = not lost
        ov_old[c] = ov
        for a in range(d):
            l_old[c, a] = l[a]
            ft[c, a] = fnew[a]
        if lost:
            continue
        n_active += 1
        fmag = 0.0
        for a in range(d):
            fa = f_n * nrm[a] + fnew[a]
            fmag += fa * fa
            force[j, a] += fa
            force[i, a] -= fa
            for b in range(d):
                sig[a, b] += l[b] * fa
        total += math.sqrt(fmag)
        # torques: on i, (a_i n) x (-f); on j, (-a_j n) x f  (only f_t has a moment)
        if d == 2:
            m = nrm[0] * fnew[1] - nrm[1] * fnew[0]
            torque[i, 0] -= ai * m
            torque[j, 0] -= aj * m
        else:
            m0 = nrm[1] * fnew[2] - nrm[2] * fnew[1]
            m1 = nrm[2] * fnew[0] - nrm[0] * fnew[2]
            m2 = nrm[0] * fnew[1] - nrm[1] * fnew[0]
            torque[i, 0] -= ai * m0
            torque[i, 1] -= ai * m1
            torque[i, 2] -= ai * m2
            torque[j, 0] -= aj * m0
            torque[j, 1] -= aj * m1
            torque[j, 2] -= aj * m2
    return total, n_active


@njit(cache=True, inline="always")
def _advance1(i, x, v, w, theta, dtheta, turn, force, torque, inv_mass, inv_inertia, keep, damping, de, origin,
              speed):
    """Particle ``i``'s step (:func:`_advance`)."""
    d = x.shape[1]
    vv = 0.0
    for a in range(d):
        v[i, a] = keep * v[i, a] + _damped(force[i, a], v[i, a], damping) * inv_mass[i]
        vv += v[i, a] * v[i, a]
    speed[i] = math.sqrt(vv)
    for a in range(w.shape[1]):
        w[i, a] = keep * w[i, a] + _damped(torque[i, a], w[i, a], damping) * inv_inertia[i]
        dtheta[i, a] = w[i, a]
        theta[i, a] += w[i, a]
    _turn1(i, dtheta, turn)
    for a in range(d):
        f0 = 0.0
        for b in range(d):
            f0 += de[a, b] * (x[i, b] - origin[b])
        x[i, a] -= f0
    for a in range(d):
        x[i, a] += v[i, a]


@njit(cache=True, parallel=True)
def _advance(x, v, w, theta, dtheta, turn, force, torque, inv_mass, inv_inertia, keep, damping, de, origin, speed):
    """One step of every particle, in parallel (each writes its own entries): damped central differences (and, in a relaxation that creeps, a viscous
    part: ``keep`` the factor kept of the velocities), the rotation increment's
    ``Rot - I`` (:func:`_turns`), then the move: the affine ``(I - de)`` about the
    origin, then the fluctuation.  ``speed[i]``: the particle's displacement this step."""
    for i in prange(x.shape[0]):
        _advance1(i, x, v, w, theta, dtheta, turn, force, torque, inv_mass, inv_inertia, keep, damping, de,
                  origin, speed)


@njit(cache=True)
def _integrate(kind, p, x, v, w, theta, radii, mass, inertia, cell, origin, pi, pj, ps, bonded, active,
               ov_old, l_old, ft, fn, sliding, comps, stress_ctl, targets, remaining, stiffness, rate, beta, damping,
               tol, skin, max_steps, runaway, strain_acc, record_energy, energy, stress_scale, follow, trial, kt_inc,
               rate_form, commit):
    """Steps until converged (0), the Verlet list needs a rebuild (1), the step
    budget is spent (2) or the strain runs away (3).  Returns (status, steps,
    unbalanced ratio, stress error, largest loading rate used, stress (d, d)).

    A stress-controlled component moves at most ``rate`` per step, or ``follow * rate``
    while a strain-controlled one moves; the loading rate reported is that of the
    strain-controlled components, or of the servo where none moves.

    ``comps`` (n_sym, 2): the (row, column) of each controlled component
    (:func:`~granmech.mechanics.kinematics.voigt_pairs`)."""
    n_part, d = x.shape
    rot = w.shape[1]
    force = np.zeros((n_part, d))
    torque = np.zeros((n_part, rot))
    sig = np.zeros((d, d))
    dtheta = np.zeros((n_part, rot))
    turn = np.zeros((n_part, d, d))
    work = np.zeros((6, d))
    has_contact = np.zeros(n_part, dtype=np.bool_)
    n_comp = stress_ctl.shape[0]
    strain_ctl = False  # some component under strain control (the loading is a moving strain)
    for k in range(n_comp):
        if not stress_ctl[k]:
            strain_ctl = True
    de = np.zeros((d, d))
    moved = 0.0
    strained = 0.0
    cutoff = 2.0 * radii.max() + skin
    unbalanced = math.inf
    s_err = math.inf
    used_rate = 0.0
    sig_out = np.zeros((d, d))
    newcell = np.empty((d, d))
    inv_mass = 1.0 / mass
    inv_inertia = 1.0 / inertia
    fnorm = np.zeros(n_part)
    speed = np.zeros(n_part)
    if d == 3:  # the parallel force loop's per-pair outputs and each particle's pairs
        pw = np.empty((pi.shape[0], 9))
        con = np.empty(pi.shape[0], dtype=np.bool_)
        adj_ptr, adj_c, adj_j = _adjacency(pi, pj, n_part)
    for step in range(max_steps):
        if d == 2:
            vol = abs(cell[0, 0] * cell[1, 1] - cell[0, 1] * cell[1, 0])
        else:
            vol = abs(cell[0, 0] * (cell[1, 1] * cell[2, 2] - cell[1, 2] * cell[2, 1])
                      - cell[0, 1] * (cell[1, 0] * cell[2, 2] - cell[1, 2] * cell[2, 0])
                      + cell[0, 2] * (cell[1, 0] * cell[2, 1] - cell[1, 1] * cell[2, 0]))
        if d == 3:
            total, n_active = _forces3(kind, p, x, radii, cell, pi, pj, ps, bonded, active, ov_old, l_old, ft, fn,
                                       sliding, dtheta, turn, force, torque, sig, has_contact, trial, kt_inc,
                                       rate_form, pw, con, adj_ptr, adj_c, adj_j, fnorm)
        else:
            total, n_active = _forces(kind, p, x, radii, cell, pi, pj, ps, bonded, active, ov_old, l_old, ft,
                                      fn, sliding, dtheta, turn, force, torque, sig, work, trial, kt_inc, rate_form)
            has_contact[:] = False
            for c in range(pi.shape[0]):
                if active[c]:
                    has_contact[pi[c]] = True
                    has_contact[pj[c]] = True
            for i in range(n_part):
                s = 0.0
                for a in range(d):
                    s += force[i, a] * force[i, a]
                fnorm[i] = math.sqrt(s)
        for a in range(d):
            for b in range(d):
                sig_out[a, b] = 0.5 * (sig[a, b] + sig[b, a]) / vol
        # unbalanced-force ratio over the particles that carry contacts
        fsum = 0.0
        held = 0
        for i in range(n_part):
            if has_contact[i]:
                held += 1
                fsum += fnorm[i]
        mean_f = total / max(n_active, 1)
        unbalanced = (fsum / max(held, 1)) / mean_f if mean_f > 0 else math.inf
        s_err = 0.0
        moving = False
        for k in range(n_comp):
            a, b = comps[k, 0], comps[k, 1]
            if stress_ctl[k]:
                s_err = max(s_err, abs(sig_out[a, b] - targets[k]) / stress_scale)
            elif remaining[k] != 0.0:
                moving = True
        if record_energy:  # kinetic (velocities at the step: leapfrog's mean) and bond energy
            e = 0.0
            for i in range(n_part):
                for a in range(d):
                    vs = v[i, a] + 0.5 * force[i, a] / mass[i]
                    e += 0.5 * mass[i] * vs * vs
                for a in range(rot):
                    ws = w[i, a] + 0.5 * torque[i, a] / inertia[i]
                    e += 0.5 * inertia[i] * ws * ws
            energy[step, 0] = e
            u = 0.0
            for c in range(pi.shape[0]):
                u += 0.5 * fn[c] * fn[c] / p[0]
                for a in range(d):
                    u += 0.5 * ft[c, a] * ft[c, a] / p[1]
            energy[step, 1] = u
        # (stresses to a tenth of the tolerance: a servo that stops as soon as it is
        # within it undershoots every increment alike, and the bias adds up along a path)
        if not moving and unbalanced <= tol and s_err <= 0.1 * tol:
            return _CONVERGED, step, unbalanced, s_err, used_rate, sig_out
        # the cell: strain increment of this step (compression positive, tensor); a servo
        # follows a moving strain up to SERVO_FOLLOW times its rate, else it is the loading
        de[:, :] = 0.0
        big = 0.0
        limit = follow * rate if moving else rate
        for k in range(n_comp):
            a, b = comps[k, 0], comps[k, 1]
            if stress_ctl[k]:
                if stiffness[k] > 0:
                    e_k = beta * (targets[k] - sig_out[a, b]) / stiffness[k]
                else:
                    e_k = 0.0
                e_k = min(max(e_k, -limit), limit)
                if not moving:  # the servo is the loading
                    used_rate = max(used_rate, abs(e_k))
            else:
                e_k = min(max(remaining[k], -rate), rate)
                remaining[k] -= e_k
                used_rate = max(used_rate, abs(e_k))
            if a == b:
                de[a, a] = e_k
            else:  # engineering shear -> tensor
                de[a, b] = 0.5 * e_k
                de[b, a] = 0.5 * e_k
            strain_acc[k] += e_k
            big = max(big, abs(strain_acc[k]))
        if big > runaway:
            return _RUNAWAY, step, unbalanced, s_err, used_rate, sig_out
        # the law's increment spans commit[0] of the strain moved: then the present state
        # starts the next span -- while a strain-controlled component moves, unless less
        # than that is left to move (the last span takes the rest of the loading and the
        # relaxation at its end); under stress control alone, whenever the servo has moved
        # that much; in the relaxation after a moving strain (viscous after commit[4]
        # steps), when the servo has moved STALL_STRAIN times that much since the loading
        # ended or STALL_STEPS more steps have passed (the packing creeps: module doc).
        # commit[1] carries the strain moved since the last start, commit[2] the steps,
        # commit[3] whether the loading moves, across calls; commit[4] is the solver's
        # viscous_after, commit[5] the factor kept of the velocities
        if not rate_form:
            step_strain = 0.0
            for a in range(d):
                for b in range(d):
                    step_strain = max(step_strain, abs(de[a, b]))
            commit[1] += step_strain
            commit[2] += 1.0
            if moving:
                left = 0.0
                for k in range(n_comp):
                    if not stress_ctl[k]:
                        left = max(left, abs(remaining[k]))
                start = commit[1] >= commit[0] and left >= commit[0]
                commit[3] = 1.0
            elif strain_ctl:
                if commit[3] != 0.0:  # the loading has just ended: count the relaxation from here
                    commit[1] = commit[2] = commit[3] = 0.0
                if commit[2] >= commit[4] and commit[5] == 1.0:  # damp the drift (see the module doc)
                    commit[5] = 1.0 - STALL_VISCOUS
                start = commit[1] >= STALL_STRAIN * commit[0] or commit[2] >= commit[4] + STALL_STEPS
            else:
                start = commit[1] >= commit[0]
            if start:
                _commit(kind, p, pi, pj, radii, active, ov_old, fn, ft, sliding, trial, kt_inc)
                commit[1] = 0.0
                commit[2] = 0.0
                commit[5] = 1.0
        # particles: damped central differences (and, in a relaxation that creeps, a
        # viscous part: commit[5] the factor kept of the velocities each step)
        _advance(x, v, w, theta, dtheta, turn, force, torque, inv_mass, inv_inertia, commit[5], damping, de,
                 origin, speed)
        step_max = 0.0
        for i in range(n_part):
            step_max = max(step_max, speed[i])
        for a in range(d):
            for b in range(d):
                s = 0.0
                for k in range(d):
                    s += de[a, k] * cell[k, b]
                newcell[a, b] = cell[a, b] - s
        cell[:, :] = newcell
        moved += step_max
        for a in range(d):
            for b in range(d):
                strained += abs(de[a, b])
        if not bonded and 2.0 * moved + strained * cutoff * d > skin:
            return _REBUILD, step + 1, unbalanced, s_err, used_rate, sig_out
    return _BUDGET, max_steps, unbalanced, s_err, used_rate, sig_out


def kernel_threads_for(threads, n_pairs: int) -> int:
    """The threads the compiled loops run a packing of ``n_pairs`` pairs on: ``threads``
    (None: every usable core, :func:`granmech.runtime.threads.default_threads`), but at most one
    per :data:`PAIRS_PER_THREAD` pairs -- a smaller packing runs on fewer, or one."""
    return max(1, min(check_threads(threads), n_pairs // PAIRS_PER_THREAD))


def _integrate_chunk(threads, *args):
    """:func:`_integrate` on :func:`kernel_threads_for` threads (its results do not depend
    on them), with Ctrl-C noticed when the chunk ends (see :mod:`granmech.runtime.interrupts`),
    never inside the compiled call."""
    with kernel_threads(kernel_threads_for(threads, args[11].shape[0])), compiled():
        return _integrate(*args)


@njit(cache=True)
def _commit(kind, p, pi, pj, radii, active, ov_old, fn, ft, sliding, trial, kt_inc):
    """Start a new span of the law's increment at the present state (see the module doc):
    the trial tangential force of every active pair is its force, and its tangential
    stiffness is the increment's from this state (as Newton's next increment starts)."""
    for c in range(pi.shape[0]):
        if not active[c]:
            continue
        i, j = pi[c], pj[c]
        fs = 0.0
        for a in range(ft.shape[1]):
            trial[c, a] = ft[c, a]
            fs += ft[c, a] * ft[c, a]
        r = 2.0 * radii[i] * radii[j] / (radii[i] + radii[j])
        kt_inc[c] = increment_shear_stiffness(kind, p, ov_old[c], fn[c], math.sqrt(fs), sliding[c], r)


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
        require(0 < self.tolerance <= 1e-1, f"relaxation tolerance must be in (0, 0.1], got {self.tolerance}")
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
        # large packings: the increment runs on a copy renumbered along a Morton curve
        perm = _morton_order(pk0) if pk0.n_particles >= self.spatial_order_from else None
        if perm is None:
            pk_run = pk0
        else:
            new_of_old = np.empty_like(perm)
            new_of_old[perm] = np.arange(len(perm))
            h_i, h_j, h_shift, h_ft, h_l, h_trial = _renumber(new_of_old, history[0], history[1], history[2],
                                                              history[3], history[8], history[9])
            history = (h_i, h_j, h_shift, h_ft) + tuple(history[4:8]) + (h_l, h_trial, history[10])
            bonds = tuple(_renumber(new_of_old, *bonds))
            pk_run = Packing.create(pk0.positions[perm], pk0.radii[perm], cell, origin=origin, wrap=False)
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
            why = ("the strain ran past {:g} without reaching the targets: no quasi-static state near".format(
                RUNAWAY_STRAIN) if status == _RUNAWAY else f"not relaxed within {MAX_STEPS} steps")
            rec = Increment(ss.stress, ss.strain, 1.0 - pk0.volume / ss.initial_volume, stress_ratio(ss.stress),
                            0.0, 0.0, steps, float(unbalanced), False,
                            f"failure at stress ratio {stress_ratio(ss.stress):.4g}: {why}")
            return ss, rec
        nxt, rec = self._record(ss, pk_new, i, j, shift, ft, fn, sliding, active, theta, strain_acc, steps,
                                float(unbalanced), float(s_err))
        rec = replace(rec, inertial_number=float(used * dmean * math.sqrt(rho / mean_p)),
                      unbalanced_ratio=float(unbalanced))
        if self.polish:
            polished, rec = self._polish(nxt, rec, ctl, targets, stress_ctl, n_sym)
            return (ss if polished is None else polished), rec
        return nxt, rec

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
        the stiffness of four contacts at that pressure, so that the first contacts of a
        loose packing are integrated stably.  Friction acts throughout: particles that
        touch cannot slide past each other freely, so one-size disks do not order into a
        crystal as they do under frictionless compaction (docs/conventions.md).

        Returns
        -------
        SystemState
            The relaxed state (stress of Eq. 13, tangential forces carried).
        """
        require(packing.periodic, "compaction needs a periodic cell")
        require(math.isfinite(pressure) and pressure > 0, f"pressure must be positive (Pa), got {pressure}")
        d, n = packing.dim, packing.n_particles
        _, _, n_sym = macro_basis(d)
        kind, params = self.law.kernel_parameters(d)
        radii = np.ascontiguousarray(packing.radii, dtype=float)
        dmean = 2.0 * float(radii.mean())
        fn_ref = pressure * dmean ** (d - 1)
        k_ref = float(self.law.normal_stiffness(np.array([fn_ref]), np.array([0.5 * dmean]), d)[0])
        kt_ratio = self.law.ks / self.law.kn if self.bonded else self.law.stiffness_ratio
        floor = 4.0 * (1.0 + kt_ratio) * k_ref * self.mass_scale
        rho = floor / float(np.mean(packing.particle_volumes))
        rate = self.inertial_number / (dmean * math.sqrt(rho / pressure))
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
