"""The micro-structural continuum model under the uniform strain hypothesis (Eqs. 7-16).

It is the discrete system of :mod:`granmech.mechanics.assembly` with the particle
fluctuations held at zero: every contact sees the approach ``eps^T l`` (Eq. 12) of one
non-symmetric strain (Eq. 9), whose skew part -- the mean particle rotation -- is closed
by moment balance (the skew stress increment is zero).

* :func:`uniform_strain_moduli` -- C_ijkl of Eq. 8, the Voigt stiffness and the
  engineering moduli at the current state.
* :class:`UniformStrainModel` -- the incremental nonlinear driver of Eqs. 14-16.

Iteration within an increment (Eq. 14)
--------------------------------------
The paper iterates with an initial-stress method: the excess tangential force of
sliding contacts is converted to an unbalanced stress (Eq. 13) and applied back.
granmech solves the same residual -- target stress minus the stress of the updated
contact forces -- by modified Newton with the law's current tangent (Eq. 4, k_t = 0 on
sliding contacts), which converges in a few iterations instead of tens.  The solver is
the one of the simulation method (:mod:`granmech.mechanics.system`) with no particle
unknowns.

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

import numpy as np

from ..contacts import ContactSet
from ..errors import GranmechError, require
from ..laws.base import ContactState, contact_stiffness_matrices
from ..packing import Packing
from ..mechanics.assembly import stiffness_tensor
from ..mechanics.moduli import ModuliResult, engineering_moduli, voigt_stiffness
from ..engines.newton import IncrementSolver
from ..mechanics.system import Control, Increment, SystemState, start_state


def tangent_matrices(law, state: ContactState, contacts: ContactSet, radii) -> np.ndarray:
    """K_ij of Eq. 4 for every contact at ``state``, shape (C, d, d)."""
    kn, kt = law.stiffness(state, contacts, radii)
    return contact_stiffness_matrices(kn, kt, contacts.normal)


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
class UniformStrainModel:
    """Incremental nonlinear loading under the uniform strain hypothesis (Eqs. 14-16).

    The shared :class:`~granmech.engines.newton.IncrementSolver` with no particle
    unknowns: the fluctuations are held at zero.

    Parameters
    ----------
    law : contact law
    tolerance : float
        Converged when the largest unbalanced stress component is at most
        ``tolerance`` times the largest stress magnitude.
    max_iterations : int
    geometric : bool
        Balance the stress on the deformed configuration of each increment (see
        :class:`~granmech.engines.newton.IncrementSolver`); off as in the paper.
    """

    def __init__(self, law, tolerance: float = 1e-9, max_iterations: int = 100, geometric: bool = False):
        self.law = law
        self.solver = IncrementSolver(law, "uniform-strain", tolerance, max_iterations, geometric=geometric)

    def start(self, packing: Packing, contacts: ContactSet, contact_state: ContactState) -> SystemState:
        return start_state(packing, contacts, contact_state)

    def step(self, ms: SystemState, control: Control) -> tuple[SystemState, Increment]:
        """Solve one increment; returns the new state and its record.

        Raises
        ------
        GranmechError
            When Eq. 14 cannot be satisfied; the message says at which stress ratio.
        """
        nxt, rec = self.solver.step(ms, control)
        if not rec.converged:
            raise GranmechError(f"uniform strain: {rec.message}")
        return nxt, rec

