"""The static hypothesis: contact forces from the macroscopic stress through the fabric.

The dual of the uniform strain model ("Estimates of elastic modulus for media of
randomly packed granules", Appl. Mech. Rev. 47 (1994) S197, which proposes it and calls
the two results upper and lower *estimates*; Kruyt & Rothenburg, Int. J. Solids Struct.
39 (2002) 311-324, on bounds): every contact
carries the force that a uniform stress sigma gives it through the fabric tensor,

    f_c = V sigma A^-1 l_c,      A = sum_c l_c (x) l_c,                  (S1)

which reproduces the stress exactly, ``(1/V) sum_c l_c (x) f_c = sigma`` (Eq. 13), and
the complementary energy of these forces defines a compliance,

    1/2 sum_c f_c . K_c^-1 f_c = 1/2 V sigma : S : sigma,                 (S2)

whose inverse is the estimate.  What it bounds (``docs/hypotheses.md``):

* always ``C_static <= C_us`` (the forces reproduce sigma, which is all the dual of
  the uniform strain model asks of them);
* ``C_static <= C_sim`` only where the forces (S1) are statically admissible -- every
  particle in force and moment equilibrium -- which holds on lattices whose particles
  all see the same fabric and are centres of their neighbours' positions
  (:func:`static_imbalance` measures it), not on random packings, where the estimate
  can exceed the relaxed stiffness.

A contact with a singular K_c (sliding: k_t = 0, or frictionless) has an infinite
compliance along its tangent plane, where (S1) generally puts a force: the estimate is
undefined and :func:`static_moduli` says so.  Lost contacts (K_c = 0) are no contacts:
they are left out of A and of (S2), as the assembly leaves them out.  Rotational springs
do not enter: the trial field carries no couples (zero couples are admissible and cost
no complementary energy).
"""

from __future__ import annotations

import numpy as np

from ..contacts import ContactSet
from ..errors import GranmechError, require
from ..laws.base import ContactState, contact_stiffness_matrices
from ..packing import Packing
from ..mechanics.assembly import particle_loads
from ..mechanics.kinematics import macro_basis
from ..mechanics.local_fluctuations import voigt_tensor
from ..mechanics.moduli import engineering_moduli
from ..mechanics.moduli import ModuliResult


def stress_basis(dim: int) -> np.ndarray:
    """Stress tensors of unit Voigt stress components, shape (n_sym, d, d).

    ``sigma = sum_a s_a E_a`` for the Voigt stress vector s (xx yy [zz] [yz zx] xy):
    ``E = e_k e_k`` for a normal component and ``e_k e_l + e_l e_k`` for a shear, so that
    ``s . eps_engineering = sigma : eps``.
    """
    basis, _, n_sym = macro_basis(dim)
    return basis[:n_sym] * np.where(np.arange(n_sym) < dim, 1.0, 2.0)[:, None, None]


def fabric_tensor(branch: np.ndarray) -> np.ndarray:
    """A = sum_c l_c (x) l_c (m^2), shape (d, d)."""
    return branch.T @ branch


def static_forces(branch: np.ndarray, stress: np.ndarray, volume: float) -> np.ndarray:
    """Contact forces of the static hypothesis, Eq. (S1): ``f_c = V sigma A^-1 l_c``.

    Parameters
    ----------
    branch : ndarray, shape (C, d)
        Branch vectors of the carrying contacts (m).
    stress : ndarray, shape (d, d)
        Symmetric macroscopic stress (Pa, compression positive).
    volume : float
        V (m^3, or m^2 in 2D).

    Returns
    -------
    ndarray, shape (C, d)
        Forces on j by i (N, or N/m in 2D); their Eq. 13 stress is ``stress``.
    """
    g = np.linalg.solve(fabric_tensor(branch), branch.T).T  # A^-1 l (A symmetric)
    return volume * g @ np.asarray(stress, dtype=float).T


def static_compliance(branch: np.ndarray, compliance: np.ndarray, volume: float) -> np.ndarray:
    """Voigt compliance of the static hypothesis, Eq. (S2) (1/Pa).

    Parameters
    ----------
    branch : ndarray, shape (C, d)
        Branch vectors l (m).
    compliance : ndarray, shape (C, d, d)
        K_c^-1 of every contact (m/N, or 1/Pa in 2D).
    volume : float

    Returns
    -------
    ndarray, shape (n_sym, n_sym)
        S with ``eps_engineering = S s`` for the Voigt stress s:
        ``S = (1/V) sum_c F_c^T K_c^-1 F_c`` with ``f_c = F_c s``.
    """
    d = branch.shape[1]
    g = np.linalg.solve(fabric_tensor(branch), branch.T).T  # (C, d)
    force_per_stress = volume * np.einsum("aij,cj->cia", stress_basis(d), g)  # F_c, (C, d, n_sym)
    displacement = np.matmul(compliance, force_per_stress)  # K_c^-1 F_c
    n_sym = force_per_stress.shape[2]
    # sum_c F_c^T K_c^-1 F_c as one (n_sym, C d) @ (C d, n_sym) product
    s = force_per_stress.reshape(-1, n_sym).T @ displacement.reshape(-1, n_sym) / volume
    return 0.5 * (s + s.T)


def static_imbalance(contacts: ContactSet, stress: np.ndarray, volume: float) -> tuple[float, float]:
    """How far the forces (S1) are from particle equilibrium (statical admissibility).

    Parameters
    ----------
    contacts : ContactSet
        The carrying contacts.
    stress : ndarray, shape (d, d)
    volume : float

    Returns
    -------
    force, moment : float
        The largest net force on a particle over the mean contact force magnitude, and
        the largest net moment over (mean force x mean branch length).  Both zero (to
        round-off) exactly when the trial forces are statically admissible for this
        stress, and only then is the static estimate's energy a rigorous lower bound
        of the relaxed one along it.
    """
    f = static_forces(contacts.branch, stress, volume)
    force, moment = particle_loads(contacts, f)
    scale = float(np.mean(np.linalg.norm(f, axis=1)))
    arm = float(np.mean(contacts.length))
    if scale == 0:
        return 0.0, 0.0
    return (float(np.abs(force).max() / scale), float(np.abs(moment).max() / (scale * arm)))


def static_moduli(packing: Packing, contacts: ContactSet, state: ContactState, law,
                  rotational=None) -> ModuliResult:
    """Moduli by the static hypothesis (uniform stress through the fabric).

    Parameters
    ----------
    packing, contacts, state, law
        The tangent k_n, k_t of Eq. 4 is taken at ``state``.
    rotational : RotationalSprings, optional
        Accepted for a common signature; it does not change the estimate (no couples in
        the trial field).

    Returns
    -------
    ModuliResult
        ``voigt`` = S^-1 (Pa); ``tensor`` its minor-symmetric C_ijkl.

    Raises
    ------
    GranmechError
        When a contact that carries load has no tangential (or normal) stiffness --
        sliding, or a frictionless law: its compliance is infinite -- naming how many;
        for no carrying contact, or a fabric tensor that is singular.
    """
    require(contacts.n_contacts > 0, "the packing has no contacts: nothing carries load")
    kn, kt = law.stiffness(state, contacts, packing.radii)
    carries = (kn > 0) | (kt > 0)
    require(carries.any(), "no contact carries load (all are lost): the packing has no stiffness")
    soft = carries & ((kn <= 0) | (kt <= 0))
    if soft.any():
        n_soft = int(soft.sum())
        sliding = int((soft & state.sliding).sum())
        raise GranmechError(
            f"static hypothesis: {n_soft} of the {int(carries.sum())} carrying contacts "
            f"({sliding} sliding) have no tangential stiffness, so their compliance K_c^-1 is infinite and "
            "the static estimate is undefined; use the particle, pair or simulation estimate")
    branch, normal = contacts.branch[carries], contacts.normal[carries]
    fabric = fabric_tensor(branch)
    eig = np.linalg.eigvalsh(fabric)
    require(eig.min() > 1e-12 * eig.max(),
            "static hypothesis: the fabric tensor sum l (x) l is singular (all branch vectors in a plane)")
    compliance = contact_stiffness_matrices(1.0 / kn[carries], 1.0 / kt[carries], normal)
    s = static_compliance(branch, compliance, packing.volume)
    w = np.linalg.eigvalsh(s)
    require(np.all(np.isfinite(s)) and w.min() > 0, "static hypothesis: the compliance is singular")
    voigt = np.linalg.inv(s)
    voigt = 0.5 * (voigt + voigt.T)
    return ModuliResult(voigt_tensor(voigt), voigt, engineering_moduli(voigt), "static")
