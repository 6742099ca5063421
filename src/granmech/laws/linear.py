"""Linear bonded contacts (Table 2, columns 5-6): constant k_n, k_s.

No sliding and no separation: the bond carries tension.  The normal force is tied to
the overlap, ``f_n = k_n * overlap``, so a packing compressed with this law starts in
equilibrium with its own contact forces; the tangential force is incremental,
``d f_t = k_s d delta_t``.

Units: k_n, k_s in N/m for spheres; **per unit thickness** for disks, (N/m)/m = Pa.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..contacts import ContactSet
from ..errors import require
from . import kernels
from .base import ContactState, split_approach


_UNIT = "N/m; N/m per metre of thickness in 2D"


@dataclass(frozen=True)
class LinearBonded:
    """Linear bonded contact law.

    Parameters
    ----------
    kn : float
        Normal stiffness k_n (N/m in 3D; N/m per metre of thickness in 2D).
    ks : float
        Tangential stiffness k_s (same units); both positive.
    """

    kn: float
    ks: float
    name: str = "bonded"
    friction_coefficient: float = float("inf")

    def __post_init__(self):
        # both in (0, inf), as the run configuration declares them (law.kn, law.ks)
        require(np.isfinite(self.kn) and self.kn > 0,
                f"bonded law: --kn must be a positive stiffness ({_UNIT}), got {self.kn}")
        require(np.isfinite(self.ks) and self.ks > 0,
                f"bonded law: --ks must be a positive stiffness ({_UNIT}), got {self.ks}")

    def normal_force(self, overlap, r_eff, dim):
        return self.kn * np.asarray(overlap, dtype=float)

    def normal_stiffness(self, normal_force, r_eff, dim):
        return np.full_like(np.asarray(normal_force, dtype=float), self.kn)

    def initial_state(self, contacts: ContactSet, radii) -> ContactState:
        state = ContactState.zeros(contacts.n_contacts, contacts.dim)
        return ContactState(self.kn * contacts.overlap, state.tangential_force,
                            state.sliding, state.lost)

    def update(self, state, contacts, radii, approach, cap=None) -> ContactState:
        """Forces after the approach increment (the compiled kernel of both engines)."""
        dn, dt = split_approach(approach, contacts.normal)
        kind, params = self.kernel_parameters(contacts.dim)
        c = contacts.n_contacts
        fn, ft, sliding, lost = kernels.update_contacts(
            kind, params, np.ascontiguousarray(contacts.overlap, dtype=float), np.zeros(c),
            np.zeros(c, dtype=bool), np.zeros(c), dn, np.ascontiguousarray(dt),
            np.ascontiguousarray(state.tangential_force, dtype=float), np.empty(0))
        return ContactState(fn, ft, sliding, lost)

    def kernel_parameters(self, dim: int):
        """``(kind, params)`` of this law for :mod:`granmech.laws.kernels`."""
        return kernels.law_parameters(self, dim)

    def increment_tangent(self, state, contacts, radii, approach, cap=None):
        """Derivative of :meth:`update` w.r.t. the approach: constant K of Eq. 4."""
        from .base import contact_stiffness_matrices

        kn, kt = self.stiffness(state, contacts, radii)
        return contact_stiffness_matrices(kn, kt, contacts.normal)

    def stiffness(self, state, contacts, radii, consistent: bool = True):
        c = contacts.n_contacts
        return np.full(c, self.kn), np.full(c, self.ks)
