"""Compiled contact-law kernels: one contact at a time, shared by both engines.

The laws' array methods (:meth:`HertzMindlin.update`, :meth:`LinearBonded.update`) and
the relaxation engine's step loop (:mod:`granmech.engines.relaxation`) call the same
scalar functions, compiled by numba, so that the Newton engine and the relaxation
engine compute bit-identical forces from the same contact state and approach
increment (a test checks it).

A law is handed to the kernels as ``(kind, params)``: an integer and a float64 array
(:func:`law_parameters`).

* ``BONDED``: ``params = [k_n, k_s]``.
* ``HM_SPHERE`` / ``HM_DISK``: ``params = [E*, c, mu, C2, unloading ratio, no-slip]``
  with ``E* = G/(1-nu)``, ``c = 2(1-nu)/(pi G)`` (the disk compliance scale),
  ``mu = tan phi_mu``, ``C2`` of Eq. 31 and ``no-slip`` 1.0 for the tangential
  variant of explicit DEM codes (``k_t = C2 k_n`` up to the Coulomb limit, no
  Mindlin-Deresiewicz reduction), 0.0 for the paper's Eqs. 25/29.

Formulas: see :mod:`granmech.laws.hertz_mindlin` (Eqs. 24-31) and
:mod:`granmech.laws.linear`.  Two forms differ from the laws' array methods in the last
bits only (both engines call these kernels for their forces, so they agree bit for bit):
the start stiffness of a sphere contact is Eq. 28 written in its overlap,
``E* sqrt(2 r delta)`` (:func:`start_normal_stiffness`), and the cube root of the
Mindlin reduction is :func:`cbrt` (within 3 ulp): numba's ``np.cbrt`` is an opaque
libm call, and the two were a third of the relaxation engine's force loop (the YADE
packing's triaxial test to 5 %: 55-60 us a step before, 41-48 us after, with the
projection dropped from the tangential carry).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

BONDED, HM_SPHERE, HM_DISK = 0, 1, 2

_INV_E = 1.0 / math.e


@intrinsic
def _bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64 (a bit cast, no conversion)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, i):
    """The float64 whose IEEE-754 bits are the int64 ``i``."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


@njit(cache=True, inline="always")
def cbrt(x):
    """Cube root of a float, within 3 ulp of NumPy's (exact on cubes; tested).

    The Mindlin reduction of Eq. 29 takes a cube root per sticking contact and step;
    numba's ``np.cbrt`` is an opaque libm call (two of them were a third of the
    relaxation engine's force loop).  Here: the exponent divided by 3 on the bits
    (a first guess within 3.5 %), two Halley steps (cubic convergence: 4e-5, 1e-13) and
    a Newton step.  Outside [1e-200, 1e200] (never a Mindlin ratio in practice) and for
    0, inf and nan it is ``np.cbrt``.
    """
    if not (1e-200 <= x <= 1e200):
        return np.cbrt(x)
    y = _from_bits(_bits(x) // 3 + 0x2A9F7893782DA1CE)
    y3 = y * y * y
    y = y * (y3 + 2.0 * x) / (2.0 * y3 + x)
    y3 = y * y * y
    y = y * (y3 + 2.0 * x) / (2.0 * y3 + x)
    return y - (y * y * y - x) / (3.0 * y * y)


@njit(cache=True, inline="always")
def small_root_of_x_log_x(y):
    """The root x in (0, 1/e] of ``-x ln x = y``, y in (0, 1/e] (Newton on ln x)."""
    ly = math.log(y)
    s = ly - math.log(max(-ly, 1.0))
    s = min(s, -1.0 - 1e-9)
    for _ in range(60):
        f = math.log(-s) + s - ly
        step = f / (1.0 / s + 1.0)
        s = min(s - step, -1.0 - 1e-12)
        if abs(f) <= 1e-15 * max(1.0, abs(ly)) and abs(step) <= 1e-15 * abs(s):
            break
    return math.exp(s)


@njit(cache=True, inline="always")
def normal_force(kind, p, overlap, r):
    """f_n(delta) of one contact (N; N/m in 2D); r: the radius of Eq. 27 (m)."""
    delta = max(overlap, 0.0)
    if kind == BONDED:
        return p[0] * overlap
    if delta == 0.0:
        return 0.0
    if kind == HM_SPHERE:
        return 4.0 / 3.0 * p[0] * math.sqrt(0.5 * r) * (delta * math.sqrt(delta))
    y = min(delta / (2.0 * r), _INV_E)
    return 4.0 * r * small_root_of_x_log_x(y) / p[1]


@njit(cache=True, inline="always")
def normal_stiffness(kind, p, fn, r):
    """Tangent k_n(f_n) (Eq. 28; the reciprocal of Eq. 24 for disks; k_n for bonds)."""
    if kind == BONDED:
        return p[0]
    if fn <= 0.0:
        return 0.0
    if kind == HM_SPHERE:
        # C1 f_n^(1/3), C1 = (3 r G^2/(1-nu)^2)^(1/3) = (3 r E*^2)^(1/3)  (Eqs. 28, 30)
        return np.cbrt(3.0 * r * p[0] * p[0] * fn)
    a = math.sqrt(r * p[1] * fn)  # Eq. 26: A = [2 r (1-nu) f_n/(pi G)]^(1/2)
    return 2.0 / (p[1] * (2.0 * math.log(2.0 * r / a) - 1.0))  # 1/Eq. 24


@njit(cache=True, inline="always")
def start_normal_stiffness(kind, p, overlap0, fn0, r):
    """k_n at the start of an increment, from its overlap ``overlap0`` and force ``fn0``.

    Spheres: Eq. 28 written in the overlap, ``C1 f_n^(1/3) = E* sqrt(2 r delta)``
    (with ``f_n = (4/3) E* sqrt(r/2) delta^(3/2)``, Eq. 27: the same stiffness, a square
    root instead of a cube root).  Disks and bonds: :func:`normal_stiffness` of ``fn0``.
    """
    if kind == HM_SPHERE:
        if not (fn0 > 0.0):
            return 0.0
        return p[0] * math.sqrt(2.0 * r * max(overlap0, 0.0))
    return normal_stiffness(kind, p, fn0, r)


@njit(cache=True, inline="always")
def shear_stiffness(kind, p, kn, fn, fs, sliding):
    """k_t of an increment from its start: Eq. 25/29 (or C2 k_n, no-slip; k_s for bonds)."""
    if kind == BONDED:
        return p[1]
    mu = p[2]
    if mu == 0.0:  # frictionless: at the Coulomb limit from the start
        return 0.0
    if sliding:  # a sliding contact unloads elastically from C2 k_n (Mindlin)
        return p[4] * kn
    if p[5] != 0.0:
        return p[3] * kn
    ratio = fs / (fn * mu) if fn > 0.0 else 1.0
    ratio = min(max(ratio, 0.0), 1.0)
    reduction = cbrt(1.0 - ratio) if kind == HM_SPHERE else math.sqrt(1.0 - ratio)
    return p[3] * kn * reduction


@njit(cache=True, inline="always")
def update_contact(kind, p, overlap0, fn0, fs0, sliding0, r, overlap, dt, ft0, cap, out_ft):
    """One contact's law update after an approach increment.

    Parameters
    ----------
    overlap0 : float
        Overlap at the start of the increment (m), that of ``fn0``.
    fn0 : float
        Normal force at the start of the increment, ``normal_force(overlap0)``
        (the tangential stiffness of the increment is taken there).
    fs0 : float
        |f_t| at the start.
    sliding0 : bool
    r : float
        Radius of Eq. 27.
    overlap : float
        Overlap at the end of the increment (m): the start's plus the normal
        approach.
    dt : ndarray, shape (d,)
        Tangential approach increment (m).
    ft0 : ndarray, shape (d,)
        Tangential force at the start, on the tangent plane of the increment.
    cap : float
        Sliding limit; ``nan``: the Coulomb limit ``mu f_n`` of the updated force.
    out_ft : ndarray, shape (d,)
        Receives the new tangential force.

    Returns
    -------
    fn : float
    sliding, lost : bool
    """
    d = dt.shape[0]
    if d == 3:  # the scalar form the relaxation engine's 3D loop calls (same operations)
        fn, f0, f1, f2, sliding, lost = update_contact3(kind, p, overlap0, fn0, fs0, sliding0, r, overlap, dt[0],
                                                        dt[1], dt[2], ft0[0], ft0[1], ft0[2], cap)
        out_ft[0] = f0
        out_ft[1] = f1
        out_ft[2] = f2
        return fn, sliding, lost
    fn = normal_force(kind, p, overlap, r)
    kt = increment_shear_stiffness(kind, p, overlap0, fn0, fs0, sliding0, r)
    for a in range(d):
        out_ft[a] = ft0[a] + kt * dt[a]
    return coulomb_return(kind, p, fn, out_ft, cap)


@njit(cache=True, inline="always")
def increment_shear_stiffness(kind, p, overlap0, fn0, fs0, sliding0, r):
    """k_t of an increment, from the state at its start (N/m; N/m per m in 2D).

    Eq. 25/29 at the start's forces (or ``C2 k_n``, no-slip; ``k_s`` for bonds), held
    through the increment: the trial tangential force of an increment is the start's
    plus ``k_t`` times the tangential approach since its start (:func:`update_contact`).
    A contact without a normal force at the start (a new one) gets 0.
    """
    if kind == BONDED:
        return p[1]
    kn0 = start_normal_stiffness(kind, p, overlap0, fn0, r)
    return shear_stiffness(kind, p, kn0, fn0, fs0, sliding0)


@njit(cache=True, inline="always")
def coulomb_return(kind, p, fn, ft, cap):
    """The force of a contact from its trial tangential force ``ft`` (d,), in place.

    Coulomb's return: a trial beyond the limit ``mu f_n`` (or ``cap``, unless nan) is
    scaled back onto it, and the contact *slides* (it slipped in the increment: its
    plastic tangential displacement grew).  ``fn <= 0``: lost (no force).  Bonds keep
    the trial.  Returns ``(fn, sliding, lost)``.
    """
    d = ft.shape[0]
    if kind == BONDED:
        return fn, False, False
    mag2 = 0.0
    for a in range(d):
        mag2 += ft[a] * ft[a]
    lost = not (fn > 0.0)
    if lost:
        for a in range(d):
            ft[a] = 0.0
        return 0.0, False, True
    limit = p[2] * fn if math.isnan(cap) else cap
    limit = max(limit, 0.0)
    mag = math.sqrt(mag2)
    sliding = mag > limit
    if sliding:
        scale = limit / mag if mag > 0.0 else 0.0
        for a in range(d):
            ft[a] *= scale
    return fn, sliding, False


@njit(cache=True, inline="always")
def update_contact3(kind, p, overlap0, fn0, fs0, sliding0, r, overlap, dt0, dt1, dt2, f0, f1, f2, cap):
    """:func:`update_contact` in 3D on scalars: the approach ``(dt0, dt1, dt2)`` and the
    start force ``(f0, f1, f2)``; returns ``(fn, ft0, ft1, ft2, sliding, lost)``.

    The same floating-point operations in the same order as the array form (which
    calls this one in 3D), so that the relaxation engine's loop, which keeps a contact's
    vectors in registers, and the laws' array methods agree bit for bit.
    """
    fn = normal_force(kind, p, overlap, r)
    kt = increment_shear_stiffness(kind, p, overlap0, fn0, fs0, sliding0, r)
    return coulomb_return3(kind, p, fn, f0 + kt * dt0, f1 + kt * dt1, f2 + kt * dt2, cap)


@njit(cache=True, inline="always")
def coulomb_return3(kind, p, fn, o0, o1, o2, cap):
    """:func:`coulomb_return` in 3D on scalars: the trial ``(o0, o1, o2)``; returns
    ``(fn, ft0, ft1, ft2, sliding, lost)``."""
    if kind == BONDED:
        return fn, o0, o1, o2, False, False
    mag2 = 0.0 + o0 * o0
    mag2 += o1 * o1
    mag2 += o2 * o2
    if not (fn > 0.0):  # lost
        return 0.0, 0.0, 0.0, 0.0, False, True
    limit = p[2] * fn if math.isnan(cap) else cap
    limit = max(limit, 0.0)
    mag = math.sqrt(mag2)
    if mag > limit:
        scale = limit / mag if mag > 0.0 else 0.0
        return fn, o0 * scale, o1 * scale, o2 * scale, True, False
    return fn, o0, o1, o2, False, False


@njit(cache=True)
def increment_shear_stiffnesses(kind, p, overlap0, fs0, sliding0, r):
    """:func:`increment_shear_stiffness` over arrays (C,), ``f_n`` of the start from its
    overlap (as :func:`update_contacts` takes it)."""
    out = np.empty(overlap0.shape[0])
    for k in range(overlap0.shape[0]):
        fn0 = normal_force(kind, p, overlap0[k], r[k]) if kind != BONDED else 0.0
        out[k] = increment_shear_stiffness(kind, p, overlap0[k], fn0, fs0[k], sliding0[k], r[k])
    return out


@njit(cache=True)
def update_contacts(kind, p, overlap0, fs0, sliding0, r, dn, dt, ft0, cap):
    """:func:`update_contact` over arrays (C,), (C, d) from the start overlaps
    ``overlap0`` and the normal approaches ``dn``; ``cap`` (C,) or empty."""
    c, d = dt.shape
    fn = np.empty(c)
    ft = np.empty((c, d))
    sliding = np.zeros(c, dtype=np.bool_)
    lost = np.zeros(c, dtype=np.bool_)
    has_cap = cap.shape[0] == c and c > 0
    for k in range(c):
        lim = cap[k] if has_cap else math.nan
        fn0 = normal_force(kind, p, overlap0[k], r[k]) if kind != BONDED else 0.0
        f, s, lo = update_contact(kind, p, overlap0[k], fn0, fs0[k], sliding0[k], r[k], overlap0[k] + dn[k], dt[k],
                                  ft0[k], lim, ft[k])
        fn[k] = f
        sliding[k] = s
        lost[k] = lo
    return fn, ft, sliding, lost


@njit(cache=True)
def normal_forces(kind, p, overlap, r):
    """:func:`normal_force` over arrays (C,)."""
    out = np.empty(overlap.shape[0])
    for k in range(overlap.shape[0]):
        out[k] = normal_force(kind, p, overlap[k], r[k])
    return out


def law_parameters(law, dim: int) -> tuple[int, np.ndarray]:
    """``(kind, params)`` of a law for the kernels (see the module docstring)."""
    if getattr(law, "name", None) == "bonded":
        return BONDED, np.array([float(law.kn), float(law.ks), 0.0, 0.0, 0.0, 0.0])
    g, nu = float(law.shear_modulus), float(law.poisson_ratio)
    no_slip = 1.0 if getattr(law, "tangential", "mindlin-deresiewicz") == "no-slip" else 0.0
    params = np.array([g / (1.0 - nu), 2.0 * (1.0 - nu) / (math.pi * g), law.friction_coefficient,
                       law.stiffness_ratio, law._unloading_ratio, no_slip])
    return (HM_SPHERE if dim == 3 else HM_DISK), params
