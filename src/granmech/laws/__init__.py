"""Contact laws: one module per law, one registry to build them by name.

* ``bonded`` -- :class:`~granmech.laws.linear.LinearBonded` (k_n, k_s)
* ``hertz-mindlin`` -- :class:`~granmech.laws.hertz_mindlin.HertzMindlin`
  (G, nu, phi_mu)

Optional rotational springs (Eqs. 5-6) are :class:`RotationalSprings`, off by default
as in the paper.

What lives here: :mod:`~granmech.laws.base` (the :class:`ContactState` and the
interface of a law), :mod:`~granmech.laws.linear`, :mod:`~granmech.laws.hertz_mindlin`
(Appendix I) and :mod:`~granmech.laws.kernels` (the compiled per-contact updates both
engines call).

May import: :mod:`granmech.errors`, :mod:`granmech.runtime` and the core
(:mod:`granmech.packing`, :mod:`granmech.contacts`, ...) (layer 3 of
``tests/test_architecture.py``).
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
        G_n (N m/rad in 3D); must be 0 in 2D (:func:`check_torsion`).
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


#: Why a torsional spring is refused on a 2D packing (Eqs. 5-6): a disk rotates about the
#: out-of-plane axis z only, and z is normal to every contact normal n (in the plane), so
#: the torsional term G_n n_i n_j of Eq. 6 takes no part of a relative rotation
#: (n . dtheta = 0): the spring is never loaded.  One rule for every input that sets it.
TORSION_IN_2D = ("has no meaning on a 2D packing: disks rotate about the out-of-plane axis only, normal to every "
                 "contact normal, so the torsional spring G_n n n of Eq. 6 is never loaded; set it to 0 (the "
                 "rolling spring acts in 2D)")


def check_torsion(torsional: float, dim: int, name: str) -> None:
    """Refuse a torsional spring on a 2D packing (:data:`TORSION_IN_2D`).

    Parameters
    ----------
    torsional : float
        G_n (Eq. 6), N m/rad.
    dim : {2, 3}
        Dimension of the packing.
    name : str
        The input that set it (``--torsional``, ``rotational.torsional``), named first
        in the one-line error.

    Raises
    ------
    GranmechError
        ``torsional > 0`` and ``dim == 2``.
    """
    require(dim != 2 or not torsional > 0, f"{name} {TORSION_IN_2D}")


#: The parameters of each law: name -> (command-line flag, unit)
LAW_PARAMETERS = {
    "bonded": {"kn": ("--kn", "N/m; N/m per metre in 2D"), "ks": ("--ks", "N/m; N/m per metre in 2D")},
    "hertz-mindlin": {"shear_modulus": ("--shear-modulus", "Pa"), "poisson_ratio": ("--poisson-ratio", "-"),
                      "friction_angle": ("--friction-angle", "degrees"), "c2": ("c2", "-"),
                      "tangential": ("--tangential", "mindlin-deresiewicz or no-slip")},
}
#: Parameters a law may be built without
OPTIONAL_PARAMETERS = {"c2", "tangential"}
#: Parameters that are words, not numbers
WORD_PARAMETERS = {"tangential"}


def _number(law: str, key: str, value) -> float:
    flag, unit = LAW_PARAMETERS[law][key]
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise GranmechError(f"{law} law: {flag} must be a number ({unit}), got {value!r}") from None
    if not np.isfinite(number):
        raise GranmechError(f"{law} law: {flag} must be a finite number ({unit}), got {value!r}")
    return number


def make_law(name: str, **params) -> ContactLaw:
    """Build a contact law by name (``bonded`` or ``hertz-mindlin``).

    Parameters
    ----------
    name : str
    **params
        ``kn``, ``ks`` (N/m; N/m per metre in 2D) for ``bonded``; ``shear_modulus``
        (Pa), ``poisson_ratio`` (-), ``friction_angle`` (degrees) and optionally
        ``c2`` (-) for ``hertz-mindlin``.  ``None`` counts as not given.

    Raises
    ------
    GranmechError
        For an unknown law, or missing, unknown or invalid parameters (the message
        names them with their units).
    """
    if name not in LAWS:
        raise GranmechError(f"unknown contact law {name!r}; choose one of: {', '.join(LAWS)}")
    known = LAW_PARAMETERS[name]
    given = {k: v for k, v in params.items() if v is not None}
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise GranmechError(f"{name} law: unknown parameter(s) {', '.join(unknown)}; it takes "
                            + ", ".join(f"{k} ({u})" for k, (_, u) in known.items()))
    missing = [k for k in known if k not in given and k not in OPTIONAL_PARAMETERS]
    if missing:
        raise GranmechError(f"the {name} law needs " + ", ".join(f"{known[k][0]} ({known[k][1]})" for k in missing))
    return LAWS[name](**{k: (str(v) if k in WORD_PARAMETERS else _number(name, k, v)) for k, v in given.items()})


__all__ = ["ContactLaw", "ContactState", "HertzMindlin", "LinearBonded", "RotationalSprings", "TORSION_IN_2D",
           "check_torsion", "LAWS", "LAW_PARAMETERS", "make_law", "check_overlaps", "contact_stiffness_matrices", "effective_radius"]
