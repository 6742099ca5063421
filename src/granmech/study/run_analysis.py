"""Analyses of a finished run folder (``granmech analyze RUN_DIR``): tables and stages.

For every method folder of a run (see :mod:`granmech.runs.runner`) this writes

* ``stress_strain.csv`` -- axial strain, stress ratio, volumetric strain, fractions of
  contacts sliding and lost per increment (Figs. 2, 3a; see :func:`contact_evolution`);
* ``RUN_DIR/initial_moduli.json`` -- the moduli of the start state by both methods and
  their relative differences (Table 3);
* ``stages.json`` -- the four loading stages of the paper, defined once for the run
  as stress ratios (``RUN_DIR/stages.json``: :func:`stage_ratios`, read off the
  simulation's curve -- 1: the isotropic state; 3: the onset of dilation; 2: midway
  between 1 and 3; 4: failure) and found on every method's curve at those ratios
  (:func:`stage_increments`; stage 4 left out while the run is unfinished,
  :func:`unfinished`), with, at each stage, the fabric tensor (Fig. 3b), the
  statistics of zeta (Eqs. 18-19, Fig. 5), of the particle rotations (Fig. 6), of
  Lambda (Eq. 22, Fig. 7) and of rho (Eq. 23, Figs. 9-10), rattlers left out.

Figures are a later step (they need matplotlib); every number behind them is here.
"""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np

from ..analysis import contact_force_ratio, contact_states, fabric_tensor, force_carrying, stress_deviation, zeta
from ..errors import GranmechError
from ..runtime.locking import folder_lock
from ..mechanics.assembly import particle_stress
from ..runs.folder import increment_files, load_state, method_finished
from ..runs.replay import materialize
from ..uncertainty import bootstrap, mean_std_intervals


#: History columns the analyses read (besides the stress and strain components)
_HISTORY_COLUMNS = ("increment", "phase", "volumetric_strain", "stress_ratio")


def _history(method_dir: str) -> list[dict]:
    """The rows of ``<method>/history.csv``, checked: the columns the analyses read,
    numbers where numbers belong, increments strictly increasing; a damaged or foreign
    file is a one-line error."""
    path = os.path.join(method_dir, "history.csv")
    shown = os.path.normpath(path)
    if not os.path.exists(path):
        status = method_finished(method_dir)
        if status is not None:
            raise GranmechError(f"{os.path.normpath(method_dir)}: the run has no increment (its path ended at the "
                                f"start: {status['status']})")
        raise GranmechError(f"{os.path.normpath(method_dir)}: no history.csv (is this a granmech run folder?)")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            body = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise GranmechError(f"cannot read {shown}: {exc}") from None
    missing = [c for c in (*_HISTORY_COLUMNS, "stress_xx", "strain_xx") if c not in header]
    if missing:
        raise GranmechError(f"{shown} is not a granmech history (no column {', '.join(missing)})")
    numeric = [k for k, name in enumerate(header) if name not in ("phase", "message", "converged")]
    rows, last = [], 0
    repair = "resume the run (granmech run CONFIG --resume) to repair it"
    for line, values in enumerate(body, start=2):
        try:
            ok = len(values) == len(header) and all(values[k] != "" for k in numeric)
            finite = ok and all(math.isfinite(float(values[k])) for k in numeric)
            index = int(values[0]) if ok else None
        except ValueError:
            ok = False
        if not ok or index <= last:
            raise GranmechError(f"{shown} is damaged at line {line}: {repair}")
        if not finite:
            bad = next(header[k] for k in numeric if not math.isfinite(float(values[k])))
            raise GranmechError(f"{shown} has a non-finite {bad} ({values[header.index(bad)]}) at line {line}, "
                                f"increment {index}: a run never writes one; {repair}")
        if index != last + 1:
            raise GranmechError(f"{shown} lacks increment{'s' if index > last + 2 else ''} "
                                f"{last + 1}{f'-{index - 1}' if index > last + 2 else ''} (line {line} is increment "
                                f"{index}): {repair}")
        last = index
        rows.append(dict(zip(header, values)))
    if not rows:
        raise GranmechError(f"{os.path.normpath(method_dir)}: the run has no increment yet")
    files = increment_files(method_dir)
    if files and files[-1] > last:  # (cut short: the run's files reach further)
        raise GranmechError(f"{shown} lacks increment{'s' if files[-1] > last + 1 else ''} {last + 1}"
                            f"{f'-{files[-1]}' if files[-1] > last + 1 else ''} (the run's increment files reach "
                            f"{files[-1]}): {repair}")
    return rows


def _run_config(run_dir: str) -> dict:
    """The run's ``config.json`` ({} if it has none), read with one-line errors."""
    from ..runs.folder import read_json

    path = os.path.join(run_dir, "config.json")
    return read_json(path) if os.path.exists(path) else {}


def _methods(run_dir: str) -> tuple[list[str], list[str]]:
    """(method folders with increments, methods the configuration names that have none)."""
    found = [m for m in sorted(os.listdir(run_dir)) if os.path.isdir(os.path.join(run_dir, m, "increments"))]
    named = _run_config(run_dir).get("solver", {}).get("methods", [])
    return found, [m for m in named if m not in found]


def read_stress_strain(method_dir: str) -> dict[str, np.ndarray]:
    """The columns of ``<method>/stress_strain.csv`` as arrays (increment as int)."""
    path = os.path.join(method_dir, "stress_strain.csv")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise GranmechError(f"{path} has no increment")
    table = {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}
    table["increment"] = table["increment"].astype(int)
    return table


#: Stage 4 is read at this fraction of the failure stress ratio (the rising branch just
#: below failure; docs/conventions.md, "The study")
STAGE4_FRACTION = 0.95

#: Phases of a history that are deviatoric loading (the stages lie on them)
_DEVIATORIC = ("compression", "post-peak")


def stage_ratios(rows: list[dict], finished: bool = True) -> dict[int, float]:
    """The paper's four stages as stress ratios, read off one stress-strain curve.

    The paper marks its stages on the simulation's curve of Fig. 2a: "the initial
    isotropic loading (stage 1), the stress ratio at dilation (stage 3), the stress
    ratio intermediate between stage 1 and 3 (stage 2), and the stress ratio at failure
    (stage 4)".  Read here, over the deviatoric rows of ``rows`` (a history):

    * stage 1: 1, the isotropic state;
    * stage 3: the stress ratio at the onset of dilation, the row where the
      compression-positive volumetric strain peaks -- if the curve dilates after it
      (a curve whose volume only decreases, as with bonded contacts, has no stage 3);
    * stage 4: :data:`STAGE4_FRACTION` of the stress ratio at failure, the largest of
      the path (a stress-controlled path that fails ends there), on the rising branch:
      not the failure increment itself, whose size and state depend on how the last
      load step lands; none while ``finished`` is False;
    * stage 2: midway between stages 1 and 3 (1 and 4 where there is no stage 3).

    Returns {stage: stress ratio} for the stages the curve defines.
    """
    dev = [r for r in rows if r.get("phase", "compression") in _DEVIATORIC]
    if not dev:
        raise GranmechError("the run has no deviatoric increment: it has no stages")
    ratio = np.array([float(r["stress_ratio"]) for r in dev])
    ev = np.array([float(r["volumetric_strain"]) for r in dev])
    out = {1: 1.0}
    peak = int(np.argmax(ev))
    if ev[peak] > ev[-1] and peak < len(ev) - 1:
        out[3] = float(ratio[peak])
    if finished:
        out[4] = max(STAGE4_FRACTION * float(ratio.max()), out.get(3, 1.0))
    top = out.get(3, out.get(4))
    if top is not None:
        out[2] = 0.5 * (1.0 + top)
    return dict(sorted(out.items()))


def stage_increments(rows: list[dict], ratios: dict[int, float]) -> dict[int, int]:
    """The increments of one method's history at the stages' stress ratios.

    Stage 1 is the isotropic state: the last increment of the confinement (0, the
    start, when the packing was already at it).  Stage k > 1 is the first deviatoric
    increment whose stress ratio reaches the stage's (``ratios[k]``, to 1e-9); a stage
    the path never reaches is left out.  Both methods of a case, given the same
    ``ratios``, thus have their stages at the same stress ratios, to the increment.
    """
    confinement = [int(r["increment"]) for r in rows if r.get("phase") == "confinement"]
    out = {1: confinement[-1] if confinement else 0}
    dev = [r for r in rows if r.get("phase", "compression") in _DEVIATORIC]
    for stage, target in ratios.items():
        if stage == 1:
            continue
        hit = [int(r["increment"]) for r in dev if float(r["stress_ratio"]) >= target * (1 - 1e-9)]
        if hit:
            out[stage] = hit[0]
    return out


def choose_stages(rows: list[dict], finished: bool = True) -> dict[int, int]:
    """Increment indices of the paper's stages 1-4 from one run's history rows (the
    stages read off its own curve: :func:`stage_ratios`, :func:`stage_increments`)."""
    if not rows:
        raise GranmechError("the run has no increment")
    return stage_increments(rows, stage_ratios(rows, finished))


def contact_evolution(method_dir: str, rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Fractions of contacts sliding and lost at every increment (Fig. 3a).

    Both are fractions of the total, as the paper counts them: of the contacts
    carrying force in the start state.  Lost: those that carry none at the increment
    (lost contacts that separate leave the contact list, so this is counted by contact
    keys).  Sliding: the contacts carrying force that slide.  Runs write both as
    history columns (:func:`granmech.runs.folder.contact_fractions`); runs of older versions,
    which kept every increment file, are counted from the files.
    """
    if rows and "sliding_of_start" in rows[0]:
        return (np.array([float(r["sliding_of_start"]) for r in rows]),
                np.array([float(r["lost_since_start"]) for r in rows]))

    def active_keys(index: int):
        path = os.path.join(method_dir, "increments", f"{index:05d}.npz")
        with np.load(path, allow_pickle=False) as z:
            keys = np.concatenate([z["contact_i"][:, None], z["contact_j"][:, None], z["contact_shift"]], axis=1)
            active = ~z["lost"]
            n_sliding = int((z["sliding"] & active).sum())
        return {tuple(k) for k in keys[active].tolist()}, n_sliding

    start = 0 if os.path.exists(os.path.join(method_dir, "increments", "00000.npz")) else int(rows[0]["increment"])
    first, _ = active_keys(start)  # the state the path starts from
    sliding, lost = [], []
    for r in rows:
        now, n_sliding = active_keys(int(r["increment"]))
        sliding.append(n_sliding / max(len(first), 1))
        lost.append(len(first - now) / max(len(first), 1))
    return np.array(sliding, dtype=float), np.array(lost, dtype=float)


def _stats(values: np.ndarray) -> dict:
    """n, mean, std, min, max of the finite values, with the bootstrap standard errors
    (``se``) and 95 % intervals (``ci95``) of the mean and the std over the items
    (:func:`granmech.uncertainty.mean_std_intervals`)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"n": 0}
    boot = mean_std_intervals(values)
    return {"n": int(values.size), "mean": float(values.mean()), "std": float(values.std()),
            "min": float(values.min()), "max": float(values.max()),
            "se": {k: b["se"] for k, b in boot.items()}, "ci95": {k: b["ci95"] for k, b in boot.items()}}


def fabric_estimates(normals: np.ndarray) -> dict:
    """The fabric statistics the claims judge, each with its bootstrap error over the
    contacts (:func:`granmech.uncertainty.bootstrap`): ``anisotropy`` (F_max -
    F_min)/(F_max + F_min), ``axial_ratio`` F_axial / mean F_lateral (the load axis
    the last), ``axis_angle`` the angle (deg) between the load axis and the nearest
    principal axis of <n n>."""
    n = np.asarray(normals, dtype=float)
    d = n.shape[1]

    def tensors(a):  # (B, C, d) -> (B, d, d)
        return np.einsum("bci,bcj->bij", a, a) / a.shape[1]

    def anisotropy(a):
        w = np.linalg.eigvalsh(tensors(a))
        return (w[:, -1] - w[:, 0]) / (w[:, -1] + w[:, 0])

    def axial_ratio(a):
        f = tensors(a)
        return f[:, d - 1, d - 1] / np.mean(np.diagonal(f, axis1=1, axis2=2)[:, :d - 1], axis=1)

    def axis_angle(a):
        _, v = np.linalg.eigh(tensors(a))
        return np.degrees(np.arccos(np.clip(np.abs(v[:, d - 1, :]).max(axis=1), 0.0, 1.0)))

    return {"anisotropy": bootstrap(n, anisotropy), "axial_ratio": bootstrap(n, axial_ratio),
            "axis_angle": bootstrap(n, axis_angle)}


def stage_summary(increment_file: str, friction_coefficient: float | None, field_file: str | None = None) -> dict:
    """Fabric, zeta, rotations, Lambda, rho and the contact states at one stored increment.

    State quantities (fabric, Lambda, rho, the contact states of a frictional law --
    sliding, on the cone, mobilisation histogram: :func:`granmech.analysis.
    contact_states` -- and the accumulated rotation) are those of
    ``increment_file``; the increment fields (zeta of its displacements, rotation
    increments) those of ``field_file`` (default: the same increment).  Particle
    statistics leave out the rattlers -- particles without a force-carrying contact,
    whose particle stress is zero (Lambda = -sigma/sigma_mm) and whose motion is not
    determined by the packing -- and count them (``rattlers``).
    """
    ss, _ = load_state(increment_file)
    pk, cs, st = ss.packing, ss.contacts, ss.contact_state
    d = pk.dim
    active = ~st.lost
    carrying = force_carrying(cs.i, cs.j, st.lost, pk.n_particles)
    out: dict = {"stress": ss.stress.tolist(), "stress_ratio": float(ss.stress[d - 1, d - 1] / ss.stress[0, 0]),
                 "rattlers": int((~carrying).sum())}
    out["fabric"] = fabric_tensor(cs.normal[active]).tolist() if active.any() else None
    if active.sum() >= 2:
        out["fabric_estimates"] = fabric_estimates(cs.normal[active])
    ps = particle_stress(cs, st.forces(cs.normal), pk.particle_volumes, pk.void_ratio)
    lam = stress_deviation(ps, ss.stress)[carrying]
    out["lambda"] = {f"{'xyz'[a]}{'xyz'[b]}": _stats(lam[:, a, b]) for a in range(d) for b in range(a, d)}
    # the particle shear stress itself (Pa, Eq. 20), whose magnitude Fig. 7's text speaks of
    out["particle_shear_xy"] = _stats(ps[carrying][:, 0, 1])
    rho = contact_force_ratio(cs.normal, st.normal_force, st.tangential_force, friction_coefficient)
    out["rho"] = _stats(rho)
    if friction_coefficient is not None and friction_coefficient > 0:  # sliding, at the cone, mobilisation
        out["contact_states"] = contact_states(st.normal_force, st.tangential_force, st.sliding,
                                               friction_coefficient)
    field_file = field_file or increment_file
    with np.load(field_file, allow_pickle=False) as z:
        disp = z["increment_displacement"] if "increment_displacement" in z else None
        rot = z["increment_rotation"] if "increment_rotation" in z else None
        positions = z["positions"]
    if disp is not None and np.any(disp):
        # the increment's own displacements, at the positions it started from
        out["zeta"] = _stats(zeta(positions - disp, disp)[carrying])
    if rot is not None:
        out["rotation_increment"] = _stats((rot[:, -1] if d == 2 else np.linalg.norm(rot, axis=1))[carrying])
    out["rotation_total"] = _stats((ss.rotation[:, -1] if d == 2 else np.linalg.norm(ss.rotation, axis=1))[carrying])
    return out


#: The probe of a stage's incremental fields (zeta, rotation increments): one load
#: increment of this fraction of the run's own (``loading.increment``), from the
#: stage's state.  Every stage of every method gets the same probe, so that their
#: fields compare like with like -- not the increment that happened to reach the stage
#: (after the load-step halving near failure a fraction of a step, and at the failure
#: increment a slip avalanche whose size depends on how the last step lands).
PROBE_FRACTION = 0.25


def probe_field(mdir: str, index: int, fraction: float = PROBE_FRACTION) -> str | None:
    """The increment file of a probe: one load increment of ``fraction`` of the run's
    ``loading.increment`` from the state of increment ``index`` (deviatoric loading
    under the run's control; stage 1's isotropic state too), solved by the run's solver.

    Kept as ``<method>/probes/<index>_f<fraction>.npz`` (an increment file, recomputed if
    missing; the solvers are deterministic; the fraction in the name, so that another
    probe size never reads it).  Returns its path, or None where the probe does not
    converge (the state is at failure: the stage keeps its own increment's field).
    """
    from dataclasses import replace

    from ..runs.loading import _control
    from ..runs.folder import read_json, save_state
    from ..runs.replay import solver_and_path

    path = os.path.join(mdir, "probes", f"{int(index):05d}_f{float(fraction):g}.npz")
    if os.path.exists(path):
        return path
    run_dir, method = os.path.split(os.path.normpath(mdir))
    solver, cfg = solver_and_path(read_json(os.path.join(run_dir, "config.json")), method)
    ss, ds = load_state(materialize(mdir, int(index)))
    probe = replace(ds, phase="compression", step_fraction=float(fraction))
    nxt, rec = solver.step(ss, _control(cfg, probe, ss, getattr(solver, "drift_tolerance", solver.tolerance)))
    if not rec.converged:
        return None
    os.makedirs(os.path.dirname(path), exist_ok=True)
    save_state(path, nxt, replace(probe, index=ds.index + 1), rec)
    return path


def run_friction_coefficient(run_dir: str) -> float | None:
    """tan(phi_mu) of a Hertz-Mindlin run, from its ``config.json``; None if bonded."""
    law = _run_config(run_dir).get("law", {})
    if law.get("name") == "hertz-mindlin":
        return float(np.tan(np.radians(float(law["friction_angle"]))))
    return None


def initial_moduli(run_dir: str) -> dict | None:
    """Initial moduli of a run's start state by both methods (Table 3), with
    ``(US - sim)/sim``; written to ``RUN_DIR/initial_moduli.json``.  None when the run
    has no stored start state or no law in its ``config.json``."""
    from ..laws import make_law
    from ..hypotheses.simulation import simulation_moduli
    from ..hypotheses.uniform_strain import uniform_strain_moduli

    starts = [os.path.join(run_dir, m, "increments", "00000.npz") for m in sorted(os.listdir(run_dir))]
    starts = [p for p in starts if os.path.exists(p)]
    law_cfg = dict(_run_config(run_dir).get("law", {}))
    if not starts or "name" not in law_cfg:
        return None
    law = make_law(law_cfg.pop("name"), **law_cfg)
    ss, _ = load_state(starts[0])
    us = uniform_strain_moduli(ss.packing, ss.contacts, ss.contact_state, law).moduli
    sim = simulation_moduli(ss.packing, ss.contacts, ss.contact_state, law).moduli
    out = {"uniform-strain": us, "simulation": sim,
           "relative_difference": {k: (us[k] - sim[k]) / sim[k] for k in us}}
    with open(os.path.join(run_dir, "initial_moduli.json"), "w", encoding="utf-8") as fh:
        json.dump(out, fh, indent=1)
    return out


def unfinished(run_dir: str) -> dict[str, str]:
    """The methods of a run whose path has not ended, each with a one-line note."""
    found, missing = _methods(run_dir)
    out = {}
    for method in found:
        mdir = os.path.join(run_dir, method)
        if method_finished(mdir) is None:
            rows = _history(mdir)
            out[method] = (f"unfinished (stopped at increment {rows[-1]['increment']}; resume it with granmech "
                           "run CONFIG --resume): stage 4, the end of the path, is left out")
    for method in missing:
        out[method] = ("its increments folder is missing (deleted?): run it again with --overwrite"
                       if os.path.isdir(os.path.join(run_dir, method)) else
                       "not started (the run stopped before it; resume it with granmech run CONFIG --resume)")
    return out


def analyze_run(run_dir: str, ratios: dict[int, float] | None = None, probes: bool = True) -> dict:
    """Write the tables and stage summaries of every method of a run (and its initial
    moduli, :func:`initial_moduli`); return the summaries by method.

    The stages are defined once for the run: ``ratios`` ({stage: stress ratio}, e.g.
    those of the frictional case of the same packing, for its bonded comparison), or
    read off the simulation's curve (:func:`stage_ratios`; the first method's where
    there is no simulation).  Every method then has its stages at those stress ratios
    (:func:`stage_increments`); ``RUN_DIR/stages.json`` records them.  Each stage's
    incremental fields are those of a probe increment from its state
    (:func:`probe_field`; ``probes=False``: the stage's own increment)."""
    if not os.path.isdir(run_dir):
        raise GranmechError(f"no such run folder: {run_dir}")
    with folder_lock(run_dir, "run"):  # (it writes: not while a run or another analysis does)
        return _analyze_locked(run_dir, ratios, probes)


def _analyze_locked(run_dir: str, ratios: dict[int, float] | None, probes: bool) -> dict:
    """:func:`analyze_run`, with the run folder locked."""
    mu = run_friction_coefficient(run_dir)
    methods, _ = _methods(run_dir)
    if not methods:
        raise GranmechError(f"{os.path.normpath(run_dir)} is not a granmech run folder (no <method>/increments): "
                            "give the output folder of granmech run")
    if ratios is None:
        reference = "simulation" if "simulation" in methods else methods[0]
        ref_dir = os.path.join(run_dir, reference)
        ratios = stage_ratios(_history(ref_dir), method_finished(ref_dir) is not None)
        source = f"read off the {reference} curve of this run"
    else:
        ratios = {int(k): float(v) for k, v in ratios.items()}
        source = "given"
    with open(os.path.join(run_dir, "stages.json"), "w", encoding="utf-8") as fh:
        json.dump({"stress_ratios": {str(k): v for k, v in ratios.items()}, "source": source,
                   "definition": "1: the isotropic state; 3: the stress ratio at the onset of dilation; 2: midway "
                                 f"between 1 and 3; 4: {STAGE4_FRACTION:g} of the stress ratio at failure (see "
                                 "run_analysis.stage_ratios); every stage's fields: a probe increment of "
                                 f"{PROBE_FRACTION:g} of the load increment from its state (run_analysis.probe_field)"},
                  fh, indent=1)
    result = {}
    for method in methods:
        mdir = os.path.join(run_dir, method)
        rows = _history(mdir)
        d = 3 if "stress_zz" in rows[0] else 2
        axial = "zz" if d == 3 else "yy"
        sliding, lost = contact_evolution(mdir, rows)
        with open(os.path.join(mdir, "stress_strain.csv"), "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(["increment", "axial_strain", "stress_ratio", "volumetric_strain",
                             "sliding_fraction", "lost_fraction"])
            for r, s_, l_ in zip(rows, sliding, lost):
                writer.writerow([r["increment"], r[f"strain_{axial}"], r["stress_ratio"], r["volumetric_strain"],
                                 repr(float(s_)), repr(float(l_))])
        stages = stage_increments(rows, ratios)
        if method_finished(mdir) is None:
            stages.pop(4, None)  # the last increment of an unfinished run is not the end of its path
        last = int(rows[-1]["increment"])
        summary = {}
        for stage, index in stages.items():
            # the fields of every stage: the probe increment from its state (PROBE_FRACTION);
            # where it does not converge, the stage's own increment (stage 1: the first
            # deviatoric one, its state the isotropic start)
            probe = probe_field(mdir, index) if probes else None
            field = index + 1 if stage == 1 and index < last else index
            item = {"increment": index, "field_increment": field, "target_stress_ratio": ratios[stage]}
            if probe is not None:
                item["probe"] = os.path.relpath(probe, mdir)
                item["probe_fraction"] = PROBE_FRACTION
            summary[str(stage)] = {**item, **stage_summary(materialize(mdir, index), mu,
                                                           probe or materialize(mdir, field))}
        with open(os.path.join(mdir, "stages.json"), "w", encoding="utf-8") as fh:
            json.dump(summary, fh, indent=1)
        result[method] = summary
    initial_moduli(run_dir)
    return result
