"""The compiled time loop of the relaxation engine (numba): damped leapfrog steps of
every particle's translation and rotation until an increment is relaxed.

Structure.  :func:`_integrate` runs steps of (the force pass of
:mod:`granmech.engines.relaxation_forces`; the servo of the mixed control on the cell;
:func:`_advance`, the leapfrog update with Cundall's local damping, in parallel over the
particles) until the unbalanced force is below the tolerance (:data:`_CONVERGED`), the
neighbour list must be rebuilt (:data:`_REBUILD`), the step budget is spent
(:data:`_BUDGET`) or the cell runs away (:data:`_RUNAWAY`); :func:`_integrate_chunk` is
its Python entry (threads, Ctrl-C between chunks), :func:`_commit` starts a new span of
the law's increment.  The scheme and its constants are described in
:mod:`granmech.engines.relaxation`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..runtime.interrupts import compiled
from ..laws.kernels import increment_shear_stiffness
from ..runtime.threads import check_threads, kernel_threads
from .relaxation_forces import _adjacency, _damped, _forces, _forces3, _turn1


#: Steps of the relaxation at the end of a moving strain after which the damping gets a
#: viscous part, STALL_VISCOUS of the velocities taken each step (module doc)
VISCOUS_AFTER = 2_000

STALL_VISCOUS = 0.02

#: Steps after those, or strain moved by the servo since the loading ended (in units of
#: the span), after which the present state starts a new span of the contact law's
#: increment (the packing creeps: module doc)
STALL_STEPS = 20_000

STALL_STRAIN = 5.0

# status codes of the compiled loop
_CONVERGED, _REBUILD, _BUDGET, _RUNAWAY = 0, 1, 2, 3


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


#: Pairs per thread of the compiled loops (:func:`kernel_threads_for`): a parallel region
#: costs a few microseconds on an idle machine, and up to a time slice (milliseconds) when
#: another process holds a core, so a thread needs this much work per step to pay for it
PAIRS_PER_THREAD = 2000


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
