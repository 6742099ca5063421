"""Contact laws: one module per law, one registry to build them by name.

* ``bonded`` -- :class:`~granmech.laws.linear.LinearBonded` (k_n, k_s)
* ``hertz-mindlin`` -- :class:`~granmech.laws.hertz_mindlin.HertzMindlin`
  (G, nu, phi_mu)

Optional rotational springs (Eqs. 5-6) are :class:`RotationalSprings`, off by default
as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import GranmechError, require
from .base import (ContactLaw, ContactState, check_overlaps, contact_stiffness_matrices,
                   effective_radius)
from .hertz_mindlin import HertzMindlin
from .linear import LinearBonded

LAWS = {"bonded": LinearBonded, "hertz-mindlin": HertzMindlin}


@dataclass(frozen=True)
class RotationalSprings:
    """Contact couples against relative rotation (Eqs. 5-6): G = G_n n n + G_r (I - n n).

    Parameters
    ----------
    torsional : float
        G_n (N m/rad in 3D); unused in 2D, where only rolling exists.
    rolling : float
        G_r (N m/rad in 3D; N m/rad per metre in 2D).
    """

    torsional: float = 0.0
    rolling: float = 0.0

    def __post_init__(self):
        require(self.torsional >= 0 and self.rolling >= 0,
                "rotational spring stiffnesses must be non-negative")

    @property
    def active(self) -> bool:
        return self.torsional > 0 or self.rolling > 0

    def matrices(self, normal: np.ndarray) -> np.ndarray:
        """G_ij per contact: shape (C, 1, 1) in 2D, (C, 3, 3) in 3D."""
        c, d = normal.shape
        if d == 2:
            return np.full((c, 1, 1), self.rolling)
        return contact_stiffness_matrices(np.full(c, self.torsional), np.full(c, self.rolling), normal)


def make_law(name: str, **params) -> ContactLaw:
    """Build a contact law by name (``bonded`` or ``hertz-mindlin``).

    Raises
    ------
    GranmechError
        For an unknown law or missing/invalid parameters.
    """
    if name not in LAWS:
        raise GranmechError(f"unknown contact law {name!r}; choose one of: {', '.join(LAWS)}")
    cls = LAWS[name]
    try:
        return cls(**{k: float(v) for k, v in params.items() if v is not None})
    except TypeError as exc:
        raise GranmechError(f"{name} law: missing or unknown parameter ({exc})") from None


__all__ = ["ContactLaw", "ContactState", "HertzMindlin", "LinearBonded", "RotationalSprings",
           "LAWS", "make_law", "check_overlaps", "contact_stiffness_matrices", "effective_radius"]
