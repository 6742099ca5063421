"""The micro-structural continuum model under the uniform strain hypothesis (Eqs. 7-16).

It is the discrete system of :mod:`granmech.mechanics.assembly` with the particle
fluctuations held at zero: every contact sees the approach ``eps^T l`` (Eq. 12) of one
non-symmetric strain (Eq. 9), whose skew part -- the mean particle rotation -- is closed
by moment balance (the skew stress increment is zero).

* :func:`uniform_strain_moduli` -- C_ijkl of Eq. 8, the Voigt stiffness and the
  engineering moduli at the current state.
* :class:`UniformStrainModel` -- the incremental nonlinear driver of Eqs. 14-16.

Iteration within an increment (Eq. 14)
-------------------------------------
The paper iterates with an initial-stress method: the excess tangential force of
sliding contacts is converted to an unbalanced stress (Eq. 13) and applied back.
granmech solves the same residual -- target stress minus the stress of the updated
contact forces -- by modified Newton with the law's current tangent (Eq. 4, k_t = 0 on
sliding contacts), which converges in a few iterations instead of tens.

Evolution (Eqs. 15-16)
----------------------
At the end of each increment the centroids follow the symmetric part of the strain,
``x -> (I - eps_sym) x`` (compression positive), so ``l -> (I - eps_sym) l`` and
``V -> det(I - eps_sym) V``.  Eq. 15 as printed also applies the skew part (the
particles' excess rotation) to the branch vectors; but centroids move with the
displacement field, not with the particle rotations, so granmech rotates only the
contact forces' frames.  Eq. 16 (``V = (1 + tr eps) V0``) is the first-order form of the
determinant used here.  Stress targets are absolute (sigma_start + k d sigma), so the
second-order differences of the geometric update never accumulate.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..contacts import ContactSet, refresh_geometry
from ..errors import GranmechError, require
from ..laws.base import ContactState, contact_stiffness_matrices
from ..packing import Packing
from .assembly import macro_stiffness, stiffness_tensor, stress
from .kinematics import macro_basis, macro_coordinates, macro_operator, strain_tensor
from .moduli import engineering_moduli, voigt_stiffness


def tangent_matrices(law, state: ContactState, contacts: ContactSet, radii) -> np.ndarray:
    """K_ij of Eq. 4 for every contact at ``state``, shape (C, d, d)."""
    kn, kt = law.stiffness(state, contacts, radii)
    return contact_stiffness_matrices(kn, kt, contacts.normal)


@dataclass(frozen=True)
class ModuliResult:
    """Stiffness of a packing: C_ijkl (Pa), Voigt matrix (Pa) and engineering moduli."""

    tensor: np.ndarray
    voigt: np.ndarray
    moduli: dict
    method: str


def uniform_strain_moduli(packing: Packing, contacts: ContactSet, state: ContactState, law) -> ModuliResult:
    """Initial moduli by the uniform strain method (Table 3, column 2).

    Raises
    ------
    GranmechError
        For a packing with no (active) contacts.
    """
    require(contacts.n_contacts > 0, "the packing has no contacts: nothing carries load")
    k = tangent_matrices(law, state, contacts, packing.radii)
    tensor = stiffness_tensor(contacts.branch, k, packing.volume)
    voigt = voigt_stiffness(tensor)
    return ModuliResult(tensor, voigt, engineering_moduli(voigt), "uniform-strain")


# --------------------------------------------------------------------------- driver
@dataclass(frozen=True)
class Control:
    """Mixed stress/strain control of one increment, per macroscopic component.

    Components follow :func:`~granmech.mechanics.kinematics.macro_basis` (Voigt order,
    then the skew parts).

    Attributes
    ----------
    stress_controlled : ndarray of bool, shape (d*d,)
    increment : ndarray, shape (d*d,)
        Stress increment (Pa) on stress-controlled components, strain increment
        (engineering shear) on strain-controlled ones.
    """

    stress_controlled: np.ndarray
    increment: np.ndarray

    @classmethod
    def stress_path(cls, dim: int, d_stress: dict) -> "Control":
        """All components stress controlled; ``d_stress`` maps labels ('yy', ...) to Pa."""
        _, labels, _ = macro_basis(dim)
        inc = np.zeros(dim * dim)
        for key, value in d_stress.items():
            require(key in labels, f"unknown stress component {key!r}; use one of {labels}")
            inc[labels.index(key)] = value
        return cls(np.ones(dim * dim, dtype=bool), inc)

    @classmethod
    def mixed(cls, dim: int, d_stress: dict, d_strain: dict) -> "Control":
        """Strain control on the components in ``d_strain``, stress control elsewhere."""
        base = cls.stress_path(dim, d_stress)
        _, labels, _ = macro_basis(dim)
        mask = base.stress_controlled.copy()
        inc = base.increment.copy()
        for key, value in d_strain.items():
            require(key in labels, f"unknown strain component {key!r}; use one of {labels}")
            k = labels.index(key)
            mask[k] = False
            inc[k] = value
        return cls(mask, inc)


@dataclass(frozen=True)
class Increment:
    """Record of one converged increment."""

    stress: np.ndarray  # (d, d) Pa
    strain: np.ndarray  # (d, d) accumulated symmetric strain, compression positive
    volumetric_strain: float  # 1 - V/V0, compression positive
    stress_ratio: float  # sigma_axial / sigma_lateral
    sliding_fraction: float
    lost_fraction: float
    iterations: int
    residual: float  # max |unbalanced stress| / stress scale


@dataclass(frozen=True)
class ModelState:
    """Everything the model carries from one increment to the next."""

    packing: Packing
    contacts: ContactSet
    contact_state: ContactState
    stress: np.ndarray
    strain: np.ndarray
    initial_volume: float


class UniformStrainModel:
    """Incremental nonlinear loading under the uniform strain hypothesis (Eqs. 14-16).

    Parameters
    ----------
    law : contact law
    tolerance : float
        Converged when the largest unbalanced stress component is at most
        ``tolerance`` times the largest stress magnitude.
    max_iterations : int
    """

    def __init__(self, law, tolerance: float = 1e-9, max_iterations: int = 100):
        require(tolerance > 0, "tolerance must be positive")
        self.law = law
        self.tolerance = tolerance
        self.max_iterations = max_iterations

    def start(self, packing: Packing, contacts: ContactSet, contact_state: ContactState) -> ModelState:
        sig = stress(contacts.branch, contact_state.forces(contacts.normal), packing.volume)
        d = packing.dim
        return ModelState(packing, contacts, contact_state, sig, np.zeros((d, d)), packing.volume)

    def step(self, ms: ModelState, control: Control) -> tuple[ModelState, Increment]:
        """Solve one increment; returns the new state and its record.

        Raises
        ------
        GranmechError
            When Eq. 14 cannot be satisfied (no contacts left, or no convergence);
            the message says at which stress ratio.
        """
        pk, cs, st = ms.packing, ms.contacts, ms.contact_state
        d = pk.dim
        vol = pk.volume
        radii = pk.radii
        free = control.stress_controlled
        target = macro_coordinates(ms.stress) + np.where(free, control.increment, 0.0)
        e = np.where(free, 0.0, control.increment)
        be = macro_operator(cs.branch)
        scale = max(np.abs(target).max(), np.abs(ms.stress).max(), 1e-300)
        residual = np.inf
        for it in range(1, self.max_iterations + 1):
            new = self.law.update(st, cs, radii, be @ e)
            sig = stress(cs.branch, new.forces(cs.normal), vol)
            r = (target - macro_coordinates(sig))[free]
            residual = float(np.abs(r).max()) / scale if r.size else 0.0
            if residual <= self.tolerance:
                break
            k = tangent_matrices(self.law, new, cs, radii)
            m = macro_stiffness(stiffness_tensor(cs.branch, k, vol), 1.0)
            mff = m[np.ix_(free, free)]
            delta = np.linalg.lstsq(mff, r, rcond=1e-12)[0]
            if not np.all(np.isfinite(delta)):
                break
            e = e.copy()
            e[free] += delta
        else:
            it = self.max_iterations
        if not residual <= self.tolerance:
            raise GranmechError(
                f"uniform strain: Eq. 14 not satisfied after {it} iterations (residual {residual:.2e}) "
                f"at stress ratio {_ratio(ms.stress):.3g}: the assembly has failed")
        eps = strain_tensor(e, d)
        eps_sym = 0.5 * (eps + eps.T)
        pk_new = pk.deformed(np.eye(d) - eps_sym)
        cs_new = refresh_geometry(pk_new, cs)
        st_new = new.rotated_to(cs_new.normal)
        sig_new = stress(cs.branch, new.forces(cs.normal), vol)
        nxt = ModelState(pk_new, cs_new, st_new, sig_new, ms.strain + eps_sym, ms.initial_volume)
        rec = Increment(sig_new, nxt.strain, 1.0 - pk_new.volume / ms.initial_volume, _ratio(sig_new),
                        float(new.sliding.mean()) if cs.n_contacts else 0.0,
                        float(new.lost.mean()) if cs.n_contacts else 0.0, it, residual)
        return nxt, rec


def _ratio(sig: np.ndarray) -> float:
    """Stress ratio sigma_axial / sigma_lateral: yy/xx in 2D, zz/xx in 3D."""
    d = sig.shape[0]
    return float(sig[d - 1, d - 1] / sig[0, 0]) if sig[0, 0] != 0 else float("nan")
