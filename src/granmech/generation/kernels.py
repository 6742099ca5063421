"""Compiled work of one step of the FIRE relaxation of :mod:`granmech.generation.compaction`.

Each step of :func:`granmech.generation.fire._fire_barostat` needs, for the pairs of its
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


# ------------------------------------------------------------------ the whole FIRE loop, compiled and parallel
# The reductions of a FIRE step that the NumPy formulation handed to BLAS -- the virial
# ``fvec @ delta.T`` (dgemm), the dot products ``np.vdot`` (ddot) and the cell map
# ``grad @ cols`` (dgemm with three terms) -- are computed here in the order OpenBLAS's
# Haswell kernels sum them (the kernels of the development machine; found and checked
# against NumPy on random data: tests/test_generation_threads.py), with fused
# multiply-adds where those kernels use them:
#
# * dgemm: every entry is a chain of fused multiply-adds over the inner index, from 0.0,
#   in blocks of the inner index (256, the last two of a remainder below 512 split at
#   its half rounded up to a multiple of 4), the blocks' sums added in order;
# * ddot: 16 lanes (4 vectors of 4), each a chain of fused multiply-adds over the
#   entries of its lane in the first ``n - n % 16`` entries, the lanes added in the
#   kernel's order (the upper and lower halves of each vector, then the vectors
#   pairwise), then the remaining entries one by one, unfused.
#
# A virial block is one task of the parallel loop over the pairs, and the blocks are
# added in their order by one thread: the relaxation does the same operations in the
# same order on 1 or 16 threads, and no longer depends on the BLAS (its kernels or its
# thread count).

from llvmlite import ir as _ir
from numba import prange, types as _types
from numba.extending import intrinsic as _intrinsic


@_intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (LLVM's ``llvm.fma.f64``: the FMA instruction where the
    processor has one, a correctly rounded emulation where not)."""
    sig = _types.float64(_types.float64, _types.float64, _types.float64)

    def codegen(context, builder, signature, args):
        dbl = _ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [dbl], _ir.FunctionType(dbl, [dbl, dbl, dbl]))
        return builder.call(fn, args)

    return sig, codegen


#: the inner-index block of OpenBLAS's dgemm (Haswell, double: GEMM_Q) and the unroll
#: that rounds the split of a remainder (GEMM_UNROLL_M)
GEMM_Q, GEMM_UNROLL_M = 256, 4

#: pairs from which a FIRE step runs its loops in parallel (below, serially: a parallel
#: region costs more than it saves), on at most one thread per this many pairs; the
#: results are the same either way (read by
#: :func:`granmech.generation.fire._fire_steps` at each call, not frozen into the kernel)
PARALLEL_FROM = 2000

#: particles of a block of the parallel largest-displacement search
_MOVE_BLOCK = 1024


@njit(cache=True)
def gemm_blocks(k):
    """The starts of the inner-index blocks of OpenBLAS's dgemm for an inner dimension
    ``k``, and ``k`` (len = blocks + 1)."""
    starts = [0]
    ls = 0
    while ls < k:
        min_l = k - ls
        if min_l >= 2 * GEMM_Q:
            min_l = GEMM_Q
        elif min_l > GEMM_Q:
            min_l = ((min_l // 2 + GEMM_UNROLL_M - 1) // GEMM_UNROLL_M) * GEMM_UNROLL_M
        ls += min_l
        starts.append(ls)
    return np.array(starts, dtype=np.int64)


@njit(cache=True)
def ddot(x, y, n):
    """``np.vdot(x[:n], y[:n])`` summed as OpenBLAS's Haswell ddot sums it."""
    n1 = n & -16
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
    a8 = a9 = a10 = a11 = a12 = a13 = a14 = a15 = 0.0
    for k in range(0, n1, 16):
        a0 = fma(x[k], y[k], a0)
        a1 = fma(x[k + 1], y[k + 1], a1)
        a2 = fma(x[k + 2], y[k + 2], a2)
        a3 = fma(x[k + 3], y[k + 3], a3)
        a4 = fma(x[k + 4], y[k + 4], a4)
        a5 = fma(x[k + 5], y[k + 5], a5)
        a6 = fma(x[k + 6], y[k + 6], a6)
        a7 = fma(x[k + 7], y[k + 7], a7)
        a8 = fma(x[k + 8], y[k + 8], a8)
        a9 = fma(x[k + 9], y[k + 9], a9)
        a10 = fma(x[k + 10], y[k + 10], a10)
        a11 = fma(x[k + 11], y[k + 11], a11)
        a12 = fma(x[k + 12], y[k + 12], a12)
        a13 = fma(x[k + 13], y[k + 13], a13)
        a14 = fma(x[k + 14], y[k + 14], a14)
        a15 = fma(x[k + 15], y[k + 15], a15)
    dot = 0.0
    if n1:
        # each vector's upper half onto its lower half, then the vectors pairwise
        # ((4 + 5) + (6 + 7)), then the two lanes
        l0 = (a2 + a0) + (a6 + a4)
        l1 = (a3 + a1) + (a7 + a5)
        h0 = (a10 + a8) + (a14 + a12)
        h1 = (a11 + a9) + (a15 + a13)
        dot = (l0 + h0) + (l1 + h1)
    for k in range(n1, n):
        dot = dot + y[k] * x[k]
    return dot


@njit(cache=True)
def pair_lists(i, j, n):
    """Each particle's pairs, in increasing pair order: those where it is ``j``
    (``j_idx[j_ptr[k]:j_ptr[k + 1]]``), then those where it is ``i`` (``i_*``)."""
    n_pairs = i.shape[0]
    j_ptr = np.zeros(n + 1, dtype=np.int64)
    i_ptr = np.zeros(n + 1, dtype=np.int64)
    for p in range(n_pairs):
        j_ptr[j[p] + 1] += 1
        i_ptr[i[p] + 1] += 1
    for k in range(n):
        j_ptr[k + 1] += j_ptr[k]
        i_ptr[k + 1] += i_ptr[k]
    j_idx = np.empty(n_pairs, dtype=np.int64)
    i_idx = np.empty(n_pairs, dtype=np.int64)
    j_fill = j_ptr[:n].copy()
    i_fill = i_ptr[:n].copy()
    for p in range(n_pairs):
        k = j[p]
        j_idx[j_fill[k]] = p
        j_fill[k] += 1
        k = i[p]
        i_idx[i_fill[k]] = p
        i_fill[k] += 1
    return j_ptr, j_idx, i_ptr, i_idx


@njit(cache=True)
def _pair_block(b, blocks, cols, i, j, image_col, rsum, kind, scale, pre, coef, delta, dist, ov, fvec, vpart,
                counts, stage):
    """The pairs of virial block ``b``: ``stage`` 0 their geometry and forces (kind >= 0),
    1 their geometry only (into ``delta``, ``dist``, ``ov``: the caller evaluates the
    law), 2 their forces from the law's in ``coef``.  Stages 0 and 2 write ``fvec`` and
    the block's virial sums ``vpart[b]`` (``sum_p fvec[a, p] delta[c, p]`` at ``a d + c``,
    a chain of fused multiply-adds from 0.0 in pair order) and force-carrying pairs
    ``counts[b]``.  The elementwise operations are those of :func:`pair_geometry` and
    :func:`pair_forces`."""
    d = cols.shape[0]
    lo, hi = blocks[b], blocks[b + 1]
    n_on = 0
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    for p in range(lo, hi):
        if stage == 2:
            x = delta[0, p]
            y = delta[1, p]
            z = delta[2, p] if d == 3 else 0.0
            s = dist[p]
            o = ov[p]
        else:
            ip, jp, kp = i[p], j[p], image_col[p]
            x = cols[0, jp] - cols[0, ip]
            x = x + cols[0, kp]
            y = cols[1, jp] - cols[1, ip]
            y = y + cols[1, kp]
            if d == 3:
                z = cols[2, jp] - cols[2, ip]
                z = z + cols[2, kp]
                s = np.sqrt((x * x + y * y) + z * z)
            else:
                z = 0.0
                s = np.sqrt(x * x + y * y)
            o = rsum[p] - s
            if stage == 1:
                delta[0, p] = x
                delta[1, p] = y
                if d == 3:
                    delta[2, p] = z
                dist[p] = s
                ov[p] = o
                continue
        if stage == 0 and kind == HARMONIC:
            c = o if (o >= 0.0 or o != o) else 0.0
            n_on += c != 0.0
        elif stage == 0 and kind == SPHERE_HERTZ:
            w = o if (o >= 1e-300 or o != o) else 1e-300
            c = pre[p] * (w * np.sqrt(w))
            c = c if o > 0.0 else c * 0.0
            n_on += o > 0.0
        elif stage == 0:  # LINEAR
            w = o if (o >= 1e-300 or o != o) else 1e-300
            c = scale * w
            c = c if o > 0.0 else c * 0.0
            n_on += o > 0.0
        else:  # the law's forces, given
            c = coef[p]
            c = c if o > 0.0 else c * 0.0
            n_on += o > 0.0
        c = c / s
        fx = x * c
        fy = y * c
        fvec[0, p] = fx
        fvec[1, p] = fy
        s00 = fma(fx, x, s00)
        s01 = fma(fx, y, s01)
        s10 = fma(fy, x, s10)
        s11 = fma(fy, y, s11)
        if d == 3:
            fz = z * c
            fvec[2, p] = fz
            s02 = fma(fx, z, s02)
            s12 = fma(fy, z, s12)
            s20 = fma(fz, x, s20)
            s21 = fma(fz, y, s21)
            s22 = fma(fz, z, s22)
    if stage == 1:
        return
    counts[b] = n_on
    if d == 3:
        vpart[b, 0], vpart[b, 1], vpart[b, 2] = s00, s01, s02
        vpart[b, 3], vpart[b, 4], vpart[b, 5] = s10, s11, s12
        vpart[b, 6], vpart[b, 7], vpart[b, 8] = s20, s21, s22
    else:
        vpart[b, 0], vpart[b, 1], vpart[b, 2], vpart[b, 3] = s00, s01, s10, s11


@njit(cache=True)
def _gather(k, n, fvec, j_ptr, j_idx, i_ptr, i_idx, state_f):
    """The net force on particle ``k``: each component from 0.0, its pairs as ``j`` in
    pair order, then the negated forces of its pairs as ``i`` (``np.bincount``'s order)."""
    for a in range(fvec.shape[0]):
        s = 0.0
        for q in range(j_ptr[k], j_ptr[k + 1]):
            s += fvec[a, j_idx[q]]
        for q in range(i_ptr[k], i_ptr[k + 1]):
            s += -fvec[a, i_idx[q]]
        state_f[a * n + k] = s


@njit(cache=True)
def _block_change(b, cols, ref_x, n, out):
    """``max |cols[:, k] - ref_x[:, k]|`` over the particles of block ``b`` (NaN if any)."""
    m = -1.0
    for k in range(b * _MOVE_BLOCK, min(n, (b + 1) * _MOVE_BLOCK)):
        for a in range(cols.shape[0]):
            x = abs(cols[a, k] - ref_x[a, k])
            if x != x:
                out[b] = x
                return
            if x > m:
                m = x
    out[b] = m


@njit(cache=True)
def _kick_particle(k, n, d, cols, state_v, state_f, dt, half_dt, restart):
    for a in range(d):
        e = a * n + k
        if restart:
            cols[a, k] = cols[a, k] - half_dt * state_v[e]
            state_v[e] = 0.0
        state_v[e] = state_v[e] + dt * state_f[e]


@njit(cache=True)
def _move_and_map(k, n, d, cols, state_v, state_f, keep, mix, mixing, dt, grad):
    """Column ``k`` of ``cols``: a particle's velocity mixed and its position moved
    (:func:`mix_and_move`), then the column mapped by the cell's stretch ``grad``
    (``grad @ cols``, each entry a chain of fused multiply-adds in the order of the
    columns of ``grad``)."""
    x0 = cols[0, k]
    x1 = cols[1, k]
    x2 = cols[2, k] if d == 3 else 0.0
    if k < n:
        for a in range(d):
            e = a * n + k
            v = state_v[e]
            if mixing:
                v = v * keep
                v = v + mix * state_f[e]
            state_v[e] = v
            if a == 0:
                x0 = x0 + dt * v
            elif a == 1:
                x1 = x1 + dt * v
            else:
                x2 = x2 + dt * v
    if d == 3:
        cols[0, k] = fma(grad[2], x2, fma(grad[1], x1, grad[0] * x0))
        cols[1, k] = fma(grad[5], x2, fma(grad[4], x1, grad[3] * x0))
        cols[2, k] = fma(grad[8], x2, fma(grad[7], x1, grad[6] * x0))
    else:
        cols[0, k] = fma(grad[1], x1, grad[0] * x0)
        cols[1, k] = fma(grad[3], x1, grad[2] * x0)


@njit(cache=True)
def _pymax(a, b):
    """Python's ``max(a, b)``: ``b`` only if ``b > a``."""
    return b if b > a else a


@njit(cache=True)
def _pymin(a, b):
    """Python's ``min(a, b)``: ``b`` only if ``b < a``."""
    return b if b < a else a


#: what :func:`fire_run` returns: its step budget spent, a neighbour list to rebuild
#: (before the step ``ints[0]``), converged (at the step ``ints[0]``), ``max_steps``
#: reached, the law's forces wanted on the overlaps ``ov`` (into ``coef``)
CHUNK, REBUILD, CONVERGED, MAX_STEPS, NEED_FORCES = 0, 1, 2, 3, 4
# the scalars of fs (float state), in order, and of ints
F_DT, F_DT_MAX, F_ALPHA, F_MOVED, F_STRAINED, F_VNORM, F_VOL, F_REF_SIZE = range(8)
F_S_ERR = 8  # then the d*d entries of sigma - p I
I_STEP, I_SINCE_NEG, I_N_RESTARTS, I_RESTART_HEAD, I_STAGE = range(5)
#: restarts remembered (FIRE with the chosen law: 20 restarts in 400 steps lower dt_max)
N_RESTARTS = 21


@njit(cache=True, parallel=True)
def fire_run(cols, n, i, j, image_col, rsum, kind, scale, pre, coef, delta, dist, ov, fvec, blocks, vpart, counts,
             j_ptr, j_idx, i_ptr, i_idx, state_v, state_f, ref_x, ref_cell, moves, restarts, fs, ints,
             p_target, ftol, stol, max_steps, harmonic, sq, two_rmean, max_move, dt_min, alpha0, f_inc, f_dec,
             f_alpha, n_min, limit, par):
    """Up to ``limit`` steps of the FIRE relaxation of
    :func:`granmech.generation.fire._fire_steps` (the loop there, step for step), on the
    neighbour list of its last rebuild; returns why it stopped (:data:`CHUNK` ...).

    The state that goes on from call to call is in the arrays: ``cols``, ``state_v``,
    ``state_f``, the FIRE scalars ``fs`` and counters ``ints`` (``F_*``, ``I_*``), the
    last restarts (``restarts``, a ring of :data:`N_RESTARTS`).  ``ints[I_STAGE]`` is 1
    when the caller has put the law's forces on ``ov`` into ``coef`` (``kind < 0``).

    Parallel where ``par`` (the caller's choice: from :data:`PARALLEL_FROM` pairs) and
    race-free: a pair block writes its
    own pairs and its own virial sums, a particle its own entries (its net force
    gathered over its pairs in a fixed order, its velocity, its column), and every sum
    over blocks, pairs or particles is taken by one thread in one order, so the steps
    are bit-identical whatever the thread count.
    """
    d = cols.shape[0]
    dd = d * d
    nd = n * d
    m_cols = cols.shape[1]
    n_blocks = blocks.shape[0] - 1
    n_moves = moves.shape[0]
    grad = np.empty(dd)
    vir = np.empty(dd)
    done = 0
    while True:
        step = ints[I_STEP]
        if ints[I_STAGE] == 0:
            if step >= max_steps:
                return MAX_STEPS
            if done >= limit:
                return CHUNK
            # the neighbour list: rebuilt (by the caller) once a particle may have moved
            # 0.4 skin or the cell changed by 2%
            if fs[F_MOVED] > max_move or d * fs[F_STRAINED] > 0.019:
                if par:
                    for b in prange(n_moves):
                        _block_change(b, cols, ref_x, n, moves)
                else:
                    for b in range(n_moves):
                        _block_change(b, cols, ref_x, n, moves)
                moved = -1.0
                for b in range(n_moves):
                    x = moves[b]
                    if x != x:
                        moved = x
                        break
                    if x > moved:
                        moved = x
                change = -np.inf
                for a in range(d):
                    for c in range(d):
                        x = abs(cols[a, n + c] - ref_cell[a, c])
                        if x != x or change != change:
                            change = np.nan
                        elif x > change:
                            change = x
                fs[F_MOVED] = moved
                fs[F_STRAINED] = change / (d * fs[F_REF_SIZE])
                if moved > max_move or change > 0.02 * fs[F_REF_SIZE]:
                    return REBUILD
            stage = 0 if kind >= 0 else 1
        else:
            stage = 2
        # the pair work (forces, their virial by blocks)
        if par:
            for b in prange(n_blocks):
                _pair_block(b, blocks, cols, i, j, image_col, rsum, kind, scale, pre, coef, delta, dist, ov, fvec,
                            vpart, counts, stage)
        else:
            for b in range(n_blocks):
                _pair_block(b, blocks, cols, i, j, image_col, rsum, kind, scale, pre, coef, delta, dist, ov, fvec,
                            vpart, counts, stage)
        if stage == 1:
            ints[I_STAGE] = 1
            return NEED_FORCES
        ints[I_STAGE] = 0
        n_on = 0
        for b in range(n_blocks):
            n_on += counts[b]
        for k in range(dd):
            s = 0.0
            for b in range(n_blocks):
                s = s + vpart[b, k]
            vir[k] = s
        if par:
            for k in prange(n):
                _gather(k, n, fvec, j_ptr, j_idx, i_ptr, i_idx, state_f)
        else:
            for k in range(n):
                _gather(k, n, fvec, j_ptr, j_idx, i_ptr, i_idx, state_f)
        # the cell's generalised forces, and convergence
        vol = fs[F_VOL]
        h = 0.5 / vol
        for a in range(d):
            for c in range(d):
                fs[F_S_ERR + a * d + c] = h * (vir[a * d + c] + vir[c * d + a]) - (p_target if a == c else 0.0)
        g = vol / sq
        for k in range(dd):
            state_f[nd + k] = g * fs[F_S_ERR + k]
        diag = 0.0
        for a in range(d):
            diag += vir[a * d + a]
        mean_f = diag / (max(n_on, 1) * two_rmean)
        ff = ddot(state_f, state_f, nd)
        f_lim = ftol * _pymax(mean_f, 1e-300)
        if n_on > 0 and ff <= nd * f_lim * f_lim:
            s_max = abs(fs[F_S_ERR])
            for k in range(1, dd):
                s_max = _pymax(s_max, abs(fs[F_S_ERR + k]))
            if s_max <= stol * p_target:
                f_hi = state_f[0]
                f_lo = state_f[0]
                for k in range(nd):
                    x = state_f[k]
                    if x != x:
                        f_hi = f_lo = x
                        break
                    f_hi = x if x > f_hi else f_hi
                    f_lo = x if x < f_lo else f_lo
                if _pymax(f_hi, -f_lo) <= f_lim:
                    return CONVERGED
        # FIRE
        power = ddot(state_f, state_v, nd + dd)
        dt = fs[F_DT]
        alpha = fs[F_ALPHA]
        if power > 0:
            ints[I_SINCE_NEG] += 1
            if ints[I_SINCE_NEG] > n_min:
                dt = _pymin(dt * f_inc, fs[F_DT_MAX])
                alpha *= f_alpha
        else:
            if not harmonic:
                cnt, head = ints[I_N_RESTARTS], ints[I_RESTART_HEAD]
                restarts[(head + cnt) % N_RESTARTS] = step
                cnt += 1
                if cnt > 20:
                    oldest = restarts[head]
                    head = (head + 1) % N_RESTARTS
                    cnt -= 1
                    if step - oldest < 400:
                        fs[F_DT_MAX] *= 0.9
                        cnt = 0
                ints[I_N_RESTARTS], ints[I_RESTART_HEAD] = cnt, head
            ints[I_SINCE_NEG] = 0
            dt = _pymax(dt * f_dec, dt_min)
            alpha = alpha0
            fs[F_MOVED] += 0.5 * dt * fs[F_VNORM]
        # (restart: x -= dt/2 v, v = 0); v += dt f
        restart = power <= 0
        half_dt = 0.5 * dt
        if par:
            for k in prange(n):
                _kick_particle(k, n, d, cols, state_v, state_f, dt, half_dt, restart)
        else:
            for k in range(n):
                _kick_particle(k, n, d, cols, state_v, state_f, dt, half_dt, restart)
        for e in range(nd, nd + dd):
            if restart:
                state_v[e] = 0.0
            state_v[e] = state_v[e] + dt * state_f[e]
        vnorm = np.sqrt(ddot(state_v, state_v, nd + dd))
        ssum = 0.0
        for k in range(dd):
            ssum += fs[F_S_ERR + k] * fs[F_S_ERR + k]
        fnorm = np.sqrt(ff + g * g * ssum)
        # (fnorm > 0: v = (1 - alpha) v + alpha |v| / |f| f); x += dt v; then the stretch
        keep = 1 - alpha
        mixing = fnorm > 0
        mix = alpha * vnorm / fnorm if mixing else 0.0
        for e in range(nd, nd + dd):
            v = state_v[e]
            if mixing:
                v = v * keep
                v = v + mix * state_f[e]
            state_v[e] = v
        fs[F_MOVED] += dt * vnorm  # |v|_inf <= |state_v|_2 <= vnorm
        c = dt / sq
        largest = 0.0
        for k in range(dd):
            s = _pymin(_pymax(c * state_v[nd + k], -0.01), 0.01)
            largest = abs(s) if k == 0 else _pymax(largest, abs(s))
            grad[k] = (1.0 if k % (d + 1) == 0 else 0.0) + s
        fs[F_STRAINED] += largest
        if d == 2:
            det = grad[0] * grad[3] - grad[1] * grad[2]
        else:
            det = (grad[0] * (grad[4] * grad[8] - grad[5] * grad[7]) - grad[1] * (grad[3] * grad[8] - grad[5] * grad[6])
                   + grad[2] * (grad[3] * grad[7] - grad[4] * grad[6]))
        fs[F_VOL] = vol * det
        if par:
            for k in prange(m_cols):
                _move_and_map(k, n, d, cols, state_v, state_f, keep, mix, mixing, dt, grad)
        else:
            for k in range(m_cols):
                _move_and_map(k, n, d, cols, state_v, state_f, keep, mix, mixing, dt, grad)
        fs[F_DT] = dt
        fs[F_ALPHA] = alpha
        fs[F_VNORM] = vnorm
        ints[I_STEP] = step + 1
        done += 1
