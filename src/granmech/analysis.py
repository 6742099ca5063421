"""Analyses of the paper's Figs. 3-10 as pure functions of arrays.

* :func:`linear_fit` / :func:`zeta` -- the least-squares linear displacement field of
  Eq. 17 and the displacement variation coefficient of Eqs. 18-19.
* :func:`stress_deviation` -- Lambda of Eq. 22 from the particle stresses of Eq. 20
  (:func:`granmech.mechanics.assembly.particle_stress`).
* :func:`contact_force_ratio` -- rho of Eq. 23 with the sign convention of Fig. 8.
* :func:`fabric_tensor`, :func:`polar_histogram` -- contact-normal distributions
  (Fig. 3b).
* :func:`rising_branch` -- a stress-strain curve up to its peak, on a non-decreasing
  stress ratio (what curves are compared on at equal stress ratios).
"""

from __future__ import annotations

import numpy as np

from .errors import require


def rising_branch(stress_ratio, *columns):
    """A curve up to its largest stress ratio, with the running maximum of the ratio.

    Parameters
    ----------
    stress_ratio : array_like, shape (M,)
    *columns : array_like, shape (M,)
        Other columns of the same curve (strains, fractions).

    Returns
    -------
    tuple of ndarray, each shape (k,)
        ``np.maximum.accumulate`` of the ratio up to its first peak (non-decreasing,
        an abscissa for ``np.interp``), then each column up to the same row.
    """
    r = np.asarray(stress_ratio, dtype=float)
    k = int(np.argmax(r)) + 1
    return (np.maximum.accumulate(r[:k]),) + tuple(np.asarray(c, dtype=float)[:k] for c in columns)


def linear_fit(positions: np.ndarray, displacement: np.ndarray):
    """Least-squares linear field ``du_i = a_i + b_i X + c_i Y [+ d_i Z]`` (Eq. 17).

    Parameters
    ----------
    positions : ndarray, shape (N, d)
        Particle centroids X (m).
    displacement : ndarray, shape (N, d)
        Incremental displacements (m).

    Returns
    -------
    coefficients : ndarray, shape (d + 1, d)
        Row 0 is a (m), rows 1.. the gradient columns (b, c, [d]) (-).
    fitted : ndarray, shape (N, d)
        The fitted field at the particles.
    """
    positions = np.asarray(positions, dtype=float)
    displacement = np.asarray(displacement, dtype=float)
    require(positions.shape == displacement.shape, "positions and displacements must have the same shape")
    require(positions.shape[0] > positions.shape[1], "need more particles than dimensions + 1 for the fit")
    design = np.concatenate([np.ones((len(positions), 1)), positions], axis=1)
    coef, *_ = np.linalg.lstsq(design, displacement, rcond=None)
    return coef, design @ coef


def zeta(positions: np.ndarray, displacement: np.ndarray) -> np.ndarray:
    """Displacement variation coefficient of every particle (Eqs. 18-19), in percent.

    ``zeta_n = 100 (|du_n| - |du_fit(X_n)|) / dU`` where ``dU`` is the standard
    deviation of ``|du_n|`` over the particles (Eq. 19).  Zero for an exactly linear
    field.

    Returns
    -------
    ndarray, shape (N,)
    """
    _, fitted = linear_fit(positions, displacement)
    mag = np.linalg.norm(displacement, axis=1)
    spread = np.sqrt(np.mean((mag - mag.mean()) ** 2))  # Eq. 19
    diff = mag - np.linalg.norm(fitted, axis=1)
    if spread == 0:
        return np.zeros_like(mag)
    return 100.0 * diff / spread


def stress_deviation(particle_stress: np.ndarray, mean_stress: np.ndarray) -> np.ndarray:
    """Lambda_ij of Eq. 22: (sigma^n_ij - sigma_ij) / sigma_mm, shape (N, d, d)."""
    trace = float(np.trace(mean_stress))
    require(trace != 0, "the mean stress has zero trace; Lambda (Eq. 22) is undefined")
    return (np.asarray(particle_stress) - np.asarray(mean_stress)[None]) / trace


def contact_force_ratio(normal: np.ndarray, normal_force: np.ndarray, tangential_force: np.ndarray,
                        friction_coefficient: float | None = None) -> np.ndarray:
    """rho of Eq. 23 for every contact.

    ``rho = f_s / (f_n tan phi)`` for frictional contacts, ``f_s / f_n`` for bonded ones
    (``friction_coefficient=None``).  In 2D f_s is signed as in Fig. 8: for a particle,
    the local axes are its outward normal at the contact and ``s = e_z x n`` (right-hand
    rule), and the shear force it receives along +s is positive.  With granmech's
    convention (``normal`` from i to j, ``f`` the force on j) that is
    ``f_s = -f_t . (e_z x n)`` -- the same value seen from either particle.  Under
    compression along Y a contact whose normal lies in the first quadrant then has a
    negative shear force, as the paper states.  In 3D ``f_s = |f_t|`` (no sign).  Lost
    contacts (f_n <= 0) give NaN.

    Returns
    -------
    ndarray, shape (C,)
    """
    normal = np.asarray(normal, dtype=float)
    fn = np.asarray(normal_force, dtype=float)
    ft = np.asarray(tangential_force, dtype=float)
    if normal.shape[1] == 2:
        s = np.stack([-normal[:, 1], normal[:, 0]], axis=1)
        fs = -np.sum(ft * s, axis=1)
    else:
        fs = np.linalg.norm(ft, axis=1)
    denom = fn * (friction_coefficient if friction_coefficient is not None else 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(fn > 0, fs / denom, np.nan)


#: Mobilisation at or above which a contact counts as on the Coulomb cone in the
#: explicit DEM codes' statistics (YADE's triaxial curves: ``|f_t| >= 0.999 f_n tan phi``)
AT_CONE = 0.999

#: Bins of the mobilisation histogram on [0, 1] (the last one holds 1)
MOBILISATION_BINS = 10


def mobilisation(normal_force: np.ndarray, tangential_force: np.ndarray, friction_coefficient: float) -> np.ndarray:
    """``|f_t| / (mu f_n)`` of every contact (docs/conventions.md, "Contact states").

    1 on the Coulomb cone, 0 without tangential force; ``|rho|`` of Eq. 23 (rho keeps
    the sign of Fig. 8 in 2D).  Contacts without a normal force give NaN.

    Returns
    -------
    ndarray, shape (C,)
    """
    fn = np.asarray(normal_force, dtype=float)
    fs = np.linalg.norm(np.asarray(tangential_force, dtype=float).reshape(len(fn), -1), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(fn > 0, fs / (fn * friction_coefficient), np.nan)


def contact_states(normal_force: np.ndarray, tangential_force: np.ndarray, sliding: np.ndarray,
                   friction_coefficient: float) -> dict:
    """The contact states of one state: of its contacts with a normal force, the
    fraction that slid in the increment that made it (``sliding``: the law's flag),
    their number ``n``,
    the fraction on the cone (:data:`AT_CONE`, the DEM codes' count) and the
    mobilisation histogram (:data:`MOBILISATION_BINS` bins on [0, 1], fractions)."""
    m = mobilisation(normal_force, tangential_force, friction_coefficient)
    on = np.isfinite(m)
    n = int(on.sum())
    if n == 0:
        return {"n": 0, "sliding": 0.0, "at_cone": 0.0, "mobilisation": [0.0] * MOBILISATION_BINS}
    counts, _ = np.histogram(np.minimum(m[on], 1.0), bins=MOBILISATION_BINS, range=(0.0, 1.0))
    return {"n": n, "sliding": float(np.asarray(sliding, dtype=bool)[on].sum()) / n,
            "at_cone": float((m[on] >= AT_CONE).sum()) / n,
            "mobilisation": (counts / n).tolist()}


def fabric_tensor(normals: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Fabric tensor ``<n (x) n>`` of contact normals (optionally weighted), (d, d)."""
    normals = np.asarray(normals, dtype=float)
    require(len(normals) > 0, "no contact normals")
    w = np.ones(len(normals)) if weights is None else np.asarray(weights, dtype=float)
    return np.einsum("c,ci,cj->ij", w, normals, normals) / w.sum()


def polar_histogram(normals: np.ndarray, bins: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """Distribution of 2D contact-normal directions over [0, 2 pi) (Fig. 3b).

    Contact normals are axial: each contact counts at theta and theta + pi, so the
    histogram is centrally symmetric.

    Returns
    -------
    edges : ndarray, shape (bins + 1,)
        Bin edges (rad).
    fraction : ndarray, shape (bins,)
        Fraction of contact directions per bin (sums to 1).
    """
    normals = np.asarray(normals, dtype=float)
    require(normals.shape[1] == 2, "polar histograms are for 2D normals")
    theta = np.arctan2(normals[:, 1], normals[:, 0])
    both = np.mod(np.concatenate([theta, theta + np.pi]), 2 * np.pi)
    counts, edges = np.histogram(both, bins=bins, range=(0.0, 2 * np.pi))
    return edges, counts / counts.sum()


def force_carrying(i: np.ndarray, j: np.ndarray, lost: np.ndarray, n_particles: int) -> np.ndarray:
    """Particles with at least one force-carrying contact.

    The others (rattlers) carry no stress -- their particle stress is zero, so Lambda
    (Eq. 22) is -sigma/sigma_mm there -- and their motion is not determined by the
    packing; the particle statistics (zeta, rotations, Lambda) leave them out.

    Parameters
    ----------
    i, j : ndarray of int, shape (C,)
        The particles of each contact.
    lost : ndarray of bool, shape (C,)
        Contacts that carry no force.
    n_particles : int

    Returns
    -------
    ndarray of bool, shape (n_particles,)
    """
    out = np.zeros(n_particles, dtype=bool)
    active = ~np.asarray(lost, dtype=bool)
    out[np.asarray(i)[active]] = True
    out[np.asarray(j)[active]] = True
    return out
