"""The compiled force pass of the relaxation engine (numba): the contact forces of every
pair and their gather into each particle's force and torque.

Structure.  :func:`_forces` evaluates the contact law of :mod:`granmech.laws.kernels` on
each pair at the present positions, with the pair's carried tangential history
(:func:`_carry_tangential`: the tangential force turned with the contact plane and the
particles' rotations, :func:`_turn1`), and sums the forces and torques per particle.  In
3D its parallel form :func:`_forces3` evaluates chunks of pairs per thread
(:func:`_pair3`, one pair) and then gathers each particle's own contacts (:func:`_gather3`,
on the adjacency of :func:`_adjacency`): a gather, race-free without
atomics, summed in the serial loop's pair order, so the results are bit-identical on 1
or N threads.  The scheme is described in :mod:`granmech.engines.relaxation`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..laws.kernels import (coulomb_return, coulomb_return3, increment_shear_stiffness, normal_force, update_contact,
                            update_contact3)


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
