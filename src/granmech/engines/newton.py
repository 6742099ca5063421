"""The Newton engine: exact static equilibrium of every increment (the reference).

Unknowns (see :mod:`granmech.mechanics.kinematics`): particle translations and
rotations ``q`` and the macroscopic strain components ``e``.  The contact approach of
an increment is ``B_q dq + B_e de``; the contact law turns it into forces; the residual
is the external load minus ``B^T f`` (Eqs. 32-33 for the particles, Eq. 13 for the
cell).  The two methods differ only in which unknowns are free:

* ``simulation`` (the computer simulation method, Appendix I): every particle that is
  held by its contacts is free; the skew strain (a rigid rotation of the cell) is
  fixed at zero; one particle's translation is fixed (periodic translation mode).
  Rigid-body modes are thus removed explicitly -- no penalty.
* ``uniform-strain`` (Eqs. 7-16): no particle unknowns (fluctuations held at zero);
  the skew strain -- the mean particle rotation -- is free and closed by moment
  balance (zero skew stress).
* ``particle`` and ``pair`` (the kinematic hypotheses of
  :mod:`~granmech.mechanics.local_fluctuations`): uniform strain plus a fluctuation
  field ``dq = Phi a``, Phi built once per increment from the tangent at its start
  and held fixed through its iterations; the unknowns are the amplitudes ``a`` and
  the strain, solved on the reduced (Galerkin) system ``[Phi; I]^T K [Phi; I]``
  (:func:`reduced_factor`).  Skew strain, contact set and status as in uniform
  strain.  See ``docs/hypotheses.md``, "Loading paths with the kinematic hypotheses".

Iterations (the paper used the initial-stress method: a constant stiffness, excess
forces applied back as loads; granmech solves the same residual by Newton, in a
handful of iterations instead of tens, and for linear contacts in one):

1. With the sliding limits ``c = mu f_n`` frozen, an increment of the frictional
   law is the minimum of a convex energy: the normal force-overlap potential of
   every contact plus an elastic-plastic tangential spring capped at ``c``, minus
   the work of the applied loads.  Newton steps on it use its Hessian, the symmetric
   tangent of the law (sliding contacts keep no tangential stiffness), and a line
   search for the minimum along the step (the directional derivative is monotone,
   so stick/slip switches and contacts lost and regained cannot make it cycle).
2. Sliding can leave mechanisms -- a disk whose contacts all slide spins freely, two
   such disks counter-rotate like gears -- so the steps are Levenberg-Marquardt
   damped (a floor of 1e-8 of the elastic diagonal where contacts slide; more where
   a factorization fails), and the line search sizes the step along the mechanism.
3. Newton with the exact (non-symmetric) tangent of the law is tried first, at the
   predictor, and kept while it at least halves the residual: quadratic convergence
   once the status has settled.  Where it does not, two steps on the frozen problem
   follow (``inner_steps``), the limits are set to ``mu f_n`` of the iterate, and the
   exact step is tried again.
4. Pairs with a gap below :data:`NEAR_GAP` join the increment as lost contacts, so
   particles that move meet their neighbours within the increment.  Where the energy
   still decreases beyond the reach of one increment (2 % of the mean radius), there
   is no equilibrium nearby: the increment is flagged ``unstable`` and
   :meth:`IncrementSolver.relax` lets the network rearrange by partial increments.

Converged means every particle is in force and moment equilibrium -- the largest
unbalanced force at most ``tolerance`` times the mean contact force, the largest
unbalanced moment at most ``tolerance`` times mean force x mean radius -- and the
stress-controlled components within ``tolerance`` of their targets (relative to the
largest stress).  For ``particle`` and ``pair`` the particles are balanced in the
projected sense only: the unbalanced forces and moments weighted by each field
(``Phi^T r``, relative to the same field weighted by the mean contact force and mean
force x mean radius: a weighted mean of the particles' relative imbalances), with
the stress as above.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ..contacts import ContactSet, detect_contacts, refresh_geometry
from ..errors import GranmechError, require
from ..laws.base import ContactState, contact_stiffness_matrices
from ..packing import Packing
from ..mechanics.assembly import assemble, internal_forces, macro_stiffness, stiffness_tensor, stress
from ..mechanics.kinematics import (macro_basis, macro_coordinates, macro_operator, particle_operators, rotation_dofs,
                                    strain_tensor)
from ..runtime.threads import one_blas_thread
from ..mechanics.solvers import NotPositiveDefinite, Singular
from ..mechanics.system import (NEAR_GAP, Control, Increment, SystemState, _stress_tensor, boundary_areas,
                                fitted_strain, free_particle_dofs, increment_contact_fractions, rigid_body_gauge,
                                stress_ratio, stress_volume, METHODS)
from .newton_algebra import (LS_GUARD, factorize_tangent, line_search_offset, project_on_fields, reduced_factor,
                             stabilised_free_block, weights_of_fields)
from .newton_records import IncrementData, Iterate, concat_contacts, concat_states, row_keys, state_record


#: The kinematic hypotheses a path takes besides the paper's two methods: uniform
#: strain plus the fluctuation field of each increment's start tangent
LOCAL_METHODS = ("particle", "pair")

#: Every method an :class:`IncrementSolver` (and a run's ``[solver] methods``) takes
PATH_METHODS = METHODS + LOCAL_METHODS


@dataclass
class IncrementSolver:
    """Solve increments of either method on a shared system.

    Parameters
    ----------
    law : contact law
    method : {'simulation', 'uniform-strain', 'particle', 'pair'}
    tolerance : float
        Relative equilibrium tolerance (see module docstring); default 1e-6.
    max_iterations : int
        Per increment (default 30).  An increment that has not converged by then is
        cheaper to retry at half the size: on preset A's biaxial test 30 took 7.7 s
        against 8.6 s for 50 (8.7 and 11.5 s on a variant of the assembly that differs
        by round-off, which changes the path), the peak within 0.6 %.
    detect_new_contacts : bool, optional
        Add contacts where gaps close at the end of each increment.  Default: for the
        simulation with a frictional law (bonded contacts never change; the uniform
        strain model keeps its contact set, losing contacts only).
    geometric : bool
        Off (default, as in the paper): each increment is small-strain -- equilibrium
        and the stress of Eq. 13 on the configuration at the start of the increment,
        coordinates updated at its end.  On: forces are balanced on the deformed
        configuration of the increment, so the initial contact forces' geometric
        effect (Kuhn & Chang 2006) enters the response, and its geometric stiffness
        (:mod:`~granmech.mechanics.geometric`) the Newton tangent: the exact tangent of
        frictional laws, every tangent of bonded ones (frictional laws keep the
        symmetric tangent of their frozen problem).
    max_lost_per_increment : float
        An increment whose solution loses more than this fraction of the contacts is
        rejected as a jump to a distant equilibrium (the driver then takes smaller
        increments, or relaxes through the instability, see :meth:`relax`).
    backend : str, optional
        Sparse solver backend (see :mod:`granmech.mechanics.solvers`).
    inner_steps : int
        Newton steps on the convex problem of frozen sliding limits before the limits
        are updated (default 2: on preset A's biaxial test and the YADE triaxial, 2
        took 0.86x and 0.64x the iterations of 4; 1 took fewer iterations but more
        factorizations).  Rearrangement steps (:meth:`relax`) take 4.
    rotational : RotationalSprings, optional
        Contact couples against the relative rotation of the particles (Eqs. 5-6, a
        :class:`~granmech.laws.RotationalSprings`), off by default as in the paper.
        Linear springs: each active contact's couple grows by ``G (dw_i - dw_j)``
        (Eq. 2) in an increment and is released when the contact is lost; new
        contacts start without a couple.  They act in the simulation only (in the
        uniform strain model every particle rotates alike).
    """

    law: object
    method: str = "simulation"
    tolerance: float = 1e-6
    max_iterations: int = 30
    detect_new_contacts: bool | None = None
    backend: str | None = None
    max_lost_per_increment: float = 0.05
    geometric: bool = False
    rotational: object = None
    inner_steps: int = 2

    def __post_init__(self):
        require(self.method in PATH_METHODS,
                f"unknown method {self.method!r}; use one of {', '.join(PATH_METHODS)}")
        require(self.tolerance > 0, "tolerance must be positive")
        require(not (self.geometric and self.method in LOCAL_METHODS),
                f"the geometric stiffness is not for the {self.method} hypothesis (its fields need a "
                "symmetric tangent); use simulation or uniform-strain")
        if self.detect_new_contacts is None:
            self.detect_new_contacts = (self.method == "simulation"
                                        and np.isfinite(getattr(self.law, "friction_coefficient", np.inf)))

    # ---------------------------------------------------------------- helpers
    @property
    def _local(self) -> bool:
        """A kinematic hypothesis: uniform strain plus a fluctuation field."""
        return self.method in LOCAL_METHODS

    @property
    def _springs(self):
        """The active rotational springs (simulation, particle, pair), or None."""
        rot = self.rotational
        return rot if self.method != "uniform-strain" and rot is not None and rot.active else None

    def _for_method(self, control: Control, d: int) -> Control:
        """The control with the skew components as the method needs them (the
        hypotheses keep the skew strain free, as uniform strain)."""
        return control.for_method("uniform-strain" if self._local else self.method, d)

    def _tangent(self, state: ContactState, contacts: ContactSet, radii, consistent: bool = True):
        kn, kt = self.law.stiffness(state, contacts, radii, consistent=consistent)
        return kn, kt, contact_stiffness_matrices(kn, kt, contacts.normal)

    @one_blas_thread()
    def step(self, ss: SystemState, control: Control, partial: bool = False) -> tuple[SystemState, Increment]:
        """One increment: iterate to equilibrium, then update coordinates and contacts.

        Returns the new state and the record; when the increment does not converge the
        returned state is the *old* one and ``record.converged`` is False, with the
        reason in ``record.message`` (failure is data, not an exception), and
        ``record.unstable`` set where the energy of the increment keeps decreasing
        beyond the reach of one increment (no equilibrium nearby: the network must
        rearrange).  With ``partial`` such an increment is taken anyway, up to that
        reach, and the state advanced (a step of :meth:`relax`).

        Iterations (see the module docstring): at each iterate the sliding limits are
        frozen at ``mu f_n`` of the iterate; the increment is then the minimum of a
        convex energy whose Hessian is the symmetric tangent of
        :meth:`~granmech.laws.HertzMindlin.increment_tangent`.  A Newton direction of
        that energy (Levenberg-Marquardt damped where the tangent is singular: a
        particle whose contacts all slide) is searched for the minimum along it
        (the directional derivative is monotone there), and the limits are updated.
        The increment's fixed data are an :class:`IncrementData` (:meth:`_increment`), its
        start the secant predictor (:meth:`_predicted`), the iterations :meth:`_iterate`,
        on two levels.  With the sliding limits ``cap`` frozen, Newton steps with a line
        search minimise the convex energy of the increment (robust: mechanisms, contacts
        lost and regained, stick/slip switches).  When that has converged (or after
        ``inner_steps`` steps) the limits are set to mu f_n of the iterate, and Newton
        with the exact tangent is tried, kept while it at least halves the residual
        (quadratic once the status has settled).  The first iterate is evaluated with
        the true law, its limits mu f_n then frozen: the exact Newton step is tried
        first (from the secant predictor it usually converges directly), the frozen
        problem is the fall-back.  (Freezing the limits of the start of the increment
        instead, and converging that problem first, took 1.5x the iterations on preset
        A's biaxial test and 2.7x on the YADE triaxial.)
        """
        origin = ss
        if self.detect_new_contacts:
            # pairs within reach (gap below the NEAR_GAP of the radii sum) join the
            # increment as lost contacts: a particle that moves meets its neighbours
            # within the increment, not only at its end
            ss = self._with_near_pairs(ss)
        inc = self._increment(ss, control, origin)
        if isinstance(inc, Increment):  # (no increment to iterate: the reason)
            return origin, inc
        q, e, load = self._predicted(inc, ss, partial)
        out = self._iterate(inc, origin, q, e, partial)
        if isinstance(out, Increment):
            return origin, out
        q, e, cur, it, converged = out
        n, nd, st0 = inc.n, inc.nd, inc.st0
        if partial and not converged:
            nxt, rec = self._advance(ss, cur.state, q.reshape(n, nd), e, inc.held, it, cur.residual, cur.config)
            return nxt, replace(rec, converged=False, message="rearrangement step")
        if not converged:
            return origin, self._failed(origin, it, cur.residual, f"no equilibrium after {self.max_iterations} iterations")
        new = cur.state
        kept = origin.contacts.n_contacts
        newly_lost = float(np.mean((new.lost & ~st0.lost)[:kept])) if kept else 0.0
        if newly_lost > self.max_lost_per_increment and not partial:
            return origin, self._failed(origin, it, cur.residual, f"the contact network jumped ({100 * newly_lost:.1f}% "
                                        "of the contacts lost in one increment)")
        nxt, rec = self._advance(ss, new, q.reshape(n, nd), e, inc.held, it, cur.residual, cur.config)
        return replace(nxt, predictor=(q, e, load)), rec

    def _increment(self, ss: SystemState, control: Control, origin: SystemState):
        """The fixed data of one increment from ``ss`` (an :class:`IncrementData`), or the
        record of why there is none to iterate."""
        pk, cs, st0 = ss.packing, ss.contacts, ss.contact_state
        d, n = pk.dim, pk.n_particles
        nd = d + rotation_dofs(d)
        vol = pk.volume
        radii = pk.radii
        ctl = self._for_method(control, d)
        free_e = ctl.stress_controlled
        target = macro_coordinates(ss.stress) + np.where(free_e, ctl.increment, 0.0)
        e = np.where(free_e, 0.0, ctl.increment)
        stress_scale = max(np.abs(target).max(), np.abs(ss.stress).max(), 1e-300)
        f_ext = np.zeros((n, nd))
        finite = not pk.periodic
        if finite:
            # finite specimen (Eqs. 32-33): the stress acts through external forces on
            # the boundary particles, F = M = 0 on all others; no cell unknowns
            require(self.method == "simulation", f"the {self.method} method needs a periodic cell")
            _, _, n_sym = macro_basis(d)
            require(bool(free_e[:n_sym].all()), "a finite specimen is stress controlled only")
            areas, vol = boundary_areas(pk.positions)
            sig_target = _stress_tensor(target, d)
            f_ext[:, :d] = -areas @ sig_target  # F_p = -sigma a_p (sigma symmetric)
            free_e = np.zeros_like(free_e)
            e = np.zeros_like(e)
        springs = self._springs
        g_spring = m_start = None
        if springs is not None:  # G_ij of Eq. 6 and the couples at the start (Eq. 5)
            g_spring = springs.matrices(cs.normal)
            m_start = st0.moment if st0.moment is not None else np.zeros((cs.n_contacts, rotation_dofs(d)))
        gauge = None
        if self.method == "simulation":
            held, free_q = self._free_dofs(st0, cs, radii, pk.periodic)
            if not held.any():
                return self._failed(origin, 0, np.inf, "no particle is held by its contacts")
            # the dofs fixed against rigid-body motion, kept for the whole increment
            gauge = (rigid_body_gauge(pk.positions, np.flatnonzero(held), nd) if finite
                     else np.setdiff1d(np.flatnonzero(np.repeat(held, nd)), free_q))
            free_q = free_q[~np.isin(free_q, gauge)]
        else:
            held = np.zeros(n, dtype=bool)
            free_q = np.zeros(0, dtype=np.int64)
        fields = field_weights = None
        if self._local:
            # Phi of the tangent at the start of the increment, fixed through it: every
            # particle dof moves (dq = Phi a), none is balanced on its own
            from ..mechanics.local_fluctuations import loading_fields

            try:
                fields = loading_fields(self.method, pk, cs, st0, self.law, springs)
            except GranmechError as exc:
                return self._failed(origin, 0, np.inf, str(exc))
            free_q = np.arange(n * nd)
            field_weights = weights_of_fields(fields, n, nd, d, float(radii.mean()))
        b_i, b_j = particle_operators(cs.contact_vector_i, cs.contact_vector_j)
        return IncrementData(ss, ctl, d, n, nd, vol, radii, free_e, target, e, stress_scale, f_ext.ravel(), b_i, b_j,
                          macro_operator(cs.branch), g_spring, m_start, held, free_q, gauge, fields, field_weights,
                          float(getattr(self.law, "friction_coefficient", np.inf)))

    def _couple_k(self, inc: IncrementData, state: ContactState):
        """The rotational springs' G_ij of the contacts not lost (None without springs)."""
        return None if inc.g_spring is None else np.where(state.lost[:, None, None], 0.0, inc.g_spring)

    def _predicted(self, inc: IncrementData, ss: SystemState, partial: bool):
        """(q, e, load): the start of the iterations -- the last increment's solution
        scaled to this control (the secant predictor), else zero fluctuations -- and the
        control in stress units; sets the increment's damping metric and reach."""
        cs, st0, radii, vol, ctl = ss.contacts, inc.st0, inc.radii, inc.vol, inc.ctl
        n, nd, d = inc.n, inc.nd, inc.d
        q = np.zeros(n * nd)
        e = inc.e0.copy()
        frictional = np.isfinite(inc.mu)
        # the elastic (all-stick) tangent: its diagonal is the damping metric of
        # frictional increments (for bonded contacts, whose tangent never changes, the
        # tangent's own diagonal), its macroscopic block the moduli of the load
        k_elastic = self._tangent(st0, cs, radii, False)[2]
        elastic = (assemble(cs, k_elastic, vol, self._couple_k(inc, st0), particles=inc.free_q.size > 0)
                   if frictional else None)
        macro_diag = np.diag(elastic.macro if frictional else
                             macro_stiffness(stiffness_tensor(cs.branch, k_elastic, vol), vol))
        # the control increment in stress units (Pa): stress components as they are,
        # strain components times their elastic modulus C_mm (Eq. 8), so that the
        # predictor's projection weighs a mixed control by what each part does (a path's
        # 1e-4 Pa correction of a held stress is nothing beside the stress 2e-5 of axial
        # strain makes; in raw units it outweighed it 25-fold)
        load = np.where(ctl.stress_controlled, ctl.increment, ctl.increment * macro_diag / vol)
        if ss.predictor is not None and ss.predictor[0].shape == q.shape and not partial:
            # start from the last increment's solution scaled to this control
            pq, pe, pload = ss.predictor
            scale = float(np.dot(pload, load)) / max(float(np.dot(pload, pload)), 1e-300)
            if 0.0 < scale < 10.0:
                if inc.fields is not None:  # (last increment's fluctuations, in this one's fields)
                    pq = project_on_fields(inc.fields, pq, n, nd, d, float(radii.mean()))
                q[inc.free_q] = pq[inc.free_q] * scale
                e = np.where(inc.free_e, pe * scale, e)
        if frictional:  # the damping metric (see k_elastic above)
            diag_q, diag_e = elastic.particle.diagonal(), macro_diag
            inc.metric_q = np.maximum(diag_q, 1e-12 * max(diag_q.max(initial=0), 1e-300))
            inc.metric_e = np.maximum(diag_e, 1e-12 * max(diag_e.max(), 1e-300))
        # how far one increment may reach: a particle moves at most 2 % of the mean
        # radius, the strain at most what changes the stress by its own level
        # elastically (beyond, the linearised contact geometry of an increment, with
        # its fixed contact list, no longer describes the network)
        # (bonded contacts never change: their increment is one linear solve, any size)
        inc.reach_q = 0.02 * float(radii.mean()) if frictional else np.inf
        inc.reach_e = inc.stress_scale * vol / max(float(inc.metric_e.max()), 1e-300) if frictional else np.inf
        return q, e, load

    def _evaluate(self, inc: IncrementData, q, e, free_q, cap=None) -> Iterate:
        """Contact update, residuals on the free dofs and the relative residual.

        The approach of the contacts comes from the kinematics of the start of the
        increment (B).  With ``geometric`` the forces are balanced on the *deformed*
        configuration (branch vectors, arms, normals and volume of the trial
        state); otherwise on the start configuration (small-strain increment).
        """
        ss, cs, st0, n, nd, d, vol = inc.ss, inc.ss.contacts, inc.st0, inc.n, inc.nd, inc.d, inc.vol
        qq = q.reshape(n, nd)
        approach = (np.einsum("cda,ca->cd", inc.b_i, qq[cs.i]) + np.einsum("cda,ca->cd", inc.b_j, qq[cs.j])
                    + inc.b_e @ e)
        state = self.law.update(st0, cs, inc.radii, approach, cap=cap)
        if inc.g_spring is not None:  # Eq. 5 on the relative rotation (Eq. 2); none where lost
            turn = np.einsum("crs,cs->cr", inc.g_spring, qq[cs.i, d:] - qq[cs.j, d:])
            state = replace(state, moment=np.where(state.lost[:, None], 0.0, inc.m_start + turn))
        if self.geometric:
            config = self._configure(ss, qq, e)
            cs_new, vol_new = config[1], config[0].volume
            state_new = state.rotated_to(cs_new.normal)
        else:
            config, cs_new, vol_new, state_new = None, cs, vol, state
        g_q, g_e = internal_forces(cs_new, state_new.forces(cs_new.normal), vol_new, state_new.moment)
        r_q = (inc.f_ext - g_q)[free_q]
        r_e = (vol_new * inc.target - g_e)[inc.free_e]
        active = ~state.lost
        fmean = float(np.abs(state.normal_force[active]).mean()) if active.any() else 1.0
        if inc.fields is not None:  # projected (Galerkin) balance of the particles
            res_f = float(np.max(np.abs(inc.fields.T @ r_q) / (fmean * inc.field_weights), initial=0.0))
        else:
            kinds = inc.kinds_all[free_q]
            res_f = max(np.abs(r_q[kinds < d]).max(initial=0.0) / fmean,
                        np.abs(r_q[kinds >= d]).max(initial=0.0) / (fmean * inc.mean_radius))
        res_s = float(np.abs(r_e).max(initial=0.0)) / (vol_new * inc.stress_scale)
        return Iterate(state, approach, r_q, r_e, max(res_f, res_s), config)

    def _iterate(self, inc: IncrementData, origin: SystemState, q, e, partial: bool):
        """The iterations of one increment from ``(q, e)`` (their two levels: :meth:`step`):
        ``(q, e, the last iterate, iterations, converged)``, or the record of a failure."""
        def evaluate(q, e, free_q, cap=None):
            return self._evaluate(inc, q, e, free_q, cap)

        mu, frictional = inc.mu, np.isfinite(inc.mu)
        free_q = inc.free_q
        cur = evaluate(q, e, free_q)
        cap = mu * cur.state.normal_force if frictional else None
        fresh = True  # cap is mu f_n of the iterate: cur is the true residual
        damping = 0.0
        inner = 0
        it = 0
        converged = False
        translation = inc.kinds_all[free_q] < inc.d
        for it in range(1, self.max_iterations + 2):
            if not np.isfinite(cur.residual):
                return self._failed(origin, it, cur.residual, "iterations diverged")
            if not fresh and (cur.residual <= 0.5 * self.tolerance or inner >= (4 if partial else self.inner_steps)):
                cap, inner, fresh = mu * cur.state.normal_force, 0, True
                cur = evaluate(q, e, free_q, cap)
            if fresh and cur.residual <= self.tolerance:
                converged = True
                break
            if it > self.max_iterations:
                break
            if self.method == "simulation" and it > 1:
                # particles that lost every contact in this iteration are frozen (they
                # carry no force); rattlers that a closing gap has loaded are freed
                _, free_now = self._free_dofs(cur.state, inc.ss.contacts, inc.radii, inc.ss.packing.periodic)
                free_now = free_now[~np.isin(free_now, inc.gauge)]
                if free_now.size != free_q.size or not np.array_equal(free_now, free_q):
                    free_q = free_now
                    if free_q.size == 0:
                        return self._failed(origin, it, cur.residual, "the iterations lost every contact")
                    translation = inc.kinds_all[free_q] < inc.d
                    cur = evaluate(q, e, free_q, cap)
            # sliding contacts can leave mechanisms (a disk whose contacts all slide
            # spins freely; two such disks can counter-rotate like gears): a floor on
            # the damping keeps their steps finite, the line search sizes them
            floor = 1e-8 if cur.state.sliding.any() else 0.0
            if frictional and fresh:
                trial = self._exact_newton(evaluate, inc.st0, inc.ss.contacts, inc.radii, inc.vol, cur, q, e, free_q,
                                           inc.free_e, max(damping, floor), inc.metric_q, inc.metric_e, translation,
                                           inc.reach_q, inc.reach_e, self._couple_k(inc, cur.state), inc.fields)
                if trial is not None and trial[2].residual < 0.5 * cur.residual:
                    q, e, cur = trial
                    cap = mu * cur.state.normal_force
                    continue
            inner += 1
            fresh = not frictional
            step = self._damped_step(inc, evaluate, origin, it, cur, q, e, free_q, cap, max(damping, floor),
                                     translation)
            if isinstance(step, Increment):
                return step
            if step is None:  # (a mechanism: damp more, as Levenberg-Marquardt does)
                damping = max(10.0 * damping, 1e-6)
                continue
            t, q_t, e_t, beyond, trial = step
            if beyond:
                if not partial:
                    return replace(self._failed(
                        origin, it, cur.residual, "no equilibrium near the start of the increment (the load "
                        "exceeds what the contact network carries, or it must rearrange)"), unstable=True)
                q, e = q_t, e_t
                cur, fresh = evaluate(q, e, free_q), True
                break
            q, e = q_t, e_t
            damping = damping / 10.0 if t >= 0.5 else max(10.0 * damping, 1e-6) if t < 0.05 else damping
            if damping < 1e-9:
                damping = 0.0
            cur = trial if trial is not None else evaluate(q, e, free_q, cap)
        if converged or it > self.max_iterations:
            it -= 1  # the last pass only tested convergence
        if partial and not converged and not fresh:
            cur = evaluate(q, e, free_q)
        return q, e, cur, it, converged

    def _damped_step(self, inc: IncrementData, evaluate, origin, it: int, cur: Iterate, q, e, free_q, cap,
                     damping: float, translation):
        """One damped Newton step of the frozen-limits problem and its line search: the
        search's result, None for a mechanism (damp more), or the record of a failure."""
        cs = inc.ss.contacts
        asm = assemble(cs, self.law.increment_tangent(inc.st0, cs, inc.radii, cur.approach, cap=cap), inc.vol,
                       self._couple_k(inc, cur.state), particles=free_q.size > 0)
        if self.geometric and not np.isfinite(inc.mu):  # (frictional: in the exact tangent only)
            asm = self._with_geometric(asm, cs, cur.state)
        on = (lambda metric, free: None if metric is None else metric[free])  # the metric on free dofs
        try:
            dq, de = self._solve(asm, free_q, inc.free_e, cur.r_q, cur.r_e, damping,
                                 on(inc.metric_q, free_q), on(inc.metric_e, inc.free_e), inc.fields)
            if not -(cur.r_q @ dq + cur.r_e @ de) < 0:
                raise Singular("not a descent direction")
        except (NotPositiveDefinite, Singular):
            # a mechanism of the sliding network (or, under stress control, of the
            # cell): damp the step as Levenberg-Marquardt does
            if damping >= 1e3:
                return self._failed(origin, it, cur.residual, "the tangent stiffness lost positive definiteness")
            return None
        found = self._line_search(evaluate, q, e, free_q, inc.free_e, dq, de, cur, cap, inc.reach_q, inc.reach_e,
                                  translation)
        if found is None:
            return self._failed(origin, it, cur.residual, "the tangent is not a descent direction")
        return found

    def _exact_newton(self, evaluate, st0, cs, radii, vol, cur, q, e, free_q, free_e, damping,
                      metric_q, metric_e, translation, reach_q, reach_e, couples=None, fields=None):
        """One full Newton step with the exact tangent; ``(q, e, iterate)`` or None."""
        asm = assemble(cs, self.law.increment_tangent(st0, cs, radii, cur.approach), vol, couples,
                       particles=free_q.size > 0)
        if self.geometric:
            asm = self._with_geometric(asm, cs, cur.state)
        try:
            dq, de = self._solve(asm, free_q, free_e, cur.r_q, cur.r_e, damping, metric_q[free_q],
                                 metric_e[free_e], fields)
        except (NotPositiveDefinite, Singular):
            return None
        if (np.abs(dq[translation]).max(initial=0.0) > reach_q or np.abs(de).max(initial=0.0) > reach_e):
            return None
        q_t, e_t = line_search_offset(q, e, free_q, free_e, dq, de, 1.0)
        return q_t, e_t, evaluate(q_t, e_t, free_q)

    @staticmethod
    def _with_geometric(asm, cs: ContactSet, state: ContactState):
        """``asm`` plus the geometric stiffness of the forces of ``state`` (on the start
        configuration: the tangent of the ``geometric`` residual to first order)."""
        from ..mechanics.geometric import with_geometric_stiffness

        active = ~state.lost
        return with_geometric_stiffness(asm, cs, np.where(active, state.normal_force, 0.0),
                                        np.where(active[:, None], state.tangential_force, 0.0))

    @staticmethod
    def _line_search(evaluate, q, e, free_q, free_e, dq, de, cur, cap, reach_q, reach_e, translation,
                     eta: float = 0.25, max_evaluations: int = 40):
        """Minimum of the increment energy along ``(dq, de)``, by its derivative.

        With the sliding limits ``cap`` fixed the energy is convex, so its derivative
        along the direction, ``phi'(t) = -r(t) . d``, is non-decreasing in t: the
        step brackets the root and refines it by regula falsi (Illinois) until
        ``|phi'(t)| <= eta |phi'(0)|``, each new point kept :data:`LS_GUARD` of the
        bracket away from its ends.  (Where a gap closes along the step, phi' jumps
        from about phi'(0) to 10^2-10^8 times -phi'(0) within a small fraction of
        it; unguarded, the interpolated points crowd one end of the bracket: most
        line searches on the YADE triaxial test took 40 evaluations, the limit, and
        with the guard three of its increments took 330 ms instead of 474.)  The
        first try is the full Newton step, or
        the largest step within the reach of one increment (``reach_q`` for the
        particle translations, ``reach_e`` for the strain).  Returns ``(t, q, e,
        beyond, iterate)``, with ``beyond`` True when the energy still decreases at the
        reach (no equilibrium near: the point returned is at the reach) and the
        evaluation at the point (None where it was not evaluated), or None when the
        direction does not descend.
        """
        g0 = -(cur.r_q @ dq + cur.r_e @ de)
        if not g0 < 0:
            return None
        big_q = float(np.abs(dq[translation]).max(initial=0.0))
        big_e = float(np.abs(de).max(initial=0.0))
        t_max = min(reach_q / big_q if big_q > 0 else np.inf, reach_e / big_e if big_e > 0 else np.inf)
        t = min(1.0, t_max)
        t_lo, g_lo, t_hi, g_hi = 0.0, g0, None, None
        q_lo = e_lo = trial_lo = None
        side = 0
        for _ in range(max_evaluations):
            q_t = q.copy()
            q_t[free_q] += t * dq
            e_t = e.copy()
            e_t[free_e] += t * de
            trial = evaluate(q_t, e_t, free_q, cap)
            g = -(trial.r_q @ dq + trial.r_e @ de)
            if not np.isfinite(g):
                g = np.inf
            if abs(g) <= eta * abs(g0):
                return t, q_t, e_t, False, trial
            if g < 0:
                t_lo, g_lo, q_lo, e_lo, trial_lo = t, g, q_t, e_t, trial
                if side == -1 and g_hi is not None:
                    g_hi *= 0.5  # Illinois: the kept end is halved
                side = -1
                if t_hi is None:
                    if t >= t_max:
                        return t, q_t, e_t, True, trial
                    t = min(4.0 * t, t_max)
                    continue
            else:
                t_hi, g_hi = t, g
                if side == 1:
                    g_lo *= 0.5
                side = 1
            width = t_hi - t_lo
            if not np.isfinite(g_hi):
                t = 0.5 * (t_lo + t_hi)
            else:
                t = t_lo - g_lo * width / (g_hi - g_lo)
            t = min(max(t, t_lo + LS_GUARD * width), t_hi - LS_GUARD * width)
        return (t_lo, q_lo, e_lo, False, trial_lo) if t_lo > 0 else None

    @one_blas_thread()
    def relax(self, ss: SystemState, control: Control, max_steps: int = 100, max_strain: float = 2e-3,
              progress=None) -> tuple[SystemState, list[Increment], bool]:
        """Pass an instability: rearrange the network at the load of ``control``.

        Where no static equilibrium is near (a force chain buckles, a cluster rolls
        over its neighbours), the state is moved by partial increments (see
        :meth:`step`): each goes down the energy of the increment as far as one
        increment may reach, then coordinates and contacts are updated (new contacts
        detected) and the next starts from there, at the same macroscopic load --
        a quasi-static, energy-decreasing path through the rearrangement, with the
        contact laws' history carried step by step.  It ends at the first step that
        converges to equilibrium, or fails after ``max_steps`` or when the strain
        moves by more than ``max_strain`` (the packing flows at this load: failure).

        Returns the state, one record summarising the rearrangement, and whether it
        ended in equilibrium.
        """
        d = ss.packing.dim
        ctl = self._for_method(control, d)
        free_e = ctl.stress_controlled
        target = macro_coordinates(ss.stress) + np.where(free_e, ctl.increment, 0.0)
        start = ss
        ok = False
        message = ""
        steps = 0
        rec = None
        for steps in range(1, max_steps + 1):
            inc = np.where(free_e, target - macro_coordinates(ss.stress), ctl.increment if steps == 1 else 0.0)
            nxt, rec = self.step(ss, Control(ctl.stress_controlled, inc), partial=True)
            if nxt is ss:  # not even a partial step (no descent direction)
                message = rec.message
                break
            ss = nxt
            if rec.converged:
                ok = True
                break
            moved = float(np.abs(ss.strain - start.strain).max())
            if progress is not None and steps % 10 == 0:
                progress(f"rearranging: step {steps}, residual {rec.residual:.2e}, strain moved {moved:.2e}")
            if moved > max_strain:
                message = f"the packing flows at this load (strain moved by {moved:.3g})"
                break
        else:
            message = f"no equilibrium after {max_steps} rearrangement steps"
        residual = rec.residual if rec is not None else np.inf
        if not ok:
            return start, [self._failed(start, steps, residual, f"no rearrangement found an equilibrium: {message}")], False
        # (the contact fractions of the whole rearrangement, from its start: one definition)
        sliding, lost, new = increment_contact_fractions(start.contacts, start.contact_state, ss.contacts,
                                                         ss.contact_state)
        summary = replace(state_record(ss, steps, residual, True, f"rearrangement ({steps} steps)"),
                          sliding_fraction=sliding, lost_fraction=lost, new_fraction=new,
                          displacement=ss.packing.positions - start.packing.positions,
                          rotation=ss.rotation - start.rotation, held=np.ones(ss.packing.n_particles, dtype=bool))
        return ss, [summary], True

    def _free_dofs(self, state: ContactState, cs: ContactSet, radii, periodic: bool):
        """Held particles and the indices of the free particle dofs (gauge removed)."""
        kn, kt = self.law.stiffness(state, cs, radii, consistent=False)
        return free_particle_dofs(cs, kn, kt, periodic, self._springs is not None)

    def _solve(self, asm, free_q, free_e, r_q, r_e, damping: float = 0.0, metric_q=None, metric_e=None,
               fields=None):
        """Block solve of the free dofs: sparse factor of K_qq, dense Schur complement.

        Symmetric tangents use a Cholesky factorization (which also tests positive
        definiteness); non-symmetric ones a sparse LU.  ``damping`` adds
        ``damping * metric`` to the diagonal (Levenberg-Marquardt).  With ``fields``
        (a hypothesis' Phi; ``free_q`` then every dof) the reduced system of the
        amplitudes instead (:func:`reduced_factor`).
        """
        if fields is not None:
            return reduced_factor(asm, fields, free_e, damping, metric_q, metric_e)(r_q, r_e)
        return self._factor(asm, free_q, free_e, damping, metric_q, metric_e)(r_q, r_e)

    def _factor(self, asm, free_q, free_e, damping: float = 0.0, metric_q=None, metric_e=None):
        """Factorize the free-dof system once; return ``apply(r_q, r_e) -> (dq, de)``."""
        kee = asm.macro[np.ix_(free_e, free_e)]
        if damping > 0 and kee.size:
            kee = kee + damping * np.diag(np.diag(kee) if metric_e is None else metric_e)
        if free_q.size == 0:
            if kee.size == 0:
                return lambda r_q, r_e: (np.zeros(0), np.zeros(0))
            pinv = np.linalg.pinv(kee, rcond=1e-12)
            return lambda r_q, r_e: (np.zeros(0), pinv @ r_e)
        kqq = stabilised_free_block(asm, free_q)
        if damping > 0:
            kqq = kqq + damping * sp.diags(kqq.diagonal() if metric_q is None else metric_q)
        solve = factorize_tangent(kqq, asm.symmetric, self.backend)
        if not free_e.any():
            def apply_q(r_q, r_e):
                x_q = solve(r_q)
                if not np.all(np.isfinite(x_q)):
                    raise Singular("non-finite solution")
                return x_q, np.zeros(0)
            return apply_q
        kqe = asm.coupling[free_q][:, free_e]
        keq = asm.coupling_eq_t[free_q][:, free_e].T
        y = solve(kqe)
        schur = kee - keq @ y
        if asm.symmetric:
            try:
                np.linalg.cholesky(0.5 * (schur + schur.T))
            except np.linalg.LinAlgError:
                raise NotPositiveDefinite("macroscopic Schur complement not positive definite") from None
        try:
            schur_inv = np.linalg.inv(schur)
        except np.linalg.LinAlgError:
            raise Singular("singular macroscopic Schur complement") from None

        def apply(r_q, r_e):
            x_q = solve(r_q)
            if not np.all(np.isfinite(x_q)):
                raise Singular("non-finite solution")
            de = schur_inv @ (r_e - keq @ x_q)
            return x_q - y @ de, de

        return apply

    def _failed(self, ss: SystemState, it: int, residual: float, why: str) -> Increment:
        return state_record(ss, it, residual, False, f"failure at stress ratio {stress_ratio(ss.stress):.4g}: {why}")

    def _configure(self, ss: SystemState, q: np.ndarray, e: np.ndarray):
        """The deformed configuration of an increment: (packing, contacts, dw, eps_sym).

        Centroids follow the symmetric strain and the fluctuations; the contact list is
        the start's, with its geometry recomputed.
        """
        pk, cs = ss.packing, ss.contacts
        d = pk.dim
        eps = strain_tensor(e, d)
        eps_sym = 0.5 * (eps + eps.T)
        dw = q[:, d:]
        if self.method != "simulation":
            # every particle rotates with the mean rotation (skew strain, Eq. 11), plus
            # its fluctuation (particle, pair; none in uniform strain)
            skew = 0.5 * (eps - eps.T)
            mean = np.array([skew[0, 1]]) if d == 2 else np.array([skew[1, 2], skew[2, 0], skew[0, 1]])
            dw = dw + mean[None, :]
        pk_new = pk.deformed(np.eye(d) - eps_sym, q[:, :d])
        return pk_new, refresh_geometry(pk_new, cs), dw, eps_sym

    def _advance(self, ss: SystemState, new: ContactState, q: np.ndarray, e: np.ndarray,
                 held: np.ndarray, iterations: int, residual: float, config=None):
        """The state at the end of an increment and its record (the fractions sliding,
        lost and new: :func:`~granmech.mechanics.system.increment_contact_fractions`, of
        the start's force-carrying contacts; the near pairs an increment adds carry none)."""
        pk, cs = ss.packing, ss.contacts
        pk_new, cs_new, dw, eps_sym = config if config is not None else self._configure(ss, q, e)
        displacement = pk_new.positions - pk.positions
        st_new = new.rotated_to(cs_new.normal)
        if self.geometric:  # the stress of Eq. 13 of the new configuration
            sig = stress(cs_new.branch, st_new.forces(cs_new.normal), stress_volume(pk_new))
        else:  # the paper's small-strain increment: Eq. 13 on the start configuration
            sig = stress(cs.branch, new.forces(cs.normal), stress_volume(pk))
        if not pk.periodic:  # strain of a finite specimen: the fitted linear field (Eq. 17)
            eps_sym = fitted_strain(pk.positions, displacement)
        if self.detect_new_contacts:
            cs_new, st_new = self._update_contact_set(pk_new, cs_new, st_new)
        nxt = SystemState(pk_new, cs_new, st_new, sig, ss.strain + eps_sym, ss.initial_volume,
                          ss.rotation + dw)
        sliding, lost, new_contacts = increment_contact_fractions(cs, ss.contact_state, cs_new, st_new)
        rec = Increment(sig, nxt.strain, 1.0 - pk_new.volume / ss.initial_volume, stress_ratio(sig), sliding, lost,
                        iterations, residual, True, "", displacement, dw, held, new_fraction=new_contacts)
        return nxt, rec

    def _with_near_pairs(self, ss: SystemState) -> SystemState:
        """``ss`` with the pairs of gap below ``NEAR_GAP (R_i + R_j)`` added as lost contacts."""
        found = detect_contacts(ss.packing, tolerance=NEAR_GAP)
        extra = ~np.isin(row_keys(found.keys()), row_keys(ss.contacts.keys()))
        if not extra.any():
            return ss
        add = found.subset(extra)
        st_add = self.law.initial_state(add, ss.packing.radii)
        return replace(ss, contacts=concat_contacts(ss.contacts, add, ss.packing.n_particles),
                       contact_state=concat_states(ss.contact_state, st_add))

    def _update_contact_set(self, pk: Packing, cs: ContactSet, st: ContactState):
        """Add contacts whose gap closed; drop lost contacts that have separated."""
        found = detect_contacts(pk)
        old_id, new_id = row_keys(cs.keys()), row_keys(found.keys())
        keep_old = ~st.lost | np.isin(old_id, new_id)
        is_new = ~np.isin(new_id, old_id[keep_old])
        if not is_new.any() and keep_old.all():
            return cs, st
        cs_keep, st_keep = cs.subset(keep_old), st.subset(keep_old)
        cs_add = found.subset(is_new)
        st_add = self.law.initial_state(cs_add, pk.radii)
        return concat_contacts(cs_keep, cs_add, pk.n_particles), concat_states(st_keep, st_add)
