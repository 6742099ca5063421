"""Loading paths: isotropic confinement, then biaxial (2D) or triaxial (3D) compression.

A path is driven increment by increment by one of the two methods' solvers
(:class:`~granmech.engines.newton.IncrementSolver`).  Increments adapt: a step that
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

import time
from dataclasses import dataclass, field, fields, replace
from typing import Callable

import numpy as np

from ..errors import RunError
from .schema import STRAIN_INCREMENTS, Interval, Key, _bad, _field_key, check_value
from ..mechanics.kinematics import macro_basis, macro_coordinates
from ..engines.newton import IncrementSolver
from ..mechanics.system import Control, Increment, SystemState, stress_ratio
from ..runtime.progress import clock
from ..runtime.threads import one_blas_thread


@dataclass(frozen=True)
class CompressionPath:
    """Isotropic confinement to ``confinement`` then axial compression.

    The fields are the keys of a run configuration's ``[loading]`` section: each
    field's metadata declares its range (``"(0, 1]"``: open or closed ends; a closed
    ``inf`` end admits ``inf``), unit and one-line description, and
    :func:`check_path` checks them (from ``__post_init__``, so a path
    built in Python is checked as a configuration file is).

    Parameters
    ----------
    confinement : float
        Isotropic stress reached first (Pa); the packing is ramped to it in
        ``confinement_steps`` stress-controlled increments (skipped if already there),
        every component: shear stresses of the start go to zero.
    control : {'stress', 'strain'}
        Axial control during compression.
    increment : float
        Nominal axial increment (keyword, required): Pa for stress control, at most
        ``confinement``; strain (compression positive) for strain control, at most
        1e-2.
    max_stress_ratio, max_axial_strain : float
        Stop criteria (whichever first); ``inf`` disables one (``max_increments``
        always bounds the path).
    max_increments : int
    continue_post_peak : bool
        After a stress-controlled failure, continue under axial strain control.
    post_peak_strain_increment : float
    min_fraction : float
        Smallest step as a fraction of the nominal one before relaxing or declaring
        failure.
    confinement_steps : int
    initial_fraction : float
        First step of each phase as a fraction of the nominal one (it grows back to 1
        after increments that converge in few iterations).
    max_relaxations : int
        How many times a path may pass a step that has no static solution nearby by
        a rearrangement of the network
        (:meth:`~granmech.engines.newton.IncrementSolver.relax`) before it ends.
    allow_large_increment : bool
        Lift the upper limit of ``increment`` (the confinement, or a strain of 1e-2):
        an increment that large is almost always a mistake of units.
    """

    confinement: float = field(metadata={
        "range": "(0, inf)", "unit": "Pa", "doc": "isotropic stress reached first, then held laterally"})
    control: str = field(default="stress", metadata={
        "choices": ("stress", "strain"), "doc": "axial control during compression"})
    increment: float = field(kw_only=True, metadata={
        "range": "(0, inf)", "unit": "Pa or strain, by control",
        "doc": "nominal axial increment: at most the confinement (stress control) or 1e-2 (strain control)"})
    max_stress_ratio: float = field(default=float("inf"), metadata={
        "range": "(1, inf]", "unit": "dimensionless", "doc": "stop at this stress ratio (inf: no limit)"})
    max_axial_strain: float = field(default=0.05, metadata={
        "range": "(0, inf]", "unit": "strain", "doc": "stop at this axial strain (inf: no limit)"})
    max_increments: int = field(default=2000, metadata={
        "range": "[1, inf)", "unit": "increments",
        "doc": "stop (paused: a resume with a larger value carries on) after this many increments"})
    continue_post_peak: bool = field(default=False, metadata={
        "doc": "after a stress-controlled failure, continue under axial strain control"})
    post_peak_strain_increment: float = field(default=1e-4, metadata={
        "range": "(0, 1e-2]", "unit": "strain", "doc": "axial strain increment after the peak"})
    min_fraction: float = field(default=1.0 / 64.0, metadata={
        "range": "(0, 1]", "unit": "dimensionless",
        "doc": "smallest step, as a fraction of the nominal one, before relaxing or declaring failure"})
    confinement_steps: int = field(default=4, metadata={
        "range": "[1, inf)", "unit": "increments", "doc": "stress-controlled increments of the isotropic ramp"})
    initial_fraction: float = field(default=1.0, metadata={
        "range": "(0, 1]", "unit": "dimensionless",
        "doc": "first step of each phase as a fraction of the nominal one"})
    max_relaxations: int = field(default=1000, metadata={
        "range": "[0, inf)", "unit": "relaxations",
        "doc": "rearrangements of the network a path may pass through before it ends"})
    allow_large_increment: bool = field(default=False, metadata={
        "doc": "lift the upper limit of increment (the confinement; a strain of 1e-2)"})

    def __post_init__(self):
        check_path(self)


#: the keys of ``[loading]`` in a configuration file: the fields of :class:`CompressionPath`
#: (their metadata: range, unit, description)
LOADING_KEYS = {f.name: _field_key(f) for f in fields(CompressionPath)}


def _increment_key(control: str, confinement: float, allow_large: bool) -> Key:
    """loading.increment as the control makes it: its unit and upper limit."""
    key = LOADING_KEYS["increment"]
    unit = "strain" if control == "strain" else "Pa"
    if allow_large:
        return replace(key, unit=unit)
    if control == "strain":
        return replace(key, range=STRAIN_INCREMENTS,
                       unit='strain, with control = "strain"', note="allow_large_increment = true lifts the limit")
    return replace(key, range=Interval.up_to(confinement), unit='Pa, at most the confinement, with control = "stress"',
                   note="allow_large_increment = true lifts the limit")


def check_loading(values: dict, origin: str = "config: ") -> dict:
    """Every [loading] key of a complete set of values, then the rules between them."""
    keys = LOADING_KEYS
    out = {name: check_value(key, values[name], origin) for name, key in keys.items() if name != "increment"}
    key = _increment_key(out["control"], out["confinement"], out["allow_large_increment"])
    out["increment"] = check_value(key, values["increment"], origin)
    if out["continue_post_peak"] and out["control"] == "strain":
        raise _bad("loading.continue_post_peak", 'only with control = "stress" (under strain control the '
                   "compression follows the post-peak response already); drop it, or set control = "
                   '"stress"', origin)
    return {name: out[name] for name in keys}


def check_path(path: CompressionPath) -> None:
    """Check a loading path against the schema of ``[loading]`` (its fields' metadata).

    Called by ``CompressionPath.__post_init__``; messages name ``loading.<field>``
    (the keys of a configuration file's ``[loading]``, :data:`LOADING_KEYS`).

    Raises
    ------
    GranmechError
    """
    check_loading({f.name: getattr(path, f.name) for f in fields(path)}, origin="")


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


#: Relative distance to a stop criterion within which a path has landed on it: the
#: last increment is sized so that the stress ratio or axial strain ends there, by
#: both engines (the relaxation engine solves that increment to a tighter tolerance:
#: :meth:`~granmech.engines.relaxation.RelaxationSolver.for_landing`).
LANDING_TOLERANCE = 1e-6

#: Most re-solves of the last increment to land it on a stop criterion.
LANDING_TRIES = 16

#: Largest strain an increment may add (any component): the increments are
#: small-strain (equilibrium on the start configuration, Eqs. 15-16), and a path's
#: increments are 1e-5 to 1e-3; a larger one means a law far softer than the packing's
#: stress asks for (a contact law that does not belong to the packing), not a result.
MAX_INCREMENT_STRAIN = 2e-2


def _overshoot(path: CompressionPath, ss: SystemState) -> float:
    """How far ``ss`` lies beyond the path's stop criteria (relative; < 0: before them)."""
    ax = ss.packing.dim - 1
    values = []
    if np.isfinite(path.max_stress_ratio):
        values.append((stress_ratio(ss.stress) - path.max_stress_ratio) / path.max_stress_ratio)
    if np.isfinite(path.max_axial_strain):
        values.append((ss.strain[ax, ax] - path.max_axial_strain) / path.max_axial_strain)
    return max(values, default=-np.inf)


def limit_reached(path: CompressionPath, ds: DriverState, ss: SystemState,
                  tolerance: float = LANDING_TOLERANCE) -> str | None:
    """The status of a path that has reached its stop criteria at ``ss``, else None.

    Checked before every increment (not after it), so that a path stopped by its
    criteria resumes (``--resume``) without an increment, and carries on from where
    it stopped when a resume extends the criteria.  ``tolerance``: the relative
    distance that counts as landed.
    """
    if ds.phase not in ("compression", "post-peak") or _overshoot(path, ss) < -tolerance:
        return None
    ax = ss.packing.dim - 1
    ratio, strain = stress_ratio(ss.stress), ss.strain[ax, ax]
    if np.isfinite(path.max_stress_ratio) and ratio >= path.max_stress_ratio * (1 - tolerance):
        return f"reached stress ratio {ratio:.6g}"
    return f"reached axial strain {strain:.6g}"


def untrusted(ss: SystemState, rec: Increment, tolerance: float, cohesionless: bool,
              start_strain: np.ndarray | None = None) -> str | None:
    """Why an accepted increment cannot be trusted, or None.

    Every accepted increment must be in equilibrium to ``tolerance`` (that is what
    ``converged`` means), with finite stress, strain, positions and contact forces and
    a positive, finite stress ratio (the paths are compressions from an isotropic
    confinement), and add at most :data:`MAX_INCREMENT_STRAIN` to the strain it
    started from (``start_strain``).  A cohesionless (frictional) law carries no
    tension: no contact force and no principal stress may be tensile beyond the
    tolerance.
    """
    st = ss.contact_state
    arrays = {"stress": ss.stress, "strain": ss.strain, "particle positions": ss.packing.positions,
              "contact forces": st.normal_force, "tangential contact forces": st.tangential_force,
              "particle rotations": ss.rotation}
    for name, value in arrays.items():
        if not np.all(np.isfinite(value)):
            return f"non-finite {name}"
    if not (rec.converged and rec.residual <= tolerance):
        return f"accepted with a residual of {rec.residual:.3g}, above the tolerance {tolerance:.3g}"
    if start_strain is not None:
        step = float(np.abs(ss.strain - start_strain).max())
        if step > MAX_INCREMENT_STRAIN:
            return (f"one increment strained the packing by {step:.3g} (more than {MAX_INCREMENT_STRAIN:g}): "
                    "outside small-strain increments; is the contact law the packing's? (it is far softer "
                    "than the stress asks for)")
    ratio = stress_ratio(ss.stress)
    if not (np.isfinite(ratio) and ratio > 0):
        return f"stress ratio {ratio:.6g} outside the possible range (0, inf) of a compression"
    scale = float(np.abs(ss.stress).max())
    if cohesionless:
        low = float(np.linalg.eigvalsh(0.5 * (ss.stress + ss.stress.T)).min())
        if low < -max(tolerance, 1e-9) * scale:
            return f"tensile principal stress {low:.6g} Pa in a cohesionless packing"
        active = ~st.lost
        if active.any():
            fmax = float(np.abs(st.normal_force[active]).max())
            if float(st.normal_force[active].min()) < -max(tolerance, 1e-9) * fmax:
                return f"tensile contact force {float(st.normal_force[active].min()):.6g} N in a cohesionless law"
    return None


@one_blas_thread()
def run_path(solver: IncrementSolver, ss: SystemState, path: CompressionPath,
             ds: DriverState | None = None,
             on_increment: Callable[[SystemState, Increment, DriverState], None] | None = None,
             progress: Callable[[str], None] | None = None) -> tuple[SystemState, DriverState, list[Increment]]:
    """Drive ``ss`` along ``path``; returns the final state, driver state and records.

    ``on_increment(state, record, driver_state)`` is called after every converged
    increment (this is where a run writes it to disk).  The path ends (status set,
    phase kept) when a stop criterion is reached -- the last increment sized to land
    on it within :data:`LANDING_TOLERANCE` -- or after ``max_increments``; it ends with
    phase ``"done"`` when the packing fails.  An accepted increment that cannot be
    trusted (:func:`untrusted`) raises :class:`~granmech.errors.RunError`, after the
    increments before it were handed to ``on_increment``.
    """
    ds = ds or DriverState(step_fraction=path.initial_fraction)
    records: list[Increment] = []
    cohesionless = np.isfinite(getattr(solver.law, "friction_coefficient", np.inf))
    landing = LANDING_TOLERANCE
    work = "steps" if getattr(solver, "engine", "newton") == "relaxation" else "iterations"

    _check_start(ss, path)
    pace = _Pace(work)

    def accept(ss_new: SystemState, rec: Increment, ds_new: DriverState) -> None:
        reason = untrusted(ss_new, rec, solver.tolerance, cohesionless, ss.strain)
        if reason is not None:
            raise RunError(f"increment {ds_new.index}: {reason}; the run stopped before it "
                           f"({ds_new.index - 1} increments kept)")
        records.append(rec)
        if on_increment is not None:
            on_increment(ss_new, rec, ds_new)

    while ds.phase != "done":
        stop = _stop_before(path, ds, ss, landing)
        if stop is not None:
            ds = replace(ds, status=stop)
            break
        if ds.phase == "confinement" and _confinement_ended(path, ds, ss):
            ds = replace(ds, phase="compression", step_fraction=path.initial_fraction)
            continue
        ctl = _control(path, ds, ss, getattr(solver, "drift_tolerance", solver.tolerance))
        nxt, rec = solver.step(ss, ctl)
        pace.count += rec.iterations
        if rec.converged and ds.phase != "confinement" and _overshoot(path, nxt) > landing:
            nxt, rec = _land(solver, path, ds, ss, nxt, rec, landing)
            pace.count += rec.iterations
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
                    for r in relax_records:
                        ds = replace(ds, index=ds.index + 1)
                        accept(ss_relaxed, r, ds)
                    ss = ss_relaxed
                    continue
                rec = relax_records[-1]
                if progress:
                    progress(rec.message)
            if ds.phase == "compression" and path.control == "stress" and path.continue_post_peak:
                if progress:
                    progress(f"{rec.message}; continuing under axial strain control")
                ds = replace(ds, phase="post-peak", step_fraction=1.0, status=rec.message)
                continue
            if not np.all(np.isfinite(ss.stress)) or not np.isfinite(stress_ratio(ss.stress)):
                raise RunError(f"increment {ds.index + 1}: {rec.message}")
            ds = replace(ds, phase="done", status=rec.message if ds.phase != "post-peak"
                         else f"post-peak: {rec.message}")
            break
        ds = _advanced(ds, rec, solver.max_iterations)
        accept(nxt, rec, ds)
        ss = nxt
        if progress:
            _report(progress, path, ds, rec, work, pace)
    return ss, ds, records


def _stop_before(path: CompressionPath, ds: DriverState, ss: SystemState, landing: float) -> str | None:
    """The status the path stops with before its next increment (a stop criterion
    reached, or ``max_increments``), or None."""
    reached = limit_reached(path, ds, ss, landing)
    if reached is not None:
        return reached
    if ds.index >= path.max_increments:
        # paused, not done: a resume with a larger max_increments carries on
        return f"stopped: {path.max_increments} increments"
    return None


def _advanced(ds: DriverState, rec: Increment, max_iterations: int) -> DriverState:
    """The driver state after an accepted increment: counted, and the step doubled
    (back to at most 1) where it converged in a third of the iterations."""
    ds = replace(ds, index=ds.index + 1)
    if ds.phase == "confinement":
        return replace(ds, confinement_done=ds.confinement_done + 1)
    if rec.iterations <= max_iterations // 3 and ds.step_fraction < 1.0:
        return replace(ds, step_fraction=min(1.0, ds.step_fraction * 2))
    return ds


def _check_start(ss: SystemState, path: CompressionPath) -> None:
    """A path starts from a state that carries a compressive stress (RunError if not)."""
    start = np.asarray(ss.stress)
    mean = float(np.trace(start)) / ss.packing.dim
    if not (np.all(np.isfinite(start)) and mean > 1e-9 * path.confinement):
        raise RunError(f"the start state carries no compressive stress under this contact law (mean stress "
                       f"{mean:.3g} Pa): the particles do not overlap, or the law is not the packing's")


def _confinement_ended(path: CompressionPath, ds: DriverState, ss: SystemState) -> bool:
    """Whether the confinement is over: at the isotropic stress, or after its steps (a
    RunError if these ended away from it)."""
    off = np.abs(ss.stress - path.confinement * np.eye(ss.packing.dim)).max()
    if off <= 1e-6 * path.confinement:
        return True
    if ds.confinement_done >= path.confinement_steps:
        if off > 1e-3 * path.confinement:
            raise RunError(f"the confinement ended {off:.4g} Pa away from the isotropic "
                           f"{path.confinement:.6g} Pa after {path.confinement_steps} steps")
        return True
    return False


def pace_text(work: str, count: int, seconds: float, done: float, elapsed: float) -> str:
    """The rate part of a progress line: for the relaxation engine the steps per second
    since the last line (``count`` steps, halved and landing tries included, in
    ``seconds``), then the time elapsed and, from the fraction ``done`` of the path, about
    how long is left (``elapsed (1 - done) / done``)."""
    parts = []
    if work == "steps" and seconds > 0 and count > 0:
        parts.append(f"{count / seconds:,.0f} steps/s")
    parts.append(f"{clock(elapsed)} elapsed")
    if 0 < done < 1:
        parts.append(f"~{clock(elapsed * (1 - done) / done)} left")
    return ", ".join(parts)


class _Pace:
    """The steps (iterations) counted since the last progress line and the clock of a path."""

    def __init__(self, work: str):
        self.work = work
        self.started = self.since = time.perf_counter()
        self.count = 0

    def text(self, done: float) -> str:
        """:func:`pace_text` of the steps since the last call; starts the next count."""
        now = time.perf_counter()
        out = pace_text(self.work, self.count, now - self.since, done, now - self.started)
        self.since, self.count = now, 0
        return out


def _report(progress, path: CompressionPath, ds: DriverState, rec: Increment, work: str,
            pace: _Pace | None = None) -> None:
    """The progress line of an increment, with the fraction of the path done and its pace
    (:func:`pace_text`)."""
    ax = rec.strain.shape[0] - 1
    done = 0.0
    if ds.phase in ("compression", "post-peak"):
        if np.isfinite(path.max_stress_ratio) and path.max_stress_ratio > 1:
            done = max(done, (rec.stress_ratio - 1) / (path.max_stress_ratio - 1))
        if np.isfinite(path.max_axial_strain) and path.max_axial_strain > 0:
            done = max(done, rec.strain[ax, ax] / path.max_axial_strain)
        done = max(done, ds.index / path.max_increments)
    done = min(done, 1.0)
    progress(f"{ds.phase} increment {ds.index}: stress ratio {rec.stress_ratio:.3f}, "
             f"axial strain {rec.strain[ax, ax]:.4%}, {rec.iterations} {work}"
             + (f" ({pace.text(done)})" if pace is not None else ""), done)


def _land(solver: IncrementSolver, path: CompressionPath, ds: DriverState, ss: SystemState,
          nxt: SystemState, rec: Increment, tolerance: float = LANDING_TOLERANCE) -> tuple[SystemState, Increment]:
    """Re-solve an increment that passes a stop criterion so that it ends on it.

    The overshoot g(s) of the increment's end state is a function of its size s (a
    fraction of the step): g(s) > 0 at the full step.  Its root is found by regula
    falsi (Illinois), each evaluation an increment from the same start; under stress
    control the stress ratio is linear in s and the first interpolation lands.  The
    lower end of the bracket is the increment of size 0, which is not the start state:
    it takes back the drift of the held stresses (:func:`_control`), whose strain can
    alone pass a strain limit -- then the bracket extends below 0 (an axial unloading
    of a few Pa lands it).  An evaluation that does not converge shrinks the bracket.
    The relaxation engine solves these increments to a tighter tolerance than the
    path's (``solver.for_landing()``), so that its stresses land too.
    Returns the landed increment, or the closest overshooting one found.
    """
    lander = solver.for_landing() if hasattr(solver, "for_landing") else solver

    def overshoot(s: float):
        trial = lander.step(ss, _control(path, replace(ds, step_fraction=s), ss,
                                         getattr(solver, "drift_tolerance", solver.tolerance)))
        return (_overshoot(path, trial[0]) if trial[1].converged else None), trial

    hi, g_hi = ds.step_fraction, _overshoot(path, nxt)
    best = (nxt, rec)
    lo, (g_lo, low) = 0.0, overshoot(0.0)
    for _ in range(4):  # the size-0 increment passes the limit too: go below 0
        if g_lo is None or g_lo < 0:
            break
        if g_lo <= tolerance:
            return low
        best = low
        hi, g_hi = lo, g_lo
        lo = lo - ds.step_fraction * 0.01
        g_lo, low = overshoot(lo)
    if g_lo is None or g_lo > 0:
        return best
    side = 0
    for _ in range(LANDING_TRIES):
        s = hi - g_hi * (hi - lo) / (g_hi - g_lo)
        s = min(max(s, lo + 0.01 * (hi - lo)), hi - 0.01 * (hi - lo))
        g, trial = overshoot(s)
        if g is None:
            hi = s  # too large to solve: look below it
            continue
        if abs(g) <= tolerance:
            return trial
        if g > 0:
            hi, g_hi, best = s, g, trial
            if side == 1:
                g_lo /= 2
            side = 1
        else:
            lo, g_lo = s, g
            if side == -1:
                g_hi /= 2
            side = -1
    return best
