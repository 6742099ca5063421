"""The records of Newton's increments: an increment's fixed data
(:class:`IncrementData`: start state, control, kinematic operators, free dofs, targets),
one iterate (:class:`Iterate`: contact state, residuals), the record of a state
(:func:`state_record`), and the near pairs joined to a contact list
(:func:`concat_contacts`, :func:`concat_states`).  The scheme is described in
:mod:`granmech.engines.newton`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..contacts import ContactSet
from ..laws.base import ContactState
from ..mechanics.system import Control, Increment, SystemState, stress_ratio


def state_record(ss: SystemState, iterations: int, residual: float, converged: bool, message: str) -> Increment:
    """The record of a state as it stands (a failed increment, a rearrangement)."""
    c = ss.contacts.n_contacts
    return Increment(ss.stress, ss.strain, 1.0 - ss.packing.volume / ss.initial_volume, stress_ratio(ss.stress),
                     float(ss.contact_state.sliding.mean()) if c else 0.0,
                     float(ss.contact_state.lost.mean()) if c else 0.0,
                     iterations, residual, converged, message)


@dataclass
class IncrementData:
    """One increment's fixed data (:meth:`IncrementSolver._increment`): the start state,
    the control, the kinematic operators B of Eq. 9 (``b_i``, ``b_j``, ``b_e``), the free
    dofs, the targets; the damping metric and the reach set by the predictor."""

    ss: SystemState
    ctl: Control
    d: int
    n: int
    nd: int
    vol: float
    radii: np.ndarray
    free_e: np.ndarray
    target: np.ndarray
    e0: np.ndarray
    stress_scale: float
    f_ext: np.ndarray
    b_i: np.ndarray
    b_j: np.ndarray
    b_e: np.ndarray
    g_spring: np.ndarray | None
    m_start: np.ndarray | None
    held: np.ndarray
    free_q: np.ndarray
    gauge: np.ndarray | None
    fields: np.ndarray | None
    field_weights: np.ndarray | None
    mu: float
    metric_q: np.ndarray | None = None
    metric_e: np.ndarray | None = None
    reach_q: float = np.inf
    reach_e: float = np.inf
    kinds_all: np.ndarray = field(init=False)
    mean_radius: float = field(init=False)

    def __post_init__(self):
        self.kinds_all = np.arange(self.n * self.nd) % self.nd
        self.mean_radius = float(self.radii.mean())

    @property
    def st0(self) -> ContactState:
        return self.ss.contact_state


@dataclass(frozen=True)
class Iterate:
    """One evaluation of an increment: contact state, approach, residuals."""

    state: ContactState
    approach: np.ndarray
    r_q: np.ndarray
    r_e: np.ndarray
    residual: float
    config: tuple | None


def row_keys(keys: np.ndarray) -> np.ndarray:
    """One hashable row per contact key (for set membership of whole rows)."""
    keys = np.ascontiguousarray(keys, dtype=np.int64)  # one dtype, whatever the source of the set
    return keys.view(np.dtype((np.void, keys.dtype.itemsize * keys.shape[1]))).ravel()


def concat_contacts(a: ContactSet, b: ContactSet, n_particles: int) -> ContactSet:
    cat = np.concatenate
    return ContactSet(cat([a.i, b.i]), cat([a.j, b.j]), cat([a.shift, b.shift]), cat([a.branch, b.branch]),
                      cat([a.normal, b.normal]), cat([a.overlap, b.overlap]), cat([a.arm_i, b.arm_i]),
                      cat([a.arm_j, b.arm_j]), n_particles)


def concat_states(a: ContactState, b: ContactState) -> ContactState:
    cat = np.concatenate
    moment = None
    if a.moment is not None or b.moment is not None:  # contacts without couples: zero couples
        rot = (a.moment if a.moment is not None else b.moment).shape[1]
        moment = cat([np.zeros((len(s.normal_force), rot)) if s.moment is None else s.moment for s in (a, b)])
    return ContactState(cat([a.normal_force, b.normal_force]), cat([a.tangential_force, b.tangential_force]),
                        cat([a.sliding, b.sliding]), cat([a.lost, b.lost]), moment)
