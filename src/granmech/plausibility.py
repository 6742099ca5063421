"""Is a packing physically possible?  One check for every packing granmech reads.

:func:`check_packing` refuses, in one line naming the source, the worst pair and the
value beside its limit:

* non-finite positions, radii or cell, and radii that are not positive;
* two particles whose centres are closer than :data:`MIN_CENTRE_DISTANCE_FRACTION` of
  the smaller radius (a particle written twice);
* an overlap beyond :data:`MAX_OVERLAP_FRACTION` of the smaller diameter (radii in the
  wrong units, or scaled);
* a periodic cell too small for its particles (one would touch its own image);
* a negative void ratio of a periodic cell (the particles fill more than the cell).

:func:`granmech.io.read_packing` applies it to every file it reads, so every command
that reads a packing (``info``, ``moduli``, ``run`` with ``packing.file``, ``sweep``, the
study's YADE packing) refuses the same file with the same message.  The contact laws'
own check (:func:`granmech.laws.check_overlaps`, for packings built in memory) and the
generator's result use the same limit.

This module may import :mod:`granmech.packing`, :mod:`granmech.contacts` and
:mod:`granmech.errors` only.
"""

from __future__ import annotations

import numpy as np

from .contacts import ContactSet, detect_contacts
from .errors import CellTooSmallError, GranmechError
from .packing import Packing

#: Largest overlap R_i + R_j - |l| of two particles, as a fraction of the smaller of
#: their two diameters, that a packing may have.  Beyond it the particles are not
#: grains in contact but radii in the wrong units (radii x 1.5 of a touching packing
#: overlap by 1/3 of the diameter), and the small-overlap premise of every contact law
#: (Hertz needs delta << R; the bonded law's branch vectors are the radii sums) is lost.
#:
#: Chosen against what :mod:`granmech.generation.compaction` makes: its plausible mean overlap
#: (:data:`granmech.generation.feasibility.OVERLAP_SCALE_RANGE`) ends at 0.1 of the diameter, and
#: the largest overlap of a generated packing is 2.6-3.3 times the mean (measured, at
#: that end: 80 spheres, bonded, one size or two sizes 1:2, P d/k_n = 0.09-0.099:
#: largest 0.126 and 0.134 of the smaller diameter; 80 disks, P/k_n = 0.099, two sizes
#: 1:2 or a 30 % spread: 0.199 and 0.201 -- these two refused for their negative void
#: ratio, -0.008 and -0.004, which the generator then says).  The paper's presets lie
#: 8.6x inside (A and B bonded: 0.028 and 0.029 of the smaller diameter; C 7e-5); the
#: paper-Z study's A and B bonded at 7x the pressure (docs/conventions.md) 1.6x inside
#: (0.12-0.16, void ratio 0.04, seeds 0-1).  The
#: laws' own check had 5 % of the smaller *radius* (2.5 % of its diameter), which
#: refused the paper's own packing A, bonded (5.6 %).
MAX_OVERLAP_FRACTION = 0.25

#: Centres closer than this fraction of the smaller radius are one particle written
#: twice (or the same place twice), said so rather than as an overlap.  Any pair this
#: close overlaps by more than 0.75 of the smaller diameter, far beyond
#: :data:`MAX_OVERLAP_FRACTION`, so it never refuses a packing the overlap limit keeps.
MIN_CENTRE_DISTANCE_FRACTION = 0.5


def overlap_fractions(contacts: ContactSet, radii: np.ndarray) -> np.ndarray:
    """Overlap of each contact as a fraction of the smaller diameter, shape (C,).

    Parameters
    ----------
    contacts : ContactSet
    radii : ndarray, shape (N,)
        Radii (m).

    Returns
    -------
    ndarray, shape (C,)
        ``(R_i + R_j - |l|) / (2 min(R_i, R_j))``, dimensionless; negative for a gap.
    """
    return contacts.overlap / (2.0 * np.minimum(radii[contacts.i], radii[contacts.j]))


def worst_overlap(contacts: ContactSet, radii: np.ndarray) -> tuple[int, int, float] | None:
    """The pair (i, j) with the largest :func:`overlap_fractions` and that fraction, if it
    is beyond :data:`MAX_OVERLAP_FRACTION`; None otherwise (or without contacts)."""
    if contacts.n_contacts == 0:
        return None
    fraction = overlap_fractions(contacts, radii)
    k = int(np.argmax(fraction))
    if not fraction[k] > MAX_OVERLAP_FRACTION:
        return None
    return int(contacts.i[k]), int(contacts.j[k]), float(fraction[k])


def overlap_text(i: int, j: int, fraction: float) -> str:
    """``"particles 14 and 49 overlap by 33.3 % of the smaller diameter (limit 25 %)"``."""
    return (f"particles {i} and {j} overlap by {100 * fraction:.3g} % of the smaller diameter "
            f"(limit {100 * MAX_OVERLAP_FRACTION:g} %)")


def check_packing(packing: Packing, source: str = "the packing", fix: str | None = None) -> None:
    """Refuse a packing that cannot be real, in one line that starts with ``source``.

    Parameters
    ----------
    packing : Packing
        Positions, radii and cell in metres.
    source : str
        What the message calls the packing: a file name, or "the generated packing".
    fix : str, optional
        What to do about an overlap or a void ratio beyond its limit; default: check
        the radii, their units and the cell size (the fix for a file).

    Raises
    ------
    GranmechError
        See the module docstring for the checks, in the order they are made.
    """
    for name, values in (("positions", packing.positions), ("radii", packing.radii), ("cell", packing.cell),
                         ("origin", packing.origin)):
        bad = ~np.isfinite(np.asarray(values, dtype=float))
        if bad.any():
            at = f" (particle {int(np.argwhere(bad)[0][0])})" if name in ("positions", "radii") else ""
            raise GranmechError(f"{source}: the {name} contain NaN or infinite values{at}")
    radii = packing.radii
    if np.any(radii <= 0):
        k = int(np.argmin(radii))
        raise GranmechError(f"{source}: particle {k} has radius {radii[k]:g} m; every radius must be positive")
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            contacts = detect_contacts(packing, tolerance=0.0)
    except GranmechError as exc:
        if not isinstance(exc, CellTooSmallError):
            raise
        diameter = 2.0 * float(radii.max())
        raise GranmechError(
            f"{source}: the periodic cell is too small for its particles: its face height "
            f"{exc.face_height:.4g} m is not more than twice the largest diameter {diameter:.4g} m, so a "
            "particle would touch its own periodic image; check the cell size and radii") from None
    except (ValueError, OverflowError, FloatingPointError):  # the k-d tree overflows
        with np.errstate(over="ignore"):
            span = float(np.ptp(packing.positions, axis=0).max())
            times = span / float(radii.min())
        raise GranmechError(f"{source}: the particles span {span:.3g} m, {times:.3g} times the smallest radius: "
                            "too far apart to find their contacts; check the units") from None
    if contacts.n_contacts:
        rmin = np.minimum(radii[contacts.i], radii[contacts.j])
        closeness = contacts.length / rmin
        k = int(np.argmin(closeness))
        if closeness[k] < MIN_CENTRE_DISTANCE_FRACTION:
            raise GranmechError(
                f"{source}: particles {int(contacts.i[k])} and {int(contacts.j[k])} have centres "
                f"{contacts.length[k]:.3g} m apart, {closeness[k]:.3g} of the smaller radius (at least "
                f"{MIN_CENTRE_DISTANCE_FRACTION:g} is a distinct particle): a particle written twice?")
    worst = worst_overlap(contacts, radii)
    if worst is not None:
        raise GranmechError(f"{source}: overlap too large: {overlap_text(*worst)}; "
                            f"{fix or 'check the radii and their units'}")
    if packing.periodic:  # (a box's walls may pass through the particles beside them)
        e = packing.void_ratio
        if not e >= 0.0:
            raise GranmechError(f"{source}: the void ratio is {e:.4g}, below 0: the particles' volumes add up to "
                                f"{packing.solid_volume:.4g} {'m^2' if packing.dim == 2 else 'm^3'}, more than "
                                f"the cell's {packing.volume:.4g}; {fix or 'check the radii and the cell size'}")


__all__ = ["MAX_OVERLAP_FRACTION", "MIN_CENTRE_DISTANCE_FRACTION", "check_packing", "overlap_fractions",
           "overlap_text", "worst_overlap"]
