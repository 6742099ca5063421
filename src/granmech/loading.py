"""Loading paths: isotropic confinement, then biaxial (2D) or triaxial (3D) compression.

A path is driven increment by increment by one of the two methods' solvers
(:class:`~granmech.mechanics.system.IncrementSolver`).  Increments adapt: a step that
does not converge is halved and retried (down to ``min_fraction`` of the nominal
size); a step that converges in few iterations lets the next one grow back to the
nominal size.  When a stress-controlled compression cannot be continued at the
smallest step, the path ends with the status "failure at stress ratio X" and every
increment computed so far; with ``continue_post_peak`` it goes on under axial strain
control to follow the post-peak response.

Axial direction: y in 2D (d sigma_yy > 0, d sigma_xx = d sigma_xy = 0), z in 3D
(d sigma_zz > 0, all other increments zero), as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from .errors import require
from .mechanics.kinematics import macro_basis, macro_coordinates
from .mechanics.system import Control, Increment, IncrementSolver, SystemState


@dataclass(frozen=True)
class CompressionPath:
    """Isotropic confinement to ``confinement`` then axial compression.

    Parameters
    ----------
    confinement : float
        Isotropic stress reached first (Pa); the packing is ramped to it in
        ``confinement_steps`` stress-controlled increments (skipped if already there),
        every component: shear stresses of the start go to zero.
    control : {'stress', 'strain'}
        Axial control during compression.
    increment : float
        Nominal axial increment: Pa for stress control, strain (compression positive)
        for strain control.
    max_stress_ratio, max_axial_strain : float
        Stop criteria (whichever first); ``inf`` disables one.
    max_increments : int
    continue_post_peak : bool
        After a stress-controlled failure, continue under axial strain control.
    post_peak_strain_increment : float
    min_fraction : float
        Smallest step as a fraction of the nominal one before relaxing or declaring
        failure.
    max_relaxations : int
        How many times a path may pass a step that has no static solution nearby by
        a rearrangement of the network
        (:meth:`~granmech.mechanics.system.IncrementSolver.relax`) before it ends.
    """

    confinement: float
    control: str = "stress"
    increment: float = 0.0
    max_stress_ratio: float = float("inf")
    max_axial_strain: float = 0.05
    max_increments: int = 2000
    continue_post_peak: bool = False
    post_peak_strain_increment: float = 1e-4
    min_fraction: float = 1.0 / 64.0
    confinement_steps: int = 4
    initial_fraction: float = 1.0
    max_relaxations: int = 1000

    def __post_init__(self):
        require(self.control in ("stress", "strain"), f"loading.control must be 'stress' or 'strain', got {self.control!r}")
        require(self.confinement > 0, f"loading.confinement must be a positive stress (Pa), got {self.confinement}")
        require(self.increment > 0, f"loading.increment must be positive, got {self.increment}")
        require(self.max_increments >= 1, "loading.max_increments must be at least 1")
        require(0 < self.min_fraction <= 1, "loading.min_fraction must be in (0, 1]")


@dataclass(frozen=True)
class DriverState:
    """Where the driver is on its path (saved with every increment, for resume)."""

    phase: str = "confinement"  # confinement | compression | post-peak | done
    step_fraction: float = 1.0
    confinement_done: int = 0
    index: int = 0
    status: str = "running"
    relaxations: int = 0


def _axial_label(dim: int) -> str:
    return "yy" if dim == 2 else "zz"


def _control(path: CompressionPath, ds: DriverState, ss: SystemState, tolerance: float = 0.0) -> Control:
    d = ss.packing.dim
    _, labels, n_sym = macro_basis(d)
    axial = _axial_label(d)
    if ds.phase == "confinement":
        remaining = path.confinement_steps - ds.confinement_done
        target = path.confinement * np.eye(d)
        # every symmetric component: the shear stress of the start (a packing made by
        # another code, held by a controller of the normal stresses only) goes to zero
        dsig = macro_coordinates((target - ss.stress) / max(remaining, 1))
        return Control.stress_path(d, dict(zip(labels[:n_sym], dsig[:n_sym])))
    # the other components are held at the confinement (normal) and zero (shear) as
    # absolute targets: an increment balances its forces on its start configuration, and
    # the stress of its end configuration (Eqs. 15-16) is off by O(strain increment x
    # stress); where that exceeds the equilibrium tolerance the next increment takes it
    # back (as the paper applies the excess back), so that it does not add up along a
    # path.  Below the tolerance it is left alone: a path's iterations are chaotic, and
    # taking back 1e-9 of the stress changed preset-A-like biaxial paths (26 % more
    # iterations on one) for nothing.
    back = macro_coordinates(path.confinement * np.eye(d) - ss.stress)
    back[np.abs(back) <= tolerance * np.abs(ss.stress).max()] = 0.0
    held = {lab: back[k] for k, lab in enumerate(labels[:n_sym]) if lab != axial}
    if ds.phase == "post-peak":
        return Control.mixed(d, held, {axial: path.post_peak_strain_increment * ds.step_fraction})
    size = path.increment * ds.step_fraction
    if path.control == "stress":
        return Control.stress_path(d, {**held, axial: size})
    return Control.mixed(d, held, {axial: size})


def run_path(solver: IncrementSolver, ss: SystemState, path: CompressionPath,
             ds: DriverState | None = None,
             on_increment: Callable[[SystemState, Increment, DriverState], None] | None = None,
             progress: Callable[[str], None] | None = None) -> tuple[SystemState, DriverState, list[Increment]]:
    """Drive ``ss`` along ``path``; returns the final state, driver state and records.

    ``on_increment(state, record, driver_state)`` is called after every converged
    increment (this is where a run writes it to disk).
    """
    ds = ds or DriverState(step_fraction=path.initial_fraction)
    records: list[Increment] = []
    d = ss.packing.dim
    ax = d - 1
    while ds.phase != "done":
        if ds.index >= path.max_increments:
            # paused, not done: a resume with a larger max_increments carries on
            ds = replace(ds, status=f"stopped: {path.max_increments} increments")
            break
        if ds.phase == "confinement":
            if np.abs(ss.stress - path.confinement * np.eye(d)).max() <= 1e-6 * path.confinement:
                ds = replace(ds, phase="compression", step_fraction=path.initial_fraction)
                continue
            if ds.confinement_done >= path.confinement_steps:
                ds = replace(ds, phase="compression", step_fraction=path.initial_fraction)
                continue
        ctl = _control(path, ds, ss, solver.tolerance)
        nxt, rec = solver.step(ss, ctl)
        if not rec.converged:
            if not rec.unstable and ds.step_fraction / 2 >= path.min_fraction:
                ds = replace(ds, step_fraction=ds.step_fraction / 2)
                continue
            if ds.phase != "confinement" and ds.relaxations < path.max_relaxations:
                # no static equilibrium near (or none found even at the smallest step):
                # let the network rearrange at the load of that step, then carry on
                ds = replace(ds, relaxations=ds.relaxations + 1)
                ss_relaxed, relax_records, ok = solver.relax(ss, ctl, progress=progress)
                if ok:
                    ss = ss_relaxed
                    for r in relax_records:
                        ds = replace(ds, index=ds.index + 1)
                        records.append(r)
                        if on_increment is not None:
                            on_increment(ss, r, ds)
                    continue
                rec = relax_records[-1]
                if progress:
                    progress(rec.message)
            if ds.phase == "compression" and path.control == "stress" and path.continue_post_peak:
                if progress:
                    progress(f"{rec.message}; continuing under axial strain control")
                ds = replace(ds, phase="post-peak", step_fraction=1.0, status=rec.message)
                continue
            ds = replace(ds, phase="done", status=rec.message if ds.phase != "post-peak"
                         else f"post-peak: {rec.message}")
            break
        ss = nxt
        ds = replace(ds, index=ds.index + 1)
        if ds.phase == "confinement":
            ds = replace(ds, confinement_done=ds.confinement_done + 1)
        elif rec.iterations <= solver.max_iterations // 3 and ds.step_fraction < 1.0:
            ds = replace(ds, step_fraction=min(1.0, ds.step_fraction * 2))
        records.append(rec)
        if on_increment is not None:
            on_increment(ss, rec, ds)
        if progress:
            done = 0.0
            if ds.phase in ("compression", "post-peak"):
                if np.isfinite(path.max_stress_ratio) and path.max_stress_ratio > 1:
                    done = max(done, (rec.stress_ratio - 1) / (path.max_stress_ratio - 1))
                if np.isfinite(path.max_axial_strain) and path.max_axial_strain > 0:
                    done = max(done, rec.strain[ax, ax] / path.max_axial_strain)
                done = max(done, ds.index / path.max_increments)
            progress(f"{ds.phase} increment {ds.index}: stress ratio {rec.stress_ratio:.3f}, "
                     f"axial strain {rec.strain[ax, ax]:.4%}, {rec.iterations} iterations", min(done, 1.0))
        if ds.phase in ("compression", "post-peak"):
            if rec.stress_ratio >= path.max_stress_ratio:
                ds = replace(ds, phase="done", status=f"reached stress ratio {rec.stress_ratio:.4g}")
            elif rec.strain[ax, ax] >= path.max_axial_strain:
                ds = replace(ds, phase="done", status=f"reached axial strain {rec.strain[ax, ax]:.4g}")
    return ss, ds, records
