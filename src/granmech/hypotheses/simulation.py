"""The computer simulation method (Appendix I, Eqs. 32-33): quasi-static equilibrium of
every particle with a sparse global stiffness matrix.

Built on the shared :class:`~granmech.engines.newton.IncrementSolver`; the relaxed
(initial) moduli are the Schur complement of the assembled stiffness onto the
macroscopic strain: the uniform-strain stiffness minus the non-affine correction.
"""

from __future__ import annotations

from ..contacts import ContactSet
from ..errors import require
from ..laws.base import ContactState
from ..packing import Packing
from ..mechanics.moduli import engineering_moduli
from ..engines.newton import IncrementSolver, relaxed_macro_stiffness
from ..mechanics.system import Control, Increment, SystemState, start_state
from ..mechanics.moduli import ModuliResult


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
