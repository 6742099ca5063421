"""Stiffness estimates between the bounds: one registry over the kinematic hypotheses.

Each hypothesis is a choice of which particle fluctuations are free, on the same
assembled tangent (:mod:`granmech.mechanics.assembly`), or its dual:

========================  ==============================================  ==============
name                      fluctuations                                    module
========================  ==============================================  ==============
``uniform-strain``        none (Eq. 8)                                    uniform_strain
``particle``              each particle alone, neighbours affine; Ritz    local_fluctuations
``pair``                  each contacting pair alone, rest affine; Ritz   local_fluctuations
``simulation``            all (Schur complement)                          simulation
``static``                dual: forces from sigma through the fabric      static_hypothesis
========================  ==============================================  ==============

For a symmetric positive semi-definite tangent, in the energy sense
``C_sim <= C_particle, C_pair <= C_us`` and ``C_static <= C_us``; ``C_static <= C_sim``
only where the static forces are statically admissible (``docs/hypotheses.md``).

Every entry of :data:`METHODS` is called as
``METHODS[name](packing, contacts, state, law, rotational=None)`` and returns a
:class:`~granmech.mechanics.moduli.ModuliResult`; :func:`estimate_moduli` adds
the simulation's options.

``uniform-strain``, ``particle``, ``pair`` and ``simulation`` are also the kinematics of
incremental loading paths (:class:`~granmech.engines.newton.IncrementSolver`, a run's
``[solver] methods``): ``particle`` and ``pair`` as uniform strain plus their fields of
each increment's start tangent
(:func:`~granmech.mechanics.local_fluctuations.loading_fields`).
"""

from __future__ import annotations

import numpy as np

from ..contacts import ContactSet
from ..errors import GranmechError
from ..laws.base import ContactState
from ..packing import Packing
from ..runtime.threads import one_blas_thread
from ..mechanics.local_fluctuations import pair_moduli, particle_moduli
from .simulation import simulation_moduli
from .static import static_moduli
from ..mechanics.moduli import ModuliResult
from .uniform_strain import uniform_strain_moduli


def _uniform_strain(packing: Packing, contacts: ContactSet, state: ContactState, law,
                    rotational=None) -> ModuliResult:
    """Eq. 8; rotational springs do not act (every particle rotates alike, Eq. 2)."""
    return uniform_strain_moduli(packing, contacts, state, law)


def _simulation(packing: Packing, contacts: ContactSet, state: ContactState, law,
                rotational=None) -> ModuliResult:
    """Every fluctuation relaxed (the Schur complement onto the strain)."""
    return simulation_moduli(packing, contacts, state, law, rotational=rotational)


#: name -> ``fn(packing, contacts, state, law, rotational=None) -> ModuliResult``
METHODS = {
    "uniform-strain": _uniform_strain,
    "static": static_moduli,
    "particle": particle_moduli,
    "pair": pair_moduli,
    "simulation": _simulation,
}

#: Names that stand for several methods (``both`` as the command line has always had it)
GROUPS = {"both": ("uniform-strain", "simulation"), "all": tuple(METHODS)}

#: The methods that the rotational springs act in
SPRING_METHODS = frozenset({"particle", "pair", "simulation"})


def method_names(text: str) -> tuple[str, ...]:
    """The methods named by ``text``: one name, ``both``, ``all`` or a comma-separated list.

    Returns
    -------
    tuple of str
        Distinct names of :data:`METHODS`, in the order given (groups expanded).

    Raises
    ------
    GranmechError
        For an unknown or empty name (the message lists the choices).
    """
    names: list[str] = []
    for part in str(text).split(","):
        part = part.strip()
        if part in GROUPS:
            expanded = GROUPS[part]
        elif part in METHODS:
            expanded = (part,)
        else:
            raise GranmechError(f"unknown method {part!r}; choose {', '.join(METHODS)}, "
                                f"{' or '.join(GROUPS)}, or a comma-separated list of methods")
        names.extend(m for m in expanded if m not in names)
    return tuple(names)


@one_blas_thread()
def estimate_moduli(packing: Packing, contacts: ContactSet, state: ContactState, law, method: str,
                    rotational=None, backend: str | None = None, geometric: bool = False) -> ModuliResult:
    """Moduli of a packing by one of the hypotheses of :data:`METHODS`.

    Parameters
    ----------
    packing, contacts, state, law
        The tangent is taken at ``state`` (Eq. 4; k_t = 0 on sliding contacts).
    method : str
        A key of :data:`METHODS`.
    rotational : RotationalSprings, optional
        Contact couples (Eqs. 5-6); they act in ``particle``, ``pair`` and ``simulation``.
    backend : str, optional
        Sparse solver of the simulation.
    geometric : bool
        Geometric stiffness of the contact forces; the simulation's only (the tangent is
        then non-symmetric and the energy arguments behind the other estimates fail).

    Raises
    ------
    GranmechError
        For an unknown method, ``geometric`` with another method, or what the method
        raises (a sliding contact for ``static``, a mechanism for ``simulation``).
    """
    if method not in METHODS:
        raise GranmechError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method == "simulation":
        return simulation_moduli(packing, contacts, state, law, backend, rotational, geometric)
    if geometric:
        raise GranmechError(f"the geometric stiffness acts in the simulation method only, not in {method!r}: "
                            "the estimates between the bounds need a symmetric tangent")
    return METHODS[method](packing, contacts, state, law, rotational=rotational)


def tangent_state(packing, contacts, state, law, tolerance=None):
    """(packing, contacts, state) of a Packing, a PackingFile or a ConfinementResult, at
    which :func:`granmech.api.moduli` and ``granmech moduli`` take the tangent: the contacts detected
    (unless given), the state the file stores for exactly these contacts under the same
    law, else the law's initial state (the normal forces of the overlaps)."""
    from ..contacts import DEFAULT_CONTACT_TOLERANCE, detect_contacts
    from ..laws import check_overlaps
    from ..packing import Packing

    pk = packing if isinstance(packing, Packing) else getattr(packing, "packing", None)
    if not isinstance(pk, Packing):
        raise GranmechError(f"expected a Packing, a packing file (read_packing) or a generated packing "
                            f"(generate_packing), got {type(packing).__name__}")
    if contacts is None:
        contacts = detect_contacts(pk, DEFAULT_CONTACT_TOLERANCE if tolerance is None else tolerance)
    if contacts.n_contacts == 0:
        raise GranmechError("the packing has no contacts (a larger contact tolerance?)")
    check_overlaps(contacts, pk.radii, law.name)
    if state is None:
        stored, keys = getattr(packing, "state", None), getattr(packing, "contact_keys", None)
        meta = getattr(packing, "metadata", None) or {}
        same = (stored is not None and keys is not None and keys.shape == contacts.keys().shape
                and np.array_equal(keys, contacts.keys()) and meta.get("law", {}).get("name") == law.name)
        state = stored if same else law.initial_state(contacts, pk.radii)
    return pk, contacts, state



__all__ = ["GROUPS", "tangent_state", "METHODS", "SPRING_METHODS", "estimate_moduli", "method_names", "pair_moduli",
           "particle_moduli", "static_moduli"]
