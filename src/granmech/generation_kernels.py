"""Compiled work of one step of the FIRE relaxation of :mod:`granmech.generation`.

Each step of :func:`granmech.generation._fire_barostat` needs, for the pairs of its
neighbour list, the branch vectors ``l = x_j - x_i + (image offset)``, their lengths,
the overlaps, the normal forces divided by the lengths and the net force on every
particle (:func:`pair_step`), then FIRE's velocity and position updates (:func:`kick`,
:func:`mix_and_move`).  These kernels are written to give **bit for bit** the numbers
of the NumPy formulation they replace (``cols.take`` gathers, ufuncs, ``np.bincount``;
kept in ``tests/test_generation.py``):

* every element is computed with the same IEEE operations in the same order (no
  fastmath: no contraction into fused multiply-adds, no reassociation);
* each net force (one component of one particle) is summed as ``np.bincount`` sums
  it: from 0.0, the forces of the pairs where the particle is ``j``, pair by pair, then
  the negated forces of those where it is ``i``.  The entries are independent sums, so
  only that order within each entry matters.

The reductions that NumPy hands to BLAS (the virial ``fvec @ delta.T``, ``np.vdot``, the
cell map ``grad @ cols``) stay NumPy calls in the caller: BLAS sums in its own order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: the force laws the kernels evaluate themselves (see ``_ReducedForce.compiled``);
#: any other law is evaluated in NumPy on the overlaps of :func:`pair_geometry`
HARMONIC, LINEAR, SPHERE_HERTZ = 0, 1, 2


@njit(cache=True)
def pair_geometry(cols, i, j, image_col, rsum, delta, dist, ov):
    """Branch vectors ``delta`` (d, P), lengths ``dist`` (P) and overlaps ``ov`` (P).

    ``cols`` (d, M) holds the coordinates (columns 0..N-1), the cell vectors and the
    image offsets; ``delta[:, p] = cols[:, j] - cols[:, i] + cols[:, image_col]``,
    ``dist = sqrt(delta_0^2 + delta_1^2 (+ delta_2^2))``, ``ov = rsum - dist``.  (The
    2D and 3D loops are written out: a loop over the components costs twice the time.)
    """
    n_pairs = i.shape[0]
    if cols.shape[0] == 3:
        for p in range(n_pairs):
            ip, jp, kp = i[p], j[p], image_col[p]
            x = cols[0, jp] - cols[0, ip]
            x = x + cols[0, kp]
            y = cols[1, jp] - cols[1, ip]
            y = y + cols[1, kp]
            z = cols[2, jp] - cols[2, ip]
            z = z + cols[2, kp]
            delta[0, p] = x
            delta[1, p] = y
            delta[2, p] = z
            dist[p] = (x * x + y * y) + z * z
    else:
        for p in range(n_pairs):
            ip, jp, kp = i[p], j[p], image_col[p]
            x = cols[0, jp] - cols[0, ip]
            x = x + cols[0, kp]
            y = cols[1, jp] - cols[1, ip]
            y = y + cols[1, kp]
            delta[0, p] = x
            delta[1, p] = y
            dist[p] = x * x + y * y
    for p in range(n_pairs):  # (a pass of its own: the square roots vectorise)
        s = np.sqrt(dist[p])
        dist[p] = s
        ov[p] = rsum[p] - s


@njit(cache=True)
def _force_over_length(kind, scale, pre, coef, ov, dist, n_on_out):
    """The normal force divided by the length of every pair, into ``coef`` (P); the
    number of force-carrying pairs into ``n_on_out[0]``.  See :func:`pair_forces`.
    (One loop per law, of selects rather than branches: they vectorise.)"""
    n_pairs = ov.shape[0]
    n_on = 0
    if kind == HARMONIC:
        for p in range(n_pairs):
            o = ov[p]
            c = o if (o >= 0.0 or o != o) else 0.0  # np.maximum(ov, 0.0), NaN kept
            n_on += c != 0.0
            coef[p] = c / dist[p]
    elif kind == SPHERE_HERTZ:
        for p in range(n_pairs):
            o = ov[p]
            x = o if (o >= 1e-300 or o != o) else 1e-300  # np.maximum(ov, 1e-300)
            c = pre[p] * (x * np.sqrt(x))
            c = c if o > 0.0 else c * 0.0  # (the law's force times the bool ov > 0)
            n_on += o > 0.0
            coef[p] = c / dist[p]
    elif kind == LINEAR:
        for p in range(n_pairs):
            o = ov[p]
            x = o if (o >= 1e-300 or o != o) else 1e-300
            c = scale * x
            c = c if o > 0.0 else c * 0.0
            n_on += o > 0.0
            coef[p] = c / dist[p]
    else:  # the law's forces, given
        for p in range(n_pairs):
            o = ov[p]
            c = coef[p]
            c = c if o > 0.0 else c * 0.0
            n_on += o > 0.0
            coef[p] = c / dist[p]
    n_on_out[0] = n_on


@njit(cache=True)
def pair_forces(kind, scale, pre, coef, ov, dist, delta, fvec, i, j, state_f, n):
    """Force over length of every pair times its branch vector, ``fvec`` (d, P), and the
    net forces ``state_f`` (component ``a`` of particle ``k`` at ``a * n + k``; the entries
    past ``d n`` zeroed); returns the number of pairs that carry force.

    ``kind`` is :data:`HARMONIC` (``f = max(ov, 0)``), :data:`LINEAR` (``scale * ov``),
    :data:`SPHERE_HERTZ` (``pre * ov^1.5``, ``pre`` per pair) or -1: ``coef`` holds the
    law's forces already, evaluated on ``max(ov, 1e-300)`` (then zeroed where the pair
    is separated, as the law stages of the relaxation do).  ``coef`` (P) is overwritten
    with the forces over the lengths.

    ``state_f`` is ``np.bincount`` of the weights ``[fvec.ravel(), -fvec.ravel()]`` at
    ``[a n + j, a n + i]``: each entry gets its additions in the same order, from 0.0
    (those on the ``j`` side pair by pair, then those on the ``i`` side), the entries
    being independent sums.
    """
    n_pairs = delta.shape[1]
    n_on = np.zeros(1, dtype=np.int64)
    _force_over_length(kind, scale, pre, coef, ov, dist, n_on)
    state_f[:] = 0.0
    if delta.shape[0] == 3:
        for p in range(n_pairs):
            c = coef[p]
            fx = delta[0, p] * c
            fy = delta[1, p] * c
            fz = delta[2, p] * c
            fvec[0, p] = fx
            fvec[1, p] = fy
            fvec[2, p] = fz
            k = j[p]
            state_f[k] += fx
            state_f[k + n] += fy
            state_f[k + 2 * n] += fz
        for p in range(n_pairs):
            k = i[p]
            state_f[k] += -fvec[0, p]
            state_f[k + n] += -fvec[1, p]
            state_f[k + 2 * n] += -fvec[2, p]
    else:
        for p in range(n_pairs):
            c = coef[p]
            fx = delta[0, p] * c
            fy = delta[1, p] * c
            fvec[0, p] = fx
            fvec[1, p] = fy
            k = j[p]
            state_f[k] += fx
            state_f[k + n] += fy
        for p in range(n_pairs):
            k = i[p]
            state_f[k] += -fvec[0, p]
            state_f[k + n] += -fvec[1, p]
    return n_on[0]


@njit(cache=True)
def pair_step(cols, i, j, image_col, rsum, kind, scale, pre, coef, delta, dist, ov, fvec, state_f, n):
    """One step's pair work: :func:`pair_geometry`, then :func:`pair_forces`; returns the
    number of force-carrying pairs.  (``kind = -1``: ``coef`` must hold the law's forces
    on the overlaps, so :func:`pair_geometry` is called first on its own.)"""
    pair_geometry(cols, i, j, image_col, rsum, delta, dist, ov)
    return pair_forces(kind, scale, pre, coef, ov, dist, delta, fvec, i, j, state_f, n)


@njit(cache=True)
def largest_change(cols, ref_x, n):
    """``np.abs(cols[:, :n] - ref_x).max()`` (NaN if any entry is NaN, as NumPy's)."""
    d = cols.shape[0]
    m = -1.0
    for a in range(d):
        for k in range(n):
            x = abs(cols[a, k] - ref_x[a, k])
            if x != x:
                return x
            if x > m:
                m = x
    return m


@njit(cache=True)
def kick(cols, state_v, state_f, dt, half_dt, restart, n):
    """``state_v += dt * state_f``, after a FIRE restart (``restart``) of
    ``x -= half_dt * v; state_v[:] = 0.0``; ``x`` is ``cols[:, :n]``, ``v`` the first
    ``d n`` entries of ``state_v``."""
    d = cols.shape[0]
    if restart:
        for a in range(d):
            for k in range(n):
                cols[a, k] = cols[a, k] - half_dt * state_v[a * n + k]
        for k in range(state_v.shape[0]):
            state_v[k] = 0.0
    for k in range(state_v.shape[0]):
        state_v[k] = state_v[k] + dt * state_f[k]


@njit(cache=True)
def mix_and_move(cols, state_v, state_f, keep, mix, mixing, dt, n):
    """FIRE's velocity mixing ``state_v *= keep; state_v += mix * state_f`` (if
    ``mixing``), then ``x += dt * v``."""
    d = cols.shape[0]
    if mixing:
        for k in range(state_v.shape[0]):
            state_v[k] = state_v[k] * keep
        for k in range(state_v.shape[0]):
            state_v[k] = state_v[k] + mix * state_f[k]
    for a in range(d):
        for k in range(n):
            cols[a, k] = cols[a, k] + dt * state_v[a * n + k]


@njit(cache=True)
def image_keys(shift, low, radix):
    """The integer key of every row of ``shift`` (N, d): ``sum_a (shift_a - low_a) radix_a``."""
    n_rows, d = shift.shape
    key = np.empty(n_rows, dtype=np.int64)
    for r in range(n_rows):
        k = 0
        for a in range(d):
            k += (shift[r, a] - low[a]) * radix[a]
        key[r] = k
    return key
