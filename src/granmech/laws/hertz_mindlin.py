"""Nonlinear frictional Hertz-Mindlin contacts (paper Appendix I, Eqs. 24-31).

Spheres (Eqs. 28-31)
--------------------
Hertz: ``f_n = (4/3) E* sqrt(R*) delta^(3/2)`` with ``E* = G/(1-nu)`` (two equal
materials) and ``R* = r/2``, where r is the harmonic-mean radius of Eq. 27.  Its
tangent is ``k_n = 2 E* sqrt(R* delta) = C1 f_n^(1/3)`` with
``C1 = [3 r G^2/(1-nu)^2]^(1/3)`` -- exactly Eqs. 28 and 30 (a test checks this).

Disks, per unit thickness (Eqs. 24-27) -- the dimensional decision
------------------------------------------------------------------
Eq. 24 as printed, ``(1-nu)/(pi G) [2 ln(2r/A) - 1]``, has units of 1/Pa: it is a
**compliance** (metre of approach per N/m of line load), not a stiffness.  granmech
reads it as the *tangent compliance* of the two-disk contact, ``d delta / d f_n``, and
takes its reciprocal as the tangent normal stiffness (Pa = (N/m)/m)::

    k_n = pi G / ((1 - nu) [2 ln(2r/A) - 1]),    A = [2 r (1-nu) f_n / (pi G)]^(1/2)

where A (Eq. 26) is the Hertz half-width of the line contact.  Integrating the
compliance from a load-free contact gives the force-overlap relation that ties the
normal force to the overlap (so that a new contact starts at f_n = 0, delta = 0)::

    delta(f_n) = (2 (1-nu) / (pi G)) f_n ln(2r/A(f_n)).

With ``c = 2(1-nu)/(pi G)`` and ``x = c f_n / (4 r)`` this is ``delta/(2r) = -x ln x``,
inverted in closed form with the Lambert W function, ``x = exp(W_{-1}(-delta/(2r)))``
(valid for ``delta < 2r/e``, far beyond any admissible overlap).

Tangential stiffness (Eqs. 25, 29, 31)
--------------------------------------
``k_t = C2 k_n (1 - f_s/(f_n tan phi_mu))^p`` with ``p = 1/3`` for spheres (Eq. 29),
``p = 1/2`` for disks (Eq. 25) and ``C2 = 2(1-nu)/(2-nu)`` (Eq. 31, Mindlin's ratio;
for disks Eq. 25 calls C2 "a material constant": the same value by default, or set
``c2``).  This is Mindlin-Deresiewicz's stiffness for monotonic loading at constant
normal force, as in the paper; unloading uses the same expression (a simplification).
Coulomb: ``|f_t| <= f_n tan phi_mu``; a contact whose trial force exceeds it slides
and carries no additional tangential force (k_t = 0).  ``phi_mu = 0`` is the
frictionless contact: it is at the Coulomb limit from the start, so its tangential
force and its tangential stiffness are zero (Eqs. 25 and 29 have ``0/0`` there).  A contact is lost when
``f_n <= 0`` (overlap <= 0); it can be regained when the overlap returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import lambertw

from ..contacts import ContactSet
from ..errors import require
from . import kernels
from .base import ContactState, effective_radius, split_approach


def _small_root_of_x_log_x(y: np.ndarray) -> np.ndarray:
    """The root x in (0, 1/e] of ``-x ln x = y`` for y in (0, 1/e]: ``exp(W_-1(-y))``.

    Newton on ``s = ln x`` (``y = -s e^s``, monotone for s < -1) from the asymptotic
    start ``s0 = ln y - ln(-ln y)``, a few vectorised steps instead of the
    complex-valued :func:`scipy.special.lambertw`; where Newton has not settled to
    1e-14 (y near 1/e, where the branch point makes it slow) Lambert W is used.
    """
    ly = np.log(y)
    s = ly - np.log(np.maximum(-ly, 1.0))
    s = np.minimum(s, -1.0 - 1e-9)
    for _ in range(6):
        # f(s) = ln(-s) + s - ln y = 0 (the log of y = -s e^s): smooth and concave
        step = (np.log(-s) + s - ly) / (1.0 / s + 1.0)
        s = np.minimum(s - step, -1.0 - 1e-12)
    bad = ~(np.abs(np.log(-s) + s - ly) <= 1e-14 * np.maximum(1.0, np.abs(ly)))
    x = np.exp(s)
    if bad.any():
        x[bad] = np.real(np.exp(lambertw(-y[bad], k=-1)))
    return x


#: The tangential stiffness variants: the paper's Mindlin-Deresiewicz reduction
#: (Eqs. 25, 29) and the no-slip Mindlin stiffness ``C2 k_n`` up to the Coulomb limit
#: of explicit DEM codes (YADE's, LIGGGHTS' and LAMMPS' Hertz-Mindlin)
TANGENTIAL_VARIANTS = ("mindlin-deresiewicz", "no-slip")


@dataclass(frozen=True)
class HertzMindlin:
    """Frictional Hertz-Mindlin law for disks (2D) and spheres (3D).

    Parameters
    ----------
    shear_modulus : float
        Particle shear modulus G_g (Pa).
    poisson_ratio : float
        Particle Poisson ratio nu_g (-), in [0, 0.5).
    friction_angle : float
        Inter-particle friction angle phi_mu (degrees), in [0, 90).
    c2 : float, optional
        Ratio k_t/k_n at zero shear force; default Eq. 31, 2(1-nu)/(2-nu).
    tangential : {'mindlin-deresiewicz', 'no-slip'}
        The paper's reduction of k_t with f_s/(f_n tan phi) (Eqs. 25, 29), or
        ``C2 k_n`` up to the Coulomb limit (explicit DEM codes).
    """

    shear_modulus: float
    poisson_ratio: float
    friction_angle: float
    c2: float | None = None
    tangential: str = "mindlin-deresiewicz"
    name: str = "hertz-mindlin"
    #: last (state, contacts, k_t) of :meth:`_increment_shear_stiffness` (by identity)
    _kt_cache: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        g, nu, phi = self.shear_modulus, self.poisson_ratio, self.friction_angle
        require(np.isfinite(g) and g > 0, f"hertz-mindlin: --shear-modulus must be positive (Pa), got {g}")
        require(np.isfinite(nu) and 0.0 <= nu < 0.5,
                f"hertz-mindlin: --poisson-ratio must be in [0, 0.5), got {nu}")
        require(np.isfinite(phi) and 0.0 <= phi < 90.0,
                f"hertz-mindlin: --friction-angle must be in [0, 90) degrees, got {phi}")
        require(self.tangential in TANGENTIAL_VARIANTS,
                f"hertz-mindlin: tangential must be one of {', '.join(TANGENTIAL_VARIANTS)}, got {self.tangential!r}")
        if self.c2 is not None:
            require(np.isfinite(self.c2) and self.c2 > 0, f"hertz-mindlin: c2 must be positive, got {self.c2}")

    # ------------------------------------------------------------------ params
    @property
    def friction_coefficient(self) -> float:
        return float(np.tan(np.radians(self.friction_angle)))

    @property
    def frictionless(self) -> bool:
        """phi_mu = 0: no tangential force, no tangential stiffness."""
        return self.friction_angle == 0.0

    @property
    def stiffness_ratio(self) -> float:
        """C2 of Eq. 31 (or the value given)."""
        nu = self.poisson_ratio
        return float(self.c2) if self.c2 is not None else 2.0 * (1.0 - nu) / (2.0 - nu)

    @property
    def _unloading_ratio(self) -> float:
        """k_t/k_n of a sliding contact that unloads: C2, or 0 without friction."""
        return 0.0 if self.frictionless else self.stiffness_ratio

    @property
    def contact_modulus(self) -> float:
        """E* = G/(1 - nu) for two particles of the same material (Pa)."""
        return self.shear_modulus / (1.0 - self.poisson_ratio)

    def _disk_compliance_scale(self) -> float:
        """c = 2(1-nu)/(pi G) (1/Pa)."""
        return 2.0 * (1.0 - self.poisson_ratio) / (np.pi * self.shear_modulus)

    # ------------------------------------------------------------- normal part
    def normal_force(self, overlap, r_eff, dim):
        """f_n(delta): Hertz for spheres; integrated Eq. 24 for disks (see module doc).

        Parameters
        ----------
        overlap : ndarray (m)
        r_eff : ndarray
            r of Eq. 27 (m).
        dim : int
        """
        overlap = np.asarray(overlap, dtype=float)
        delta = np.maximum(overlap, 0.0)
        if dim == 3:
            r_star = 0.5 * r_eff
            return 4.0 / 3.0 * self.contact_modulus * np.sqrt(r_star) * delta**1.5
        c = self._disk_compliance_scale()
        y = delta / (2.0 * r_eff)
        y = np.minimum(y, 1.0 / np.e)
        x = np.zeros_like(y)
        pos = y > 0
        x[pos] = _small_root_of_x_log_x(y[pos])
        return 4.0 * r_eff * x / c

    def normal_stiffness(self, normal_force, r_eff, dim):
        """Tangent k_n(f_n): Eq. 28 (spheres) or the reciprocal of Eq. 24 (disks)."""
        fn = np.maximum(np.asarray(normal_force, dtype=float), 0.0)
        g, nu = self.shear_modulus, self.poisson_ratio
        if dim == 3:
            c1 = (3.0 * r_eff * g**2 / (1.0 - nu) ** 2) ** (1.0 / 3.0)  # Eq. 30
            return c1 * np.cbrt(fn)  # Eq. 28
        kn = np.zeros_like(fn)
        pos = fn > 0
        a = np.sqrt(2.0 * r_eff[pos] * (1.0 - nu) * fn[pos] / (np.pi * g))  # Eq. 26
        compliance = (1.0 - nu) / (np.pi * g) * (2.0 * np.log(2.0 * r_eff[pos] / a) - 1.0)  # Eq. 24
        kn[pos] = 1.0 / compliance
        return kn

    def tangential_stiffness(self, kn, fn, fs, dim):
        """Eq. 25 (disks) / Eq. 29 (spheres): C2 k_n (1 - f_s/(f_n tan phi))^p."""
        mu = self.friction_coefficient
        if self.frictionless:  # at the Coulomb limit from the start (0/0 in the formula)
            return np.zeros_like(np.asarray(kn, dtype=float))
        if self.tangential == "no-slip":
            return self.stiffness_ratio * np.asarray(kn, dtype=float)
        p = 1.0 / 3.0 if dim == 3 else 0.5
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(fn > 0, fs / (fn * mu), 1.0) if mu > 0 else np.where(fs > 0, 1.0, 0.0)
        ratio = np.clip(np.nan_to_num(ratio, nan=1.0), 0.0, 1.0)
        return self.stiffness_ratio * kn * (1.0 - ratio) ** p

    # ------------------------------------------------------------------- stages
    def initial_state(self, contacts: ContactSet, radii) -> ContactState:
        r = effective_radius(radii[contacts.i], radii[contacts.j])
        fn = self.normal_force(contacts.overlap, r, contacts.dim)
        lost = ~(fn > 0)
        return ContactState(fn, np.zeros((contacts.n_contacts, contacts.dim)),
                            np.zeros(contacts.n_contacts, dtype=bool), lost)

    def update(self, state, contacts, radii, approach, cap=None) -> ContactState:
        """Forces after the approach increment ``approach`` (C, d) from ``state``.

        ``cap`` (C,), optional, replaces the Coulomb limit ``mu f_n`` by given values
        (N, or N/m in 2D): with the cap fixed, the increment is the minimum of a convex
        energy (see :meth:`increment_tangent`), which is how the solver iterates.
        The compiled kernel :func:`granmech.laws.kernels.update_contacts` does the
        work, contact by contact, as in the relaxation engine's step loop.
        """
        r = effective_radius(radii[contacts.i], radii[contacts.j])
        dn, dt = split_approach(approach, contacts.normal)
        kind, params = self.kernel_parameters(contacts.dim)
        fs0 = np.linalg.norm(state.tangential_force, axis=1)
        caps = np.empty(0) if cap is None else np.ascontiguousarray(cap, dtype=float)
        fn, ft, sliding, lost = kernels.update_contacts(
            kind, params, np.ascontiguousarray(contacts.overlap, dtype=float), fs0,
            np.ascontiguousarray(state.sliding), r, dn, np.ascontiguousarray(dt),
            np.ascontiguousarray(state.tangential_force, dtype=float), caps)
        return ContactState(fn, ft, sliding, lost)

    def kernel_parameters(self, dim: int):
        """``(kind, params)`` of this law for :mod:`granmech.laws.kernels`."""
        return kernels.law_parameters(self, dim)

    def _increment_shear_stiffness(self, state, contacts, r):
        """k_t for an increment: Eq. 25/29 at the state of the start of the increment.

        Held constant within the increment (a forward-Euler integration of the rate
        law, exact as the increments shrink): near the Coulomb limit Eq. 29 has an
        infinite slope in f_s/f_n, which would make an implicit update ill-posed.
        """
        cached = self._kt_cache
        if cached is not None and cached[0] is state and cached[1] is contacts:
            return cached[2]  # the solver evaluates one increment many times
        d = contacts.dim
        fn0 = self.normal_force(contacts.overlap, r, d)
        kn0 = self.normal_stiffness(fn0, r, d)
        fs0 = np.linalg.norm(state.tangential_force, axis=1)
        kt = self.tangential_stiffness(kn0, fn0, fs0, d)
        # a contact that is sliding keeps sliding at the elastic shear stiffness of a
        # fresh unloading (Mindlin: unloading restarts from C2 k_n)
        kt = np.where(state.sliding, self._unloading_ratio * kn0, kt)
        object.__setattr__(self, "_kt_cache", (state, contacts, kt))
        return kt

    def increment_tangent(self, state, contacts, radii, approach, cap=None):
        """Derivative of :meth:`update` with respect to the approach increment.

        Stick: ``k_n n n + k_t (I - n n)``.  Slide (Coulomb return onto
        ``f_t = c u``, ``u`` the trial direction): ``k_n n n + (c k_t/|f_t^trial|)
        (I - n n - u u)``, plus ``mu k_n u n`` when the cap is the Coulomb limit
        ``c = mu f_n`` itself (``cap=None``: the exact tangent, not symmetric).  With
        a fixed ``cap`` the tangent is symmetric positive semi-definite: it is the
        Hessian of the convex increment energy ``Phi_n(delta) + psi_t``, where
        ``psi_t`` is the elastic-plastic (Moreau-envelope) energy of a tangential
        spring ``k_t`` capped at ``c``.  Lost: zero.  Exact where the update is
        smooth (k_t is constant within an increment).

        Returns
        -------
        ndarray, shape (C, d, d)
        """
        d = contacts.dim
        r = effective_radius(radii[contacts.i], radii[contacts.j])
        n = contacts.normal
        dn, dt = split_approach(approach, n)
        fn = self.normal_force(contacts.overlap + dn, r, d)
        lost = ~(fn > 0)
        kn = self.normal_stiffness(fn, r, d)
        kt = self._increment_shear_stiffness(state, contacts, r)
        trial = state.tangential_force + kt[:, None] * dt
        mag = np.linalg.norm(trial, axis=1)
        mu = self.friction_coefficient
        limit = mu * fn if cap is None else np.asarray(cap, dtype=float)
        sliding = (mag > limit) & ~lost & (mag > 0)
        nn = n[:, :, None] * n[:, None, :]
        eye = np.eye(d)[None]
        j_trial = kt[:, None, None] * (eye - nn)  # d trial / d approach
        k = kn[:, None, None] * nn + j_trial
        if sliding.any():
            s = np.flatnonzero(sliding)
            u = trial[s] / mag[s, None]
            uu = u[:, :, None] * u[:, None, :]
            k[s] = (kn[s, None, None] * nn[s]
                    + (limit[s] / mag[s])[:, None, None] * np.einsum("cab,cbe->cae", eye - uu, j_trial[s]))
            if cap is None:
                k[s] += mu * kn[s, None, None] * u[:, :, None] * n[s][:, None, :]
            else:  # symmetric in exact arithmetic: make it so in floating point
                k[s] = 0.5 * (k[s] + k[s].transpose(0, 2, 1))
        k[lost] = 0.0
        return k

    def stiffness(self, state, contacts, radii, consistent: bool = True):
        """Tangent k_n, k_t (Eq. 4); k_t = 0 on sliding contacts unless ``consistent`` is
        False (the elastic stiffness of Eq. 25/29, used as an initial-stress iteration
        matrix when the consistent tangent is singular)."""
        d = contacts.dim
        r = effective_radius(radii[contacts.i], radii[contacts.j])
        fn = np.where(state.lost, 0.0, state.normal_force)
        kn = self.normal_stiffness(fn, r, d)
        fs = np.linalg.norm(state.tangential_force, axis=1)
        kt = self.tangential_stiffness(kn, fn, fs, d)
        if consistent:
            kt = np.where(state.sliding, 0.0, kt)
        else:  # a sliding contact unloads elastically (Mindlin: from C2 k_n)
            kt = np.where(state.sliding, self._unloading_ratio * kn, kt)
        kt = np.where(state.lost, 0.0, kt)
        kn = np.where(state.lost, 0.0, kn)
        return kn, kt
