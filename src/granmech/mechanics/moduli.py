"""From a stiffness tensor to engineering moduli (shared by both methods).

The non-symmetric strain of Eq. 9 has ``d*d`` components: the symmetric strain and the
mean particle rotation in excess of the rigid rotation (Eq. 11).  The rotation is an
unknown closed by moment balance -- the skew part of the stress increment vanishes --
which is a static condensation of the macroscopic stiffness onto its symmetric block:

    D = K_ss - K_sw K_ww^+ K_ws     (Voigt, engineering shear strains).

Voigt order: 2D ``xx yy xy``; 3D ``xx yy zz yz zx xy``.  In 2D the moduli are the
plane moduli of a unit-thickness layer (Pa).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import GranmechError
from .assembly import macro_stiffness
from .kinematics import macro_basis


@dataclass(frozen=True)
class ModuliResult:
    """Stiffness of a packing: C_ijkl (Pa), Voigt matrix (Pa) and engineering moduli.

    Attributes
    ----------
    tensor : ndarray, shape (d, d, d, d)
        C_ijkl (Pa; 2D: per metre of thickness, the plane moduli of a unit layer).
    voigt : ndarray, shape (3, 3) or (6, 6)
        Voigt stiffness, orders ``xx yy xy`` / ``xx yy zz yz zx xy`` (engineering shears).
    moduli : dict
        :func:`engineering_moduli` by name (``E_xx``, ``G_xy``, ``nu_xy``...).
    method : str
        The hypothesis (``uniform-strain``, ``simulation``...).
    """

    tensor: np.ndarray
    voigt: np.ndarray
    moduli: dict
    method: str

    @property
    def dim(self) -> int:
        return self.tensor.shape[0]

    @property
    def E(self) -> np.ndarray:
        """Young's moduli along the axes, ``(E_xx, E_yy[, E_zz])`` (Pa)."""
        return np.array([self.moduli[f"E_{a * 2}"] for a in "xyz"[:self.dim]])

    @property
    def G(self) -> np.ndarray:
        """Shear moduli, ``(G_xy,)`` in 2D, ``(G_yz, G_zx, G_xy)`` in 3D (Pa), the Voigt order."""
        return np.array([self.moduli[f"G_{s}"] for s in (("xy",) if self.dim == 2 else ("yz", "zx", "xy"))])

    @property
    def nu(self) -> np.ndarray:
        """Poisson's ratios ``nu[a, b]``: the strain along b per strain along a under a
        uniaxial stress along a; NaN on the diagonal."""
        d, axes = self.dim, "xyz"
        return np.array([[np.nan if a == b else self.moduli[f"nu_{axes[a]}{axes[b]}"] for b in range(d)]
                         for a in range(d)])


def condense(matrix: np.ndarray, n_keep: int) -> np.ndarray:
    """Schur complement of ``matrix`` onto its first ``n_keep`` rows/columns.

    Uses a pseudo-inverse for the eliminated block, so modes with no stiffness (for
    instance the mean rotation when k_t = 0) are simply left free.
    """
    a = matrix[:n_keep, :n_keep]
    b = matrix[:n_keep, n_keep:]
    c = matrix[n_keep:, n_keep:]
    if c.size == 0:
        return a.copy()
    return a - b @ np.linalg.pinv(c, rcond=1e-10, hermitian=True) @ b.T


def voigt_stiffness(tensor: np.ndarray) -> np.ndarray:
    """Symmetrised Voigt stiffness (3x3 in 2D, 6x6 in 3D, Pa) of a C_ijkl tensor.

    The skew (rotation) components are condensed out by moment balance, then the
    matrix is symmetrised (it is symmetric to round-off when C has major symmetry).
    """
    d = tensor.shape[0]
    _, _, n_sym = macro_basis(d)
    full = macro_stiffness(tensor, 1.0)
    voigt = condense(full, n_sym)
    return 0.5 * (voigt + voigt.T)


def engineering_moduli(voigt: np.ndarray) -> dict[str, float]:
    """Young's moduli, shear moduli and Poisson ratios from a Voigt stiffness.

    ``E_a = 1/S_aa``, ``G_ab = 1/S_(ab)(ab)`` and ``nu_ab = -S_ba/S_aa`` (the strain in
    b per strain in a under uniaxial stress along a), with S the compliance.

    Raises
    ------
    GranmechError
        When the stiffness is singular (a packing that cannot carry load).
    """
    n = voigt.shape[0]
    d = 2 if n == 3 else 3
    try:
        eig = np.linalg.eigvalsh(0.5 * (voigt + voigt.T))  # (non-symmetric with geometric stiffness)
    except np.linalg.LinAlgError:  # pragma: no cover - NaN input
        raise GranmechError("stiffness matrix contains NaN") from None
    if not np.all(np.isfinite(voigt)) or eig.min() <= 1e-12 * max(abs(eig).max(), 1e-300):
        raise GranmechError("the packing's stiffness is singular: it cannot carry every load "
                            "(too few contacts, or a mechanism); moduli are undefined")
    s = np.linalg.inv(voigt)
    axes = "xyz"[:d]
    out: dict[str, float] = {}
    for a in range(d):
        out[f"E_{axes[a]*2}"] = float(1.0 / s[a, a])
    shear = ["xy"] if d == 2 else ["yz", "zx", "xy"]
    for k, name in enumerate(shear):
        out[f"G_{name}"] = float(1.0 / s[d + k, d + k])
    for a in range(d):
        for b in range(d):
            if a != b:
                out[f"nu_{axes[a]}{axes[b]}"] = float(-s[b, a] / s[a, a])
    return out


def isotropic_moduli(voigt: np.ndarray) -> dict[str, float]:
    """Voigt-average bulk and shear moduli of a Voigt stiffness (Pa)."""
    n = voigt.shape[0]
    if n == 3:
        bulk = (voigt[0, 0] + voigt[1, 1] + 2 * voigt[0, 1]) / 4.0
        shear = (voigt[0, 0] + voigt[1, 1] - 2 * voigt[0, 1] + 4 * voigt[2, 2]) / 8.0
    else:
        c = voigt
        bulk = (c[0, 0] + c[1, 1] + c[2, 2] + 2 * (c[0, 1] + c[1, 2] + c[0, 2])) / 9.0
        shear = (c[0, 0] + c[1, 1] + c[2, 2] - (c[0, 1] + c[1, 2] + c[0, 2])
                 + 3 * (c[3, 3] + c[4, 4] + c[5, 5])) / 15.0
    return {"bulk": float(bulk), "shear": float(shear)}
