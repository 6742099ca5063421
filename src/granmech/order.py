"""Crystalline order of a packing from its contact network.

Three measures, all over the *contact bonds* (the pairs of a
:class:`~granmech.contacts.ContactSet`, whose unit normals are the bond directions,
periodic images included) -- not over Voronoi neighbours, which in a jammed packing
add near but non-touching pairs and whose construction in a periodic cell is a
geometry problem of its own:

* :func:`psi6_global` -- 2D bond-orientational order |<psi_6>| (Nelson & Halperin
  1979; Bernard & Krauth 2011): 1 for a single triangular crystal, ~``1/sqrt(k)`` for
  ``k`` crystal grains of random orientation, ~``1/sqrt(C)`` for ``C`` random bonds.
* :func:`q6_global` -- 3D Steinhardt, Nelson & Ronchetti (1983) global Q6 of the
  bonds: 0.5745 for FCC, 0.4847 for HCP, 0.5106 for BCC, ~``1/sqrt(C)`` for random bonds.
* :func:`max_normal_bin_fraction` -- 2D: the largest fraction of the contact normals
  in one angular bin of the angle modulo 60 deg (a triangular crystal's six bond
  directions fall in one bin).

:func:`packing_order` collects those of a packing's dimension in one dict.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import sph_harm_y

from .contacts import ContactSet
from .errors import require


def bond_angles(normals: np.ndarray) -> np.ndarray:
    """Angles of 2D bond directions.

    Parameters
    ----------
    normals : ndarray, shape (C, 2)
        Bond (contact normal) directions; need not be unit vectors.

    Returns
    -------
    ndarray, shape (C,)
        ``atan2(n_y, n_x)`` (rad), in (-pi, pi].
    """
    normals = np.asarray(normals, dtype=float)
    require(normals.ndim == 2 and normals.shape[1] == 2, f"2D normals must have shape (C, 2), got {normals.shape}")
    return np.arctan2(normals[:, 1], normals[:, 0])


def local_psi6(contacts: ContactSet) -> np.ndarray:
    """Per-particle bond-orientational order of a 2D contact network.

    ``psi_6,j = (1/n_j) sum_k exp(6 i theta_jk)`` over the ``n_j`` contact neighbours
    ``k`` of particle ``j``, ``theta_jk`` the angle of the bond (its contact normal).
    A bond and its reverse have the same ``exp(6 i theta)``, so each contact counts
    once for each of its two particles.

    Parameters
    ----------
    contacts : ContactSet
        Of a 2D packing.

    Returns
    -------
    ndarray of complex, shape (N,)
        ``psi_6,j``; 0 for a particle without contacts.
    """
    require(contacts.dim == 2, f"psi_6 is a 2D measure; the contacts are {contacts.dim}D")
    n = contacts.n_particles
    bond = np.exp(6j * bond_angles(contacts.normal))
    total = np.zeros(n, dtype=complex)
    np.add.at(total, contacts.i, bond)
    np.add.at(total, contacts.j, bond)
    counts = np.bincount(contacts.i, minlength=n) + np.bincount(contacts.j, minlength=n)
    return np.divide(total, counts, out=np.zeros(n, dtype=complex), where=counts > 0)


def _check_positions(positions, contacts: ContactSet, dim: int) -> None:
    """The positions must be those of the contacts' particles, in ``dim`` dimensions."""
    shape = np.shape(positions)
    require(shape == (contacts.n_particles, dim),
            f"positions must have shape ({contacts.n_particles}, {dim}) to match the {dim}D contacts, got {shape}")


def psi6_global(positions: np.ndarray, contacts: ContactSet) -> float:
    """Global bond-orientational order ``|(1/N') sum_j psi_6,j|`` of a 2D packing.

    The average is over the ``N'`` particles with at least one contact (rattlers
    without contacts have no bonds), of :func:`local_psi6` over contact neighbours.
    1 for one triangular crystal; ``~1/sqrt(k)`` for ``k`` grains of random
    orientation; for ``C`` bonds of random direction ``E|psi_6|^2 ~ 1/C``
    (``|psi_6|`` is Rayleigh distributed with that mean square).

    Parameters
    ----------
    positions : ndarray, shape (N, 2)
        Particle centres (m); they fix the particle count and dimension, which must be
        those of ``contacts`` (the bond directions are the contact normals, which
        carry the periodic images).
    contacts : ContactSet
        The contact network; ``contacts.normal`` (C, 2) gives the bond directions.

    Returns
    -------
    float
        In [0, 1]; NaN if there is no contact.
    """
    _check_positions(positions, contacts, 2)
    psi = local_psi6(contacts)
    bonded = np.bincount(np.concatenate([contacts.i, contacts.j]), minlength=contacts.n_particles) > 0
    if not bonded.any():
        return math.nan
    return float(abs(psi[bonded].mean()))


def q6_global(positions: np.ndarray, contacts: ContactSet) -> float:
    """Steinhardt global bond order Q6 of a 3D packing, over its contact bonds.

    ``Q6 = sqrt(4 pi / 13 sum_{m=-6..6} |<Y_6m(n_c)>|^2)`` with the average over the
    ``C`` contact normals ``n_c`` (Steinhardt, Nelson & Ronchetti 1983, Eq. 3 with the
    bonds of the contact network).  Even ``l``: a bond and its reverse count alike.
    0.5745 for FCC, 0.4847 for HCP; for ``C`` random bonds ``E[Q6^2] = 1/C``.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Particle centres (m); only checked against the contacts (see
        :func:`psi6_global`).
    contacts : ContactSet
        The contact network; ``contacts.normal`` (C, 3) gives the bond directions.

    Returns
    -------
    float
        In [0, 1]; NaN if there is no contact.
    """
    _check_positions(positions, contacts, 3)
    n = np.asarray(contacts.normal, dtype=float)
    if len(n) == 0:
        return math.nan
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    polar = np.arccos(np.clip(n[:, 2], -1.0, 1.0))
    azimuth = np.arctan2(n[:, 1], n[:, 0])
    m = np.arange(-6, 7)[:, None]
    mean_y = sph_harm_y(6, m, polar[None, :], azimuth[None, :]).mean(axis=1)  # (13,)
    return float(math.sqrt(4.0 * math.pi / 13.0 * float(np.sum(np.abs(mean_y) ** 2))))


def max_normal_bin_fraction(normals: np.ndarray, width_deg: float = 5.0, period_deg: float = 60.0) -> float:
    """Largest fraction of 2D contact normals in one angular bin, angles modulo a period.

    The angle of each normal is taken modulo ``period_deg`` (60 deg: the six bond
    directions of a triangular crystal coincide) and the bin of ``width_deg`` is
    placed where it holds the most normals (a sliding window on the circle of
    angles), so a crystal whose bond angle sits on a fixed bin edge is not split in
    two: the result is at least the largest count of any fixed binning.
    Uniformly spread normals give about ``width_deg / period_deg`` (1/12 by default).

    Parameters
    ----------
    normals : ndarray, shape (C, 2)
        Contact normals (any length; sign does not matter for a period dividing 180).
    width_deg : float
        Bin width (deg), in (0, period_deg].
    period_deg : float
        Period of the angle (deg).

    Returns
    -------
    float
        In [0, 1]; NaN if there is no normal.
    """
    require(0 < width_deg <= period_deg, f"bin width must be in (0, period], got {width_deg} for {period_deg}")
    angles = np.sort(np.mod(np.degrees(bond_angles(normals)), period_deg))
    c = len(angles)
    if c == 0:
        return math.nan
    # the window [a_k, a_k + width] (closed, wrapping) for each start a_k
    wrapped = np.concatenate([angles, angles + period_deg])
    ends = np.searchsorted(wrapped, angles + width_deg * (1 + 1e-12), side="right")
    return float(min((ends - np.arange(c)).max(), c) / c)


def packing_order(packing, contacts: ContactSet) -> dict:
    """Order measures of a packing's contact network, for reports and tests.

    Parameters
    ----------
    packing : Packing
    contacts : ContactSet
        Of ``packing`` (e.g. :func:`granmech.contacts.detect_contacts`, or only the
        force-carrying contacts, ``contacts.subset(...)``).

    Returns
    -------
    dict
        ``n_bonds``; in 2D ``psi6`` (:func:`psi6_global`) and ``max_normal_bin_fraction``
        (5 deg bins, modulo 60 deg); in 3D ``q6`` (:func:`q6_global`).  The random-bond
        scale ``1/sqrt(n_bonds)`` is ``random_bond_scale``.
    """
    out = {"n_bonds": int(contacts.n_contacts),
           "random_bond_scale": 1.0 / math.sqrt(contacts.n_contacts) if contacts.n_contacts else math.nan}
    if packing.dim == 2:
        out["psi6"] = psi6_global(packing.positions, contacts)
        out["max_normal_bin_fraction"] = max_normal_bin_fraction(contacts.normal)
    else:
        out["q6"] = q6_global(packing.positions, contacts)
    return out


#: |psi6| above which a disk packing is flagged partly crystalline: half a single
#: triangular crystal's 1 (random packings of the preset A: 0.07-0.33 over seeds 0-5)
PSI6_CRYSTALLINE = 0.5
#: Q6 above which a sphere packing is flagged partly crystalline: half of FCC's 0.575
#: (random packings of the preset C: well below; C seed 3 of an audit: 0.409)
Q6_CRYSTALLINE = 0.5 * 0.575


def crystalline_flag(order: dict) -> str | None:
    """A one-line flag if :func:`packing_order`'s measures say the packing is partly
    crystalline (:data:`PSI6_CRYSTALLINE`, :data:`Q6_CRYSTALLINE`), else None."""
    if "psi6" in order and order["psi6"] >= PSI6_CRYSTALLINE:
        return f"partly crystalline: |psi6| {order['psi6']:.3f} >= {PSI6_CRYSTALLINE:g} (one crystal: 1)"
    if "q6" in order and order["q6"] >= Q6_CRYSTALLINE:
        return f"partly crystalline: Q6 {order['q6']:.3f} >= {Q6_CRYSTALLINE:.3g} (FCC 0.575)"
    return None

