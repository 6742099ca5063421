"""The paper's study from one command: ``granmech reproduce [--quick] --out DIR``.

Packings A and B (disks) and C (spheres) of Table 1, each with bonded and with
frictional (Hertz-Mindlin) contacts (Table 2), are generated at their confining stress
and loaded in biaxial (2D) or triaxial (3D) compression by both methods: bonded to a
stress ratio of 4 (3 in 3D), frictional until the packing fails.  Then every analysis
of the paper is run, every figure drawn, and one self-contained ``report.html`` puts
them in the paper's order beside the paper's own numbers and claims, each claim with
our measured figure and a plain verdict.

Output folder::

    DIR/report.html            the report (figures embedded)
    DIR/table1_packings.csv    Table 1: paper and granmech
    DIR/table3_moduli.csv      Table 3 (packing C) and the initial moduli of every case
    DIR/claims.csv             each claim, the measured figure, the verdict
    DIR/hypotheses_moduli.csv  "Beyond the paper": the initial moduli of every hypothesis
                               (granmech.hypotheses.registry) per case and on two more
                               packings (glass beads; YADE's 100 spheres)
    DIR/summary.json           everything above as data
    DIR/packings/<case>.npz    the generated packings
    DIR/runs/<case>/           the runs (see :mod:`granmech.runs.runner`), with stress_strain.csv
                               and stages.json per method (:mod:`granmech.study.run_analysis`)
    DIR/figures/<case>/        every figure as PNG and SVG with the CSV behind it
    DIR/figures/beyond/        the hypotheses' moduli relative to the simulation's

``--quick`` takes coarser load increments (the same packings); ``particles``
(``--particles 1000``: the claims at a representative size, about 18 minutes here)
replaces the number of particles of every preset (at least
:data:`granmech.generation.presets.STUDY_MIN_PARTICLES`: 16 disks, 40 spheres); :func:`reproduce_sizes` (``--sizes
paper,1000``) runs the study at several sizes and puts each claim's verdicts side by
side (``DIR/report.html``, ``sizes.csv``, ``sizes.json``; one folder per size);
:mod:`granmech.ensembles.seeds` (``--seeds 0-7``) runs the study once per seed and judges each
claim over the seeds, and (``--paper-z``) at the paper's coordination number.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import require
from ..generation.presets import STUDY_MIN_PARTICLES
from .measurements import CLAIM_FIELDS, KS_VARIATION, _curve, _read_json_file, _stages, evaluate_claims, verdict_counts
from .report import TABLE1_KEYS, _stop_phrase, _table1_rows, _table3_rows, _write_csv, write_report
from .beyond import (HYPOTHESES_FIGURE, KINEMATIC_CASE, KINEMATIC_METHODS, _beyond_packings, _hypotheses_rows,
                     hypotheses_moduli, hypotheses_verdicts, kinematic_curves, kinematic_stress_ratio)


@dataclass(frozen=True)
class Case:
    """One packing with one contact law."""

    preset: str  # "A", "B", "C"
    law: str  # "bonded" | "hertz-mindlin"

    @property
    def name(self) -> str:
        return f"{self.preset}-{'bonded' if self.law == 'bonded' else 'frictional'}"


#: The frictional case of a packing runs first: its stages (stress ratios read off its
#: simulation curve) are those of the bonded case too (Fig. 10 compares them)
CASES = tuple(Case(p, law) for p in ("A", "B", "C") for law in ("hertz-mindlin", "bonded"))

#: axial strain caps of the frictional cases, by engine: (quick, full)
STRAIN_CAPS = {"newton": (0.003, 0.01), "relaxation": (0.02, 0.05)}

#: smallest fraction of a load step of the frictional cases on the relaxation engine
RELAXATION_MIN_FRACTION = 1.0 / 8.0


def _loading(case: Case, pressure: float, quick: bool, engine: str = "newton") -> dict:
    """The loading section of a case's run configuration (``engine``: the case's)."""
    if case.law == "bonded":
        top = 4.0 if case.preset != "C" else 3.0
        steps = 12 if quick else 30
        return {"confinement": pressure, "control": "stress", "increment": (top - 1.0) * pressure / steps,
                "max_stress_ratio": top, "max_axial_strain": 1.0, "max_increments": 4 * steps}
    # frictional: stress control until the packing flows (failure) or, where it keeps
    # hardening slowly through rearrangements, to an axial strain cap (Newton: 1 %, 0.3 %
    # quick; the relaxation engine, whose cost grows with the strain, not with the slip
    # events: 5 %, 2 % quick); the increment is about the paper's resolution of Fig. 2
    frac = 0.1 if quick else 0.05
    cap = STRAIN_CAPS[engine][0 if quick else 1]
    loading = {"confinement": pressure, "control": "stress", "increment": frac * pressure,
               "max_stress_ratio": 10.0, "max_axial_strain": cap, "max_increments": 1500}
    if engine == "relaxation":
        # the failure ratio to 1/8 of the load step: each try of a step the packing cannot
        # carry runs its strain to 1 % (relaxation.RUNAWAY_STRAIN) before it is halved,
        # minutes at 1000 particles, and the default 1/64 tries it seven times
        loading["min_fraction"] = RELAXATION_MIN_FRACTION
    return loading


# ---------------------------------------------------------------- packings
def _generate(case: Case, seed: int, particles: int | None, progress=None, geometry=None,
              compaction_friction: float | None = None, bonding_pressure: float | None = None):
    """The packing of a case: generated with the case's law at the preset's pressure,
    or, given ``geometry`` ((packing, contacts) of the same letter), that packing with
    the case's law -- one packing per letter, as in the paper's Table 1, loaded with
    either law (the run's confinement brings it to the pressure under its own law).

    ``compaction_friction`` (deg): compact with Hertz-Mindlin contacts of this friction
    angle instead (0: frictionless) -- the protocol that sets the coordination number
    of a sphere packing (docs/conventions.md, "At the paper's Z"); a frictional
    compaction's tangential forces, inside a cone no wider than the case's, are kept.
    ``bonding_pressure`` (a factor of the preset's pressure, >= 1): a bonded case's own
    packing, compacted with its bonded springs at that multiple of the pressure -- the
    bonds (cement) formed under a pre-stress, which sets the bonded network's
    coordination number; the run's confinement then brings it to the preset's pressure
    (the bonds carry tension where they must)."""
    from ..contacts import detect_contacts
    from ..generation.compaction import generate_packing
    from ..laws import make_law
    from ..packing import Packing
    from ..generation.presets import get_preset
    from .report_info import packing_info

    pre = get_preset(case.preset)
    if particles is not None:  # (the fewest that generate at every seed tried)
        pre = replace(pre, n_particles=max(int(particles), STUDY_MIN_PARTICLES[pre.dim]))
    law = make_law(case.law, **pre.law_parameters(case.law))
    res = None
    if geometry is None:
        radii = pre.radii(seed)
        maker = pre.geometry_law() if pre.protocol == "frictional" else law
        protocol = pre.protocol
        pressure = pre.pressure
        if bonding_pressure is not None:
            require(case.law == "bonded" and 1.0 <= bonding_pressure <= 20.0,
                    f"a bonding pressure is a factor in [1, 20] of a bonded case's pressure, got {bonding_pressure}")
            maker, protocol, pressure = law, "frictionless", pre.pressure * float(bonding_pressure)
        if compaction_friction is not None:
            require(0.0 <= compaction_friction <= 45.0,
                    f"compaction friction must be within [0, 45] deg, got {compaction_friction}")
            protocol = "frictional" if compaction_friction > 0 else "frictionless"
            maker = make_law("hertz-mindlin", **{**pre.law_parameters("hertz-mindlin"),
                                                 "friction_angle": float(compaction_friction or pre.friction_angle)})
        res = generate_packing(pre.n_particles, pre.dim, radii, maker, pressure, seed=seed,
                               initial_fraction=pre.initial_fraction, protocol=protocol)
        pk = res.packing
        pk = Packing.create(pk.positions, pk.radii, pk.cell, pk.periodic, pk.origin, wrap=True)
        contacts = detect_contacts(pk)
        narrower = (compaction_friction is not None and case.law != "bonded"
                    and compaction_friction <= pre.friction_angle)
        if maker != law and not narrower:
            res = None
    else:
        pk, contacts = geometry
    if res is not None:  # the generated state, tangential forces included
        from ..generation.compaction import carry_state

        state = carry_state(law, contacts, pk.radii, res)
        if compaction_friction is not None and compaction_friction < pre.friction_angle:
            # a force on the narrower compaction cone lies inside the case's: it sticks
            from ..laws.base import ContactState

            state = ContactState(state.normal_force, state.tangential_force, np.zeros_like(state.sliding),
                                 state.lost, state.moment)
    else:
        state = law.initial_state(contacts, pk.radii)
    from ..order import packing_order

    info = packing_info(pk, contacts, state)
    info["order"] = packing_order(pk, contacts.subset(~state.lost))
    info["protocol"] = pre.protocol if compaction_friction is None else (
        f"compaction friction {compaction_friction:g} deg" if compaction_friction > 0 else "frictionless")
    if bonding_pressure is not None:
        info["protocol"] = f"bonded at {bonding_pressure:g} x the pressure"
    return pre, law, pk, contacts, state, info


def isotropic_info(run_dir: str, method: str = "simulation") -> dict:
    """:func:`granmech.study.report_info.packing_info` of a run's isotropic state: its stage 1
    (the end of the confinement, ``<method>/stages.json``)."""
    from .report_info import packing_info
    from ..runs.folder import load_state
    from ..runs.replay import materialize

    mdir = os.path.join(run_dir, method)
    index = int(_stages(run_dir, method)["1"]["increment"])
    ss, _ = load_state(materialize(mdir, index))
    return packing_info(ss.packing, ss.contacts, ss.contact_state)


def _moduli(pk, contacts, state, law) -> dict:
    from ..hypotheses.simulation import simulation_moduli
    from ..hypotheses.uniform_strain import uniform_strain_moduli

    us = uniform_strain_moduli(pk, contacts, state, law).moduli
    sim = simulation_moduli(pk, contacts, state, law).moduli
    return {"uniform-strain": us, "simulation": sim}


# ---------------------------------------------------------------- driver
def _check_kept_packing(path: str, pk) -> None:
    """A resumed study's packing, generated again, must be the one its finished case
    used (generation is deterministic for a seed, with one BLAS thread): else the
    kept case and the rest of the study would not belong together."""
    from ..errors import GranmechError
    from ..io import read_packing

    try:
        stored = read_packing(path).packing
    except GranmechError as exc:
        raise GranmechError(f"--resume: the study's packing {os.path.normpath(path)} cannot be read ({exc}): use "
                            "--overwrite to start again") from None
    if stored.positions.shape != pk.positions.shape or not (
            np.array_equal(stored.positions, pk.positions) and np.array_equal(stored.radii, pk.radii)):
        raise GranmechError(f"--resume: the packing generated again differs from the one the study kept "
                            f"({os.path.normpath(path)}: another version or environment made it); use --overwrite "
                            "to start again")


def _kept_figures(folder: str) -> list[str]:
    """The figure files a finished case wrote (a resume keeps them)."""
    if not os.path.isdir(folder):
        return []
    return sorted(os.path.join(folder, f) for f in os.listdir(folder))


def _run_case(case_name: str, k: int, n: int, config_dict: dict, say, frac: float):
    from ..runs.config import config_from_dict
    from ..runs.runner import run

    def run_progress(message, fraction=None):
        say(f"[{k + 1}/{n}] {case_name}: {message}", frac + (fraction or 0.0) / n)

    return run(config_from_dict(config_dict), progress=run_progress, overwrite=True)


def _run_rows(case_name: str, run_dir: str, statuses: dict, loading: dict, seconds: float,
              methods=("simulation", "uniform-strain")) -> list[list]:
    rows = []
    for method in methods:
        curve = _curve(run_dir, method)
        rows.append([case_name, method, statuses[method], len(curve["stress_ratio"]),
                     float(curve["stress_ratio"].max()), float(100 * curve["axial_strain"][-1]), seconds,
                     _stop_phrase(case_name, method, statuses[method], loading)])
    return rows


#: ``reproduce --engine`` choices: ``auto`` picks per case (:func:`case_engine`)
ENGINE_CHOICES = ("auto", "newton", "relaxation")


def case_engine(case: Case, engine: str = "auto") -> str:
    """The engine of a case's simulation method.

    ``auto``: Newton (the paper's static method, exact equilibrium at every increment)
    for the bonded cases, whose paths are smooth; the relaxation engine for the
    frictional ones, whose random loose packings (Z ~ 3 for A) Newton cannot carry
    past the first load steps: its rearrangement search finds no equilibrium after a
    slip event where the relaxation engine follows the quasi-static path
    (docs/conventions.md, "The study").  Any other value is used for every case.
    """
    if engine == "auto":
        return "newton" if case.law == "bonded" else "relaxation"
    return engine


#: What a study writes at the top of its folder (``--overwrite`` removes these only)
STUDY_FILES = ("packings", "runs", "figures", "summary.json", "report.html", "table1_packings.csv",
               "table3_moduli.csv", "claims.csv", "hypotheses_moduli.csv")


def reproduce(out: str, quick: bool = False, particles: int | None = None, seed: int = 0,
              cases=CASES, progress=None, engine: str = "auto", load_step_scale: float = 1.0,
              compaction_friction: dict | None = None, beyond: bool = True,
              bonding_pressure: dict | None = None, resume: bool = False, overwrite: bool = False) -> dict:
    """Run the whole study into ``out``; returns the summary (also ``summary.json``).

    ``load_step_scale`` multiplies every case's load increment: a round-off probe (e.g.
    ``1 + 1e-13``) of how much the verdicts hang on how the load steps land.
    ``compaction_friction``: {preset letter: friction angle (deg) of its compaction}
    (:func:`_generate`); ``bonding_pressure``: {preset letter: factor} for its bonded
    case's own packing (:func:`_generate`); ``beyond=False`` leaves out the hypotheses'
    extra packings.

    ``engine``: of the cases' simulation method (``"auto"``: per case, see
    :func:`case_engine`; ``"newton"``, the paper's static method, or ``"relaxation"``
    for every case; the uniform strain model is exact either way); the report says
    which produced each curve.

    Besides ``cases``, bonded packing A is run again with K_s = K_n
    (:data:`KS_VARIATION`; ``runs/A-bonded-ks1``) for the paper's "other values of K_s"
    (when A-bonded is among the cases).

    The folder's contract is a run's (:mod:`granmech.runtime.folders`): a folder of other files
    is refused; one that holds a study is refused unless ``resume`` continues it (with
    the same settings; every finished case is kept as it is, bit for bit, and only the
    others computed) or ``overwrite`` replaces it.  The folder is locked while the
    study works (:func:`granmech.runtime.locking.folder_lock`)."""
    from ..version import __version__
    from ..runtime.folders import claim
    from ..runtime.locking import folder_lock

    require(particles is None or particles >= min(STUDY_MIN_PARTICLES.values()),
            f"--particles must be at least {min(STUDY_MIN_PARTICLES.values())}")
    require(math.isfinite(load_step_scale) and 0.5 <= load_step_scale <= 2.0,
            f"load_step_scale must be within [0.5, 2], got {load_step_scale}")
    require(engine in ENGINE_CHOICES, f"unknown engine {engine!r}; use one of {', '.join(ENGINE_CHOICES)}")
    settings = {"quick": bool(quick), "particles": particles, "seed": int(seed), "engine": engine,
                "load_step_scale": float(load_step_scale), "cases": [[c.preset, c.law] for c in cases],
                "compaction_friction": compaction_friction, "bonding_pressure": bonding_pressure,
                "beyond": bool(beyond), "version": __version__}
    with folder_lock(out, "study"):
        claim(out, "study", json.loads(json.dumps(settings)), STUDY_FILES, resume=resume, overwrite=overwrite)
        return _study(out, quick, particles, seed, cases, progress, engine, load_step_scale, compaction_friction,
                      beyond, bonding_pressure)


@dataclass
class _Tally:
    """What the study gathers case by case: the parts of its summary and report."""

    infos: dict = field(default_factory=dict)
    moduli: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)
    ks_runs: dict = field(default_factory=dict)
    engines: dict = field(default_factory=dict)
    hypotheses: dict = field(default_factory=dict)  # "Beyond the paper": every hypothesis's initial moduli
    run_rows: list = field(default_factory=list)
    t_hypotheses: float = 0.0
    geometries: dict = field(default_factory=dict)  # one packing per letter: its first case generates it
    kinematic: dict | None = None  # the kinematic hypotheses' curves on packing A frictional
    slot: int = 0  # the runs started so far (the progress fraction)
    n: int = 1  # the runs in all


def _study(out: str, quick: bool, particles: int | None, seed: int, cases, progress, engine: str,
           load_step_scale: float, compaction_friction: dict | None, beyond: bool,
           bonding_pressure: dict | None) -> dict:
    """:func:`reproduce` in its claimed, locked folder."""
    say = progress or (lambda message, fraction=None: None)
    t0 = time.time()
    for sub in ("packings", "runs", "figures"):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    names = [c.name for c in cases]
    st = _Tally(n=len(cases) + ("A-bonded" in names) + (KINEMATIC_CASE in names))
    for case in cases:
        _study_case(out, case, st, quick, particles, seed, engine, load_step_scale,
                    (compaction_friction or {}).get(case.preset),
                    (bonding_pressure or {}).get(case.preset) if case.law == "bonded" else None, say)
    extra_info = _study_beyond(out, st, particles, seed, beyond, say)
    say("claims, tables and report", 1.0)
    return _study_summary(out, st, t0, quick, particles, seed, engine, load_step_scale, extra_info)


def _study_case(out: str, case: Case, st: _Tally, quick: bool, particles, seed: int, engine: str,
                load_step_scale: float, compaction_friction, bonding, say) -> None:
    """One case of the study: its packing, moduli, runs, analyses and figures (kept as
    they are where a resume finds the case finished)."""
    from ..io import write_packing
    from ..runtime.folders import finished, mark_finished
    from .run_analysis import analyze_run
    from .run_figures import plot_run

    k, st.slot = st.slot, st.slot + 1
    n, frac = st.n, k / st.n
    t_case = time.time()
    done = finished(out, case.name)  # (a resume: the case is kept as it is)
    say(f"[{k + 1}/{n}] {case.name}: " + ("finished before: kept" if done is not None else
                                            "the packing of " + case.preset if case.preset in st.geometries
                                            else "generating the packing"), frac)
    pre, law, pk, contacts, state, info = _generate(
        case, seed, particles, geometry=None if bonding is not None else st.geometries.get(case.preset),
        compaction_friction=compaction_friction, bonding_pressure=bonding)
    if bonding is None:
        st.geometries.setdefault(case.preset, (pk, contacts))
    st.infos[case.name] = info
    pfile = os.path.join(out, "packings", f"{case.name}.npz")
    if done is None:
        write_packing(pfile, pk, contacts, state, {"law": {"name": law.name, **pre.law_parameters(case.law)}})
    else:
        _check_kept_packing(pfile, pk)
    st.moduli[case.name] = _moduli(pk, contacts, state, law)
    t_h = time.time()
    st.hypotheses[case.name] = hypotheses_moduli(pk, contacts, state, law)
    st.t_hypotheses += time.time() - t_h
    run_dir = os.path.join(out, "runs", case.name)
    loading = _loading(case, pre.pressure, quick, case_engine(case, engine))
    loading["increment"] *= float(load_step_scale)
    config = {"packing": {"file": os.path.abspath(pfile)},
              "law": {"name": case.law, **pre.law_parameters(case.law)},
              "loading": loading,
              "solver": {"methods": ["simulation", "uniform-strain"], "engine": case_engine(case, engine)},
              "output": {"folder": os.path.abspath(run_dir)}}
    if case_engine(case, engine) == "relaxation":
        # every increment kept: the stage analyses would otherwise recompute a stage's
        # increment from the checkpoint before it, up to 24 relaxed increments
        config["output"]["checkpoint_every"] = 1
    friction_case = os.path.join(out, "runs", f"{case.preset}-frictional", "stages.json")
    ratios = None
    if case.law == "bonded" and os.path.exists(friction_case):
        ratios = _read_json_file(friction_case)["stress_ratios"]
    case_rows = []
    if done is None:
        statuses = _run_case(case.name, k, n, config, say, frac)
        analyze_run(run_dir, ratios=ratios)
        case_rows += _run_rows(case.name, run_dir, statuses, loading, time.time() - t_case)
        written = plot_run(run_dir, os.path.join(out, "figures", case.name))
    else:
        statuses = done["statuses"]
        written = _kept_figures(os.path.join(out, "figures", case.name))
    if case.law == "bonded":
        # Table 1's row of a bonded case: the isotropic state its tests start from (the
        # run's own confinement under the bonded law), not the geometry before it
        st.infos[case.name] = {**isotropic_info(run_dir), "order": info["order"], "protocol": info["protocol"]}
    st.runs[case.name] = run_dir
    st.engines[case.name] = case_engine(case, engine)
    st.figures[case.name] = {os.path.splitext(os.path.basename(f))[0]: f for f in written if f.endswith(".png")}
    hyp_statuses = {}
    if case.name == KINEMATIC_CASE:
        hyp_statuses = _kinematic_runs(out, case, st, done, config, loading, run_dir, statuses, pre.dim, say,
                                       case_rows)
    if case.name == "A-bonded":
        _ks_run(out, case, st, done, config, loading, ratios, pre, case_engine(case, engine), say, case_rows)
    if done is None:  # (the case, its figures and its extra runs are all written: kept by a resume)
        mark_finished(out, case.name, {"statuses": statuses, "hypotheses_statuses": hyp_statuses,
                                       "run_rows": case_rows})
    else:
        case_rows = done["run_rows"]
    st.run_rows += case_rows


def _kinematic_runs(out: str, case: Case, st: _Tally, done, config: dict, loading: dict, run_dir: str,
                    statuses: dict, dim: int, say, case_rows: list) -> dict:
    """The kinematic hypotheses' paths on the case's packing and loading, to a little past
    the simulation's failure (they harden on without a peak); returns their statuses."""
    from .run_analysis import analyze_run

    t_case = time.time()
    k, st.slot = st.slot, st.slot + 1
    n = st.n
    name = f"{case.name}-hypotheses"
    hyp_dir = os.path.join(out, "runs", name)
    curves = {m: _curve(run_dir, m) for m in ("simulation", "uniform-strain")}
    if done is None:
        say(f"[{k + 1}/{n}] {name}: the kinematic hypotheses particle and pair", k / n)
        top = kinematic_stress_ratio(float(curves["simulation"]["stress_ratio"].max()))
        config = {**config, "loading": {**loading, "max_stress_ratio": top},
                  "solver": {"methods": list(KINEMATIC_METHODS), "engine": "newton"},
                  "output": {"folder": os.path.abspath(hyp_dir)}}
        hyp_statuses = _run_case(name, k, n, config, say, k / n)
        analyze_run(hyp_dir, ratios=_read_json_file(os.path.join(run_dir, "stages.json"))["stress_ratios"])
        case_rows += _run_rows(name, hyp_dir, hyp_statuses, config["loading"], time.time() - t_case,
                               KINEMATIC_METHODS)
    else:
        hyp_statuses = done["hypotheses_statuses"]
    curves.update({m: _curve(hyp_dir, m) for m in KINEMATIC_METHODS})
    st.kinematic = kinematic_curves(curves, {**statuses, **hyp_statuses})
    if done is None:
        from .figures import fig_kinematic_curves

        fig_kinematic_curves(curves, os.path.join(out, "figures", "beyond"), dim=dim,
                             failed=statuses["simulation"].startswith("failure"))
    return hyp_statuses


def _ks_run(out: str, case: Case, st: _Tally, done, config: dict, loading: dict, ratios, pre, engine: str, say,
            case_rows: list) -> None:
    """The bonded packing A again with K_s = K_n ("other values of K_s ranging from 0.5K_n
    to K_n")."""
    from .run_analysis import analyze_run

    t_case = time.time()
    k, st.slot = st.slot, st.slot + 1
    n = st.n
    name = f"A-bonded-ks{KS_VARIATION:g}"
    ks_dir = os.path.join(out, "runs", name)
    if done is None:
        say(f"[{k + 1}/{n}] {name}: the bonded packing A with K_s = {KS_VARIATION:g} K_n", k / n)
        law_ks = {**pre.law_parameters(case.law), "ks": KS_VARIATION * pre.law_parameters(case.law)["kn"]}
        config = {**config, "law": {"name": case.law, **law_ks}, "output": {"folder": os.path.abspath(ks_dir)}}
        ks_statuses = _run_case(name, k, n, config, say, k / n)
        analyze_run(ks_dir, ratios=ratios)
        case_rows += _run_rows(name, ks_dir, ks_statuses, loading, time.time() - t_case)
    st.ks_runs[KS_VARIATION] = ks_dir
    st.engines[name] = engine


def _study_beyond(out: str, st: _Tally, particles, seed: int, beyond: bool, say) -> dict:
    """"Beyond the paper": the hypotheses' moduli on two more packings, their table and
    figure; returns those packings' Table 1 quantities."""
    from .figures import fig_hypotheses

    t_h = time.time()
    extra, extra_info = _beyond_packings(particles, seed, say) if beyond else ({}, {})
    st.hypotheses.update(extra)
    _write_csv(os.path.join(out, "hypotheses_moduli.csv"),
               ["case", "method", "modulus", "value_Pa", "relative_difference_to_simulation", "error"],
               _hypotheses_rows(st.hypotheses))
    labels = {k: f"{k} ({i['n_particles']} spheres)" for k, i in extra_info.items()}
    shown = {labels.get(k, k): st.hypotheses[k] for k in HYPOTHESES_FIGURE if k in st.hypotheses}
    if shown:  # (a study of some cases only may have none of the figure's)
        fig_hypotheses(shown, os.path.join(out, "figures", "beyond"))
    st.t_hypotheses += time.time() - t_h
    return extra_info


def _study_summary(out: str, st: _Tally, t0: float, quick: bool, particles, seed: int, engine: str,
                   load_step_scale: float, extra_info: dict) -> dict:
    """The claims, the tables, ``summary.json`` and the report of a study."""
    from ..version import __version__
    from .claims.statements import table3_relative_differences

    claims = evaluate_claims(st.runs, st.moduli, st.infos, st.ks_runs)
    table1 = _table1_rows(st.infos)
    table3 = _table3_rows(st.moduli)
    _write_csv(os.path.join(out, "table1_packings.csv"),
               ["packing", "source", "diameter_m", *TABLE1_KEYS, "rattlers", "mean_stress_Pa"], table1)
    _write_csv(os.path.join(out, "table3_moduli.csv"),
               ["case", "modulus", "paper_uniform_strain_Pa", "paper_simulation_Pa", "uniform_strain_Pa",
                "simulation_Pa", "relative_difference", "paper_relative_difference"], table3)
    _write_csv(os.path.join(out, "claims.csv"), list(CLAIM_FIELDS), [[c[f] for f in CLAIM_FIELDS] for c in claims])
    friction_case = Case("A", "hertz-mindlin")
    probe = _loading(friction_case, 1.0, quick, case_engine(friction_case, engine))
    limits = {"quick": quick, "particles": particles,
              "bonded_steps": round(3.0 / _loading(Case("A", "bonded"), 1.0, quick)["increment"]),
              "frictional_increment": probe["increment"], "max_stress_ratio": probe["max_stress_ratio"],
              "max_axial_strain": probe["max_axial_strain"], "generation": "see docs/conventions.md, Packings"}
    summary = {"mode": "quick" if quick else "full", "seconds": time.time() - t0, "version": __version__,
               "load_step_scale": float(load_step_scale),
               "engine": engine, "engines": st.engines,
               "date": time.strftime("%Y-%m-%d %H:%M:%S"), "particles": particles, "seed": seed,
               "table1": table1, "table3": table3, "table3_paper_relative": table3_relative_differences(),
               "claims": claims, "verdict_counts": verdict_counts(claims), "runs": st.run_rows, "limits": limits,
               "moduli": st.moduli, "packings": st.infos,
               "hypotheses": st.hypotheses, "hypotheses_packings": extra_info, "hypotheses_seconds": st.t_hypotheses,
               "hypotheses_verdicts": hypotheses_verdicts(st.hypotheses), "kinematic_curves": st.kinematic}
    with open(os.path.join(out, "summary.json"), "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1, default=float)
    summary["report"] = write_report(out, summary, st.figures)
    return summary
