"""The contact-law seam: the state every law carries and the interface it exposes.

A law passes the three stages of YADE's contact functors: geometry (a
:class:`~granmech.contacts.ContactSet`), parameters from the two particles' radii, and
an incremental update that returns new forces and flags.  Each law owns its history:
the tangential force (Mindlin partial slip and Coulomb sliding are path dependent, so a
law is an *update*, not the gradient of an energy).

Sign convention: the contact force ``f = f_n n + f_t`` is the force exerted **on
particle j by particle i** (``n`` points from i to j), so a compressive contact has
``f_n > 0``.  The relative displacement ``d_delta`` handed to a law is the *approach*
of the two contact points, ``(du_i + dw_i x r_i) - (du_j + dw_j x r_j)`` -- Eq. 1 with
the sign chosen so that ``d f = K d_delta`` (Eq. 3) stiffens in compression.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from .. import plausibility as _plausibility
from ..contacts import ContactSet
from ..errors import GranmechError

#: Largest overlap, as a fraction of the smaller diameter, that a law accepts: the
#: one limit of every packing (declared, with its reasons, in
#: :mod:`granmech.plausibility`).  Beyond it the small-strain contact theories (Hertz,
#: Mindlin, linear springs between rigid particles) no longer describe the contact.
MAX_OVERLAP_FRACTION = _plausibility.MAX_OVERLAP_FRACTION


@dataclass(frozen=True)
class ContactState:
    """Forces and flags of a set of contacts (aligned with a ContactSet).

    Attributes
    ----------
    normal_force : ndarray, shape (C,)
        f_n (N in 3D, N/m in 2D), positive in compression.
    tangential_force : ndarray, shape (C, d)
        f_t, orthogonal to the contact normal (N or N/m).
    sliding : ndarray of bool, shape (C,)
        Coulomb limit reached in the last update.
    lost : ndarray of bool, shape (C,)
        Contact inactive (f_n <= 0 for a frictional law).
    moment : ndarray, shape (C, rot), optional
        Contact couples on j by i of the rotational springs (Eqs. 5-6; N m in 3D,
        N m/m in 2D, rot = 1 or 3); None where no springs act (all zero).  The
        laws leave them alone: the system (:mod:`granmech.mechanics.system`) updates
        them, as it does the contact list.
    """

    normal_force: np.ndarray
    tangential_force: np.ndarray
    sliding: np.ndarray
    lost: np.ndarray
    moment: np.ndarray | None = None

    @classmethod
    def zeros(cls, n_contacts: int, dim: int) -> "ContactState":
        return cls(np.zeros(n_contacts), np.zeros((n_contacts, dim)),
                   np.zeros(n_contacts, dtype=bool), np.zeros(n_contacts, dtype=bool))

    def forces(self, normal: np.ndarray) -> np.ndarray:
        """Total contact force vectors f (on j by i), shape (C, d)."""
        return self.normal_force[:, None] * normal + self.tangential_force

    def subset(self, mask) -> "ContactState":
        return ContactState(self.normal_force[mask], self.tangential_force[mask],
                            self.sliding[mask], self.lost[mask],
                            None if self.moment is None else self.moment[mask])

    def rotated_to(self, normal: np.ndarray) -> "ContactState":
        """Tangential forces carried onto the tangent planes of the new normals ``normal``.

        The tangential force is projected onto the new plane and rescaled to keep its
        magnitude (the usual rotation of the contact frame between increments).
        """
        ft = self.tangential_force
        mag = np.linalg.norm(ft, axis=1)
        proj = ft - np.sum(ft * normal, axis=1)[:, None] * normal
        pmag = np.linalg.norm(proj, axis=1)
        scale = np.divide(mag, pmag, out=np.zeros_like(mag), where=pmag > 0)
        return replace(self, tangential_force=proj * scale[:, None])


def effective_radius(r_i: np.ndarray, r_j: np.ndarray) -> np.ndarray:
    """The radius r of Eq. 27: 1/r = (1/r_1 + 1/r_2)/2 (harmonic mean), shape (C,)."""
    return 2.0 * r_i * r_j / (r_i + r_j)


def contact_stiffness_matrices(kn: np.ndarray, kt: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Tangent contact stiffness tensors of Eq. 4: K = k_n n n + k_t (I - n n).

    Parameters
    ----------
    kn, kt : ndarray, shape (C,)
        Normal and tangential tangent stiffnesses (N/m in 3D, Pa in 2D).
    normal : ndarray, shape (C, d)

    Returns
    -------
    ndarray, shape (C, d, d)
    """
    kn, kt = np.asarray(kn), np.asarray(kt)
    c, d = normal.shape
    k = np.empty((c, d, d), dtype=np.result_type(normal, kn, kt, 1.0))
    np.multiply(normal[:, :, None], normal[:, None, :], out=k)  # n n
    k *= (kn - kt)[:, None, None]
    k.reshape(c, d * d)[:, ::d + 1] += kt[:, None]  # + k_t I
    return k


class ContactLaw(Protocol):
    """What every contact law provides (see :mod:`granmech.laws`)."""

    name: str
    #: tan(phi_mu), or ``inf`` for a law without sliding
    friction_coefficient: float

    def normal_force(self, overlap: np.ndarray, r_eff: np.ndarray, dim: int) -> np.ndarray:
        """Frictionless force-overlap relation f_n(delta) (N, or N/m in 2D)."""

    def initial_state(self, contacts: ContactSet, radii: np.ndarray) -> ContactState:
        """State of contacts that are new: f_n from the overlap, no tangential force."""

    def update(self, state: ContactState, contacts: ContactSet, radii: np.ndarray,
               approach: np.ndarray, cap: np.ndarray | None = None) -> ContactState:
        """New state after the approach increment ``approach`` (C, d) from ``state``.

        ``cap`` (C,) replaces the sliding limit ``mu f_n`` by fixed values (ignored by
        laws that do not slide)."""

    def increment_tangent(self, state: ContactState, contacts: ContactSet, radii: np.ndarray,
                          approach: np.ndarray, cap: np.ndarray | None = None) -> np.ndarray:
        """d f / d approach of :meth:`update` at ``approach`` (C, d, d): symmetric
        positive semi-definite with a fixed ``cap``; without, possibly non-symmetric."""

    def stiffness(self, state: ContactState, contacts: ContactSet, radii: np.ndarray,
                  consistent: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Tangent k_n, k_t of each contact at ``state`` (Eq. 4; zero where lost).

        ``consistent=False`` gives the elastic k_t also on sliding contacts."""


def check_overlaps(contacts: ContactSet, radii: np.ndarray, law_name: str) -> None:
    """Raise GranmechError when an overlap is beyond :data:`MAX_OVERLAP_FRACTION` of the
    smaller diameter (the limit of :func:`granmech.plausibility.check_packing`, which
    every packing file passes as it is read; this is its check for packings in memory).

    Parameters
    ----------
    contacts : ContactSet
    radii : ndarray, shape (N,)
        Radii (m).
    law_name : str
        The law, for the message.
    """
    worst = _plausibility.worst_overlap(contacts, radii)
    if worst is not None:
        raise GranmechError(f"overlap too large for the {law_name} law: {_plausibility.overlap_text(*worst)}; "
                            "check the radii and their units")


def split_approach(approach: np.ndarray, normal: np.ndarray):
    """Normal part (C,) and tangential part (C, d) of approach increments."""
    dn = np.sum(approach * normal, axis=1)
    return dn, approach - dn[:, None] * normal
