"""The computer simulation method (Appendix I, Eqs. 32-33): quasi-static equilibrium of
every particle with a sparse global stiffness matrix.

Built on the shared :class:`~granmech.engines.newton.IncrementSolver`; the relaxed
(initial) moduli are the Schur complement of the assembled stiffness onto the
macroscopic strain: the uniform-strain stiffness minus the non-affine correction.
"""

from __future__ import annotations

import numpy as np

from ..contacts import ContactSet
from ..engines.newton import IncrementSolver
from ..engines.newton_algebra import factorize_tangent, stabilised_free_block
from ..errors import GranmechError, require
from ..laws.base import ContactState, contact_stiffness_matrices
from ..mechanics.assembly import assemble
from ..mechanics.kinematics import macro_basis
from ..mechanics.moduli import ModuliResult, engineering_moduli
from ..mechanics.solvers import NotPositiveDefinite, Singular
from ..mechanics.system import Control, Increment, SystemState, free_particle_dofs, start_state
from ..packing import Packing
from ..runtime.threads import one_blas_thread


@one_blas_thread()
def relaxed_macro_stiffness(packing: Packing, contacts: ContactSet, contact_state: ContactState, law,
                            backend: str | None = None, rotational=None, geometric: bool = False) -> np.ndarray:
    """V C_relaxed on the symmetric components: K_ee - K_eq K_qq^-1 K_qe (Schur complement).

    The uniform strain stiffness minus the non-affine correction from relaxing the
    particle translations and rotations (fluctuations) at fixed macroscopic strain.

    ``rotational`` (a :class:`~granmech.laws.RotationalSprings`) adds the contact
    couples of Eqs. 5-6 (G_ij on the relative rotation, Eq. 2) to the particle block.
    ``geometric`` adds the geometric stiffness of the contact forces
    (:mod:`~granmech.mechanics.geometric`; off by default, as in the paper): the
    tangent is then non-symmetric, and so is the returned stiffness, which relates
    increments of ``V sigma`` to the strain.

    Returns
    -------
    relaxed : ndarray, shape (n_sym, n_sym)
        Voigt stiffness (Pa) times the volume.
    tensor : ndarray, shape (d, d, d, d)
        The uniform-strain C_ijkl of the same assembly (Eq. 8, Pa).
    """
    _, _, n_sym = macro_basis(packing.dim)
    kn, kt = law.stiffness(contact_state, contacts, packing.radii)
    kmat = contact_stiffness_matrices(kn, kt, contacts.normal)
    gmat = rotational.matrices(contacts.normal) if rotational is not None and rotational.active else None
    asm = assemble(contacts, kmat, packing.volume, gmat)
    if geometric:
        asm = IncrementSolver._with_geometric(asm, contacts, contact_state)
    held, free = free_particle_dofs(contacts, kn, kt, packing.periodic, gmat is not None)
    require(held.any(), "no particle is held by its contacts: the packing carries no load")
    kee = asm.macro[:n_sym, :n_sym]
    kqe = asm.coupling[free][:, :n_sym]
    keq = asm.coupling_eq_t[free][:, :n_sym].T
    try:
        solve = factorize_tangent(stabilised_free_block(asm, free), asm.symmetric, backend)
    except (NotPositiveDefinite, Singular):
        raise GranmechError("the particle stiffness matrix is singular: the packing has a mechanism "
                            "(floating particles or clusters); moduli by simulation are undefined") from None
    schur = kee - keq @ solve(kqe)
    return (0.5 * (schur + schur.T) if asm.symmetric else schur), asm.tensor


def simulation_moduli(packing: Packing, contacts: ContactSet, state: ContactState, law,
                      backend: str | None = None, rotational=None, geometric: bool = False) -> ModuliResult:
    """Initial moduli by the simulation method (Table 3, column 3).

    The returned ``tensor`` is the uniform-strain C_ijkl (the relaxed moduli are a
    Voigt matrix; the relaxed fourth-order tensor is not unique on its skew part).
    ``rotational`` adds rotational springs (Eqs. 5-6); in the uniform strain model they
    do not act, every particle rotating alike (Eq. 2 gives zero relative rotation).
    ``geometric`` adds the geometric stiffness of the contact forces (Kuhn & Chang
    2006; :mod:`granmech.mechanics.geometric`), off by default as in the paper.
    """
    require(contacts.n_contacts > 0, "the packing has no contacts: nothing carries load")
    relaxed, tensor = relaxed_macro_stiffness(packing, contacts, state, law, backend, rotational, geometric)
    voigt = relaxed / packing.volume
    return ModuliResult(tensor, voigt, engineering_moduli(voigt), "simulation")


class QuasiStaticSimulation:
    """Incremental quasi-static loading with equilibrium of every particle.

    Parameters
    ----------
    law : contact law
    tolerance : float
        Largest unbalanced force / mean contact force at convergence (default 1e-6).
    max_iterations : int
    backend : str, optional
        Sparse Cholesky backend.
    """

    def __init__(self, law, tolerance: float = 1e-6, max_iterations: int = 30, backend=None,
                 detect_new_contacts=None, geometric: bool = False):
        self.law = law
        self.solver = IncrementSolver(law, "simulation", tolerance, max_iterations, detect_new_contacts, backend,
                                      geometric=geometric)

    def start(self, packing: Packing, contacts: ContactSet, contact_state: ContactState) -> SystemState:
        return start_state(packing, contacts, contact_state)

    def step(self, ss: SystemState, control: Control) -> tuple[SystemState, Increment]:
        """One increment; a failed increment returns the old state and a record with
        ``converged=False`` and a message such as "failure at stress ratio 3.1"."""
        return self.solver.step(ss, control)
