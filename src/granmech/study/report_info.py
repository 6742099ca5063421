"""The Table 1 quantities of a packing, as a plain dict (used by the CLI and reports)."""

from __future__ import annotations

import numpy as np

from ..contacts import ContactSet
from ..generation.confinement import find_rattlers
from ..mechanics.assembly import stress
from ..packing import Packing


def packing_info(packing: Packing, contacts: ContactSet, state=None) -> dict:
    """Particle count, contacts, coordination number, area/volume, void ratio, rattlers.

    Two counts of contacts, named alike in every output of granmech:

    * ``n_contact_pairs`` -- **contact pairs**: the number of touching pairs (each
      contact once);
    * ``n_contacts`` -- **contact ends**, Table 1's count: the sum over particles of
      their contact counts, ``2 x n_contact_pairs`` (the key keeps its old name for
      compatibility).

    The coordination number is ``n_contacts / n_particles``.  Rattlers -- particles with fewer than
    d+1 force-carrying contacts, recursively (2 in a state held by friction: one that
    carries tangential forces) -- are counted by the contact forces of ``state`` if
    given, else by positive overlap.  They stay in every statistic; the coordination
    number of the others is reported beside.
    """
    d = packing.dim
    frictional = False
    if state is not None:
        carrying = (state.normal_force > 0) & ~state.lost
        frictional = bool(np.any(state.tangential_force[carrying]))
    else:
        carrying = contacts.overlap > 0
    rattler = find_rattlers(contacts, carrying, d, minimum=2 if frictional else None)
    backbone = ~(rattler[contacts.i] | rattler[contacts.j]) & carrying
    n_back = int((~rattler).sum())
    mean_stress = None
    if state is not None and contacts.n_contacts:
        sig = stress(contacts.branch, state.forces(contacts.normal), packing.volume)
        mean_stress = float(np.trace(sig) / d)
    return {
        "n_particles": packing.n_particles,
        "dim": d,
        "periodic": packing.periodic,
        "n_contacts": 2 * contacts.n_contacts,
        "n_contact_pairs": contacts.n_contacts,
        "coordination_number": 2 * contacts.n_contacts / packing.n_particles,
        "mechanical_coordination_number": 2 * int(backbone.sum()) / n_back if n_back else 0.0,
        "area_or_volume": packing.volume,
        "void_ratio": packing.void_ratio,
        "rattlers": int(rattler.sum()),
        "mean_stress": mean_stress,
    }
