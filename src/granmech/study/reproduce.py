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

import base64
import html
import json
import math
import os
import re
import time
from dataclasses import dataclass, replace

import numpy as np

from ..analysis import rising_branch
from .claims.statements import PAPER as _PAPER
from ..errors import require
from ..generation.presets import STUDY_MIN_PARTICLES, STUDY_MIN_SIZES

#: the paper's Table 3 (packing C, frictional contacts) in Pa: (uniform strain,
#: simulation), from :data:`granmech.study.claims.statements.PAPER` (printed in kPa)
PAPER_TABLE3 = {k: (1e3 * us, 1e3 * sim) for k, (us, sim) in _PAPER["table3"].items()}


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
    from ..runs.runner import load_state, materialize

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


# ---------------------------------------------------------------- reading runs
def _curve(run_dir: str, method: str):
    """The stress-strain table of one method of a run (columns as arrays)."""
    from .run_analysis import read_stress_strain

    return read_stress_strain(os.path.join(run_dir, method))


def _stages(run_dir: str, method: str) -> dict:
    return _read_json_file(os.path.join(run_dir, method, "stages.json"))


def strain_difference(ratio_a, strain_a, ratio_b, strain_b, low: float = 1.05):
    """Relative difference of the axial strains of two curves at common stress ratios.

    Both curves are interpolated at the stress ratios of curve b's increments between
    ``low`` and the largest ratio both reach (curves must rise monotonically there).

    Returns
    -------
    levels, difference : ndarray
        The stress ratios and ``(strain_a - strain_b) / strain_b`` at them.
    """
    # the monotone (pre-peak) branches; the levels are b's own ratios there
    ra, ea = rising_branch(ratio_a, strain_a)
    rb, eb, levels = rising_branch(ratio_b, strain_b, ratio_b)
    top = min(ra[-1], rb[-1])
    levels = levels[(levels >= low) & (levels <= top)]
    if levels.size == 0:
        return levels, levels
    ia = np.interp(levels, ra, ea)
    ib = np.interp(levels, rb, eb)
    with np.errstate(divide="ignore", invalid="ignore"):
        diff = (ia - ib) / ib
    ok = np.isfinite(diff)
    return levels[ok], diff[ok]


# ---------------------------------------------------------------- claims
#: The claims table's groups, in the paper's order (keys of :data:`granmech.study.claims.ALL_CLAIMS`
#: and :data:`granmech.study.claims.PAPER_CHECKS`; a key in none goes to the last group)
CLAIM_GROUPS = (
    ("Stress-strain curves and initial moduli (Figs. 2, 3a; Table 3)",
     ("bonded_within_10pct", "frictional_low_high_A", "frictional_low_high_B", "frictional_low_high_C",
      "table3_within_10pct", "table3_absolute", "sliding_at_ratio_1p5", "sliding_and_lost_increase")),
    ("Packings and contact laws (Tables 1, 2)", ("coordination_number_A", "ks_range_similar")),
    ("Fabric and displacement field (Figs. 3b-5)",
     ("minor_direction_contacts_disappear", "stress_axis_material_axis", "fit_good_stage2_worse_3_4",
      "zeta_std_increases", "zeta_mean_near_zero", "bonded_displacement_linear")),
    ("Particle rotations (Fig. 6)",
     ("rotation_mean_near_zero", "rotation_std_increases", "bonded_rotation_negligible")),
    ("Stress in the packing (Eqs. 20-22, Fig. 7)",
     ("particle_stress_mean_equals_stress", "lambda_spread_increases", "particle_shear_with_zero_mean",
      "particle_shear_grows")),
    ("Contact forces (Figs. 9, 10)",
     ("rho_similar_more_scatter_in_simulation", "sliding_orientation_ranges", "bonded_rho_exceeds_one",
      "bonded_rho_less_scatter")),
    ("Other packings", ("other_packings_similar",)),
    ("The paper's own tables (checked on the printed numbers, no run)",
     ("table1_contacts_consistent", "hertz_mindlin_ks_range", "bonded_ks_half_kn")),
)

#: The fields of a claim record (claims.csv's columns, summary.json's keys)
CLAIM_FIELDS = ("group", "key", "where", "quote", "packing", "measured", "rule", "verdict", "note", "figure",
                "threshold")

#: K_s/K_n of the extra bonded run of packing A (the paper: "Other values of K_s ranging
#: from 0.5K_n to K_n [...] give similar results"); Table 2's own is 8.8/17.5 = 0.503
KS_VARIATION = 1.0


def _group_of(key: str) -> str:
    for title, keys in CLAIM_GROUPS:
        if key in keys:
            return title
    return CLAIM_GROUPS[-1][0]


def _read_json_file(path: str):
    """A JSON file of a run folder, with one-line errors (:func:`granmech.runs.runner._read_json`)."""
    from ..runs.runner import _read_json

    return _read_json(path)


def _stage_states(run_dir: str, method: str):
    """(stage, SystemState) of every stage in ``<method>/stages.json`` (state of the
    stage's increment, the file recomputed from its checkpoint if not kept)."""
    from ..runs.runner import load_state, materialize

    mdir = os.path.join(run_dir, method)
    for stage, item in sorted(_stages(run_dir, method).items()):
        ss, _ = load_state(materialize(mdir, int(item["increment"])))
        yield stage, ss


def _contact_data(ss, friction_coefficient) -> dict:
    """Per contact at one state: rho (Eq. 23; NaN where lost), the normal's angle
    atan2(n_y, n_x) (rad) and the sliding flags of the force-carrying contacts."""
    from ..analysis import contact_force_ratio

    cs, st = ss.contacts, ss.contact_state
    rho = contact_force_ratio(cs.normal, st.normal_force, st.tangential_force, friction_coefficient)
    return {"rho": rho, "angle": np.arctan2(cs.normal[:, 1], cs.normal[:, 0]),
            "sliding": np.asarray(st.sliding, dtype=bool) & ~np.asarray(st.lost, dtype=bool)}


def _particle_stress_average(ss) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 21's volume-weighted mean of the particle stresses (Eq. 20) and Eq. 13's
    stress of the same contact forces, at one state (Pa)."""
    from ..mechanics.assembly import particle_stress, stress

    pk, cs, st = ss.packing, ss.contacts, ss.contact_state
    forces = st.forces(cs.normal)
    ps = particle_stress(cs, forces, pk.particle_volumes, pk.void_ratio)
    weights = pk.particle_volumes * (1.0 + pk.void_ratio)
    mean = np.einsum("n,nij->ij", weights, ps) / pk.volume
    return mean, stress(cs.branch, forces, pk.volume)


def deviatoric_curve(run_dir: str, method: str) -> dict:
    """A method's stress-strain table from the isotropic state on: the rows after its
    stage 1 (the end of the confinement, ``<method>/stages.json``), the axial strain
    measured from that state (the paper's curves start at the isotropic stress; a bonded
    packing's own confinement is not deviatoric loading)."""
    curve = _curve(run_dir, method)
    path = os.path.join(run_dir, method, "stages.json")
    start = int(_read_json_file(path).get("1", {}).get("increment", 0)) if os.path.exists(path) else 0
    rows = curve["increment"] >= start
    at = np.flatnonzero(curve["increment"] == start)
    base = float(curve["axial_strain"][at[0]]) if at.size else 0.0
    out = {k: v[rows] for k, v in curve.items()}
    out["axial_strain"] = out["axial_strain"] - base
    return out


def _curve_difference(run_dir: str) -> dict:
    us, sim = deviatoric_curve(run_dir, "uniform-strain"), deviatoric_curve(run_dir, "simulation")
    levels, diff = strain_difference(us["stress_ratio"], us["axial_strain"], sim["stress_ratio"], sim["axial_strain"])
    return {"stress_ratio": levels, "difference": diff}


def collect_measurements(runs: dict, moduli: dict, infos: dict | None = None,
                         ks_runs: dict | None = None) -> dict:
    """The ``measurements`` dict of :func:`granmech.study.claims.evaluate` from the runs.

    Parameters
    ----------
    runs : dict, case name -> run folder
        Analysed runs (``stress_strain.csv`` and ``stages.json`` per method).
    moduli : dict, case name -> {"uniform-strain": {...}, "simulation": {...}}
        The initial moduli (Pa).
    infos : dict, case name -> packing info, optional
        :func:`granmech.study.report_info.packing_info` of each case's packing.
    ks_runs : dict, K_s/K_n -> run folder of a bonded packing A, optional
        For "other values of K_s"; Table 2's own ratio is the case "A-bonded".
    """
    from .run_analysis import run_friction_coefficient

    m: dict = {"curve_differences": {}, "curves": {}, "stages": {}, "moduli": dict(moduli),
               "packing_info": dict(infos or {}), "particle_stress_average": {}, "contacts": {}}
    for name, run_dir in runs.items():
        methods = [x for x in ("simulation", "uniform-strain") if os.path.isdir(os.path.join(run_dir, x))]
        m["curves"][name] = {x: _curve(run_dir, x) for x in methods}
        m["stages"][name] = {x: _stages(run_dir, x) for x in methods}
        if len(methods) == 2:
            m["curve_differences"][name] = _curve_difference(run_dir)
        mu = run_friction_coefficient(run_dir)
        if mu is not None and name.startswith("A-"):
            m["friction_coefficient"] = mu
        m["contacts"][name] = {}
        for method in methods:
            per_stage, means, stresses = {}, [], []
            for stage, ss in _stage_states(run_dir, method):
                per_stage[stage] = _contact_data(ss, mu)
                if method == "simulation":
                    mean, sig = _particle_stress_average(ss)
                    means.append(mean)
                    stresses.append(sig)
            m["contacts"][name][method] = per_stage
            if method == "simulation" and means:
                m["particle_stress_average"][name] = {"weighted_mean": means, "stress": stresses}
    if ks_runs and "A-bonded" in m["curve_differences"]:
        variation = {}
        for ratio, run_dir in ks_runs.items():
            d = _curve_difference(run_dir)["difference"]
            if d.size:
                variation[float(ratio)] = float(np.max(np.abs(d)))
        d = m["curve_differences"]["A-bonded"]["difference"]
        if variation and d.size:
            # Table 2's 8.8/17.5 = 0.503, "0.5 K_n" in the text (claim bonded_ks_half_kn)
            variation[0.5] = float(np.max(np.abs(d)))
            m["ks_variation"] = variation
    return m


_MISSING_STAGE = re.compile(r"([ABC]-(?:bonded|frictional)).*?(simulation|uniform-strain).*?\[\\?'([1-4])\\?'\]")


def _stage_reason(runs: dict, case: str, method: str, stage: str) -> str | None:
    """Why stage ``stage`` of ``method`` in ``case`` is absent, in words (None if it is not)."""
    from ..runs.runner import method_finished

    run_dir = runs.get(case)
    if run_dir is None:
        return f"{case} was not run"
    ratios = _read_json_file(os.path.join(run_dir, "stages.json"))["stress_ratios"]
    reference = f"{case[0]}-frictional"
    if stage not in ratios:
        if stage == "3":
            return (f"stage 3 (the onset of dilation) is not defined: the simulation curve of {reference} does "
                    "not dilate (its volumetric strain does not peak before the end of the path)")
        if stage == "4":
            return f"stage 4 (failure) is not defined: the simulation of {reference} did not finish"
        return f"stage {stage} is not defined for {case}"
    if stage in _stages(run_dir, method):
        return None
    curve = _curve(run_dir, method)
    top = float(curve["stress_ratio"].max())
    status = method_finished(os.path.join(run_dir, method))
    said = status["status"] if status else "unfinished"
    if top < float(ratios[stage]) * (1 - 1e-9):
        return (f"the {method} path of {case} ends at stress ratio {top:.2f} ({said}), below stage {stage}'s "
                f"{float(ratios[stage]):.2f} (read off the simulation curve of {reference})")
    if status is None:
        return f"the {method} run of {case} is unfinished: its last increment is not stage {stage}"
    return f"stage {stage} (stress ratio {float(ratios[stage]):.2f}) not found on the {method} curve of {case}"


def _reason(note: str, runs: dict) -> str:
    """A not-tested claim's note, with the missing stage explained where one is missing."""
    hit = _MISSING_STAGE.search(note)
    if hit:
        why = _stage_reason(runs, *hit.groups())
        if why:
            return f"{why} [{note}]"
    if "ks_variation" in note:
        return f"no bonded run at another K_s/K_n [{note}]"
    if "of A-frictional and of B- or C-frictional" in note:
        for stage in ("1", "2", "3", "4"):
            why = _stage_reason(runs, "A-frictional", "simulation", stage)
            if why:
                return f"the stage claims of A-frictional, the reference, are not tested: {why} [{note}]"
    return note


def _record(c, runs: dict, source: str) -> dict:
    from .claims.statements import NOT_TESTED

    note = _reason(c.note, runs) if c.verdict == NOT_TESTED else c.note
    short = c.quote if len(c.quote) <= 90 else c.quote[:87].rsplit(" ", 1)[0] + " ..."
    return {"group": _group_of(c.key), "key": c.key, "where": c.where, "quote": c.quote, "packing": c.packing,
            "measured": c.measured, "rule": c.rule, "verdict": c.verdict, "note": note, "source": source,
            "claim": f"{short} ({c.packing})", "figure": c.figure, "threshold": c.threshold,
            "holds_above": c.holds_above}


def evaluate_claims(runs: dict, moduli: dict, infos: dict | None = None, ks_runs: dict | None = None) -> list[dict]:
    """Every checkable statement of the paper with what we measured and a verdict.

    :func:`granmech.study.claims.evaluate` on :func:`collect_measurements` of the runs, then
    :func:`granmech.study.claims.check_paper` (the paper's own tables); one record per claim
    (:data:`CLAIM_FIELDS`, plus ``source`` -- "run" or "paper" -- and ``claim``, a
    short title), ordered by :data:`CLAIM_GROUPS`.  A "not tested" claim's note says
    why (a stage the runs did not reach is explained in words).
    """
    from . import claims as cl

    records = [_record(c, runs, "run") for c in cl.evaluate(collect_measurements(runs, moduli, infos, ks_runs))]
    records += [_record(c, runs, "paper") for c in cl.check_paper()]
    order = [k for _, keys in CLAIM_GROUPS for k in keys]
    return sorted(records, key=lambda r: order.index(r["key"]) if r["key"] in order else len(order))


def verdict_counts(claims: list[dict]) -> dict[str, int]:
    """{verdict: number of claims} over the verdicts (:data:`granmech.study.claims.statements.VERDICTS`)."""
    from .claims.statements import VERDICTS

    return {v: sum(c["verdict"] == v for c in claims) for v in VERDICTS}


# ---------------------------------------------------------------- tables
def _write_csv(path: str, header: list[str], rows: list[list]) -> None:
    """A table of the study; a missing value (None, NaN) is an empty cell (:mod:`granmech.runtime.csvfiles`)."""
    from ..runtime.csvfiles import write_rows

    write_rows(path, header, rows)


TABLE1_KEYS = ("n_particles", "n_contacts", "coordination_number", "area_or_volume", "void_ratio")


def _diameters(preset: str) -> str:
    from ..generation.presets import get_preset

    pre = get_preset(preset)
    if pre.size_ratio and pre.size_ratio != 1.0:
        # size_ratio is small / large (presets: B's 12.7 mm and 12.7/1.4 = 9.07 mm)
        return f"{pre.diameter:g} and {pre.diameter * pre.size_ratio:.3g}"
    return f"{pre.diameter:g}"


def _table1_rows(infos: dict) -> list[list]:
    """Table 1: per packing the paper's row (claims.PAPER, as printed) and ours per case
    (diameter in m; rattlers counted)."""
    from .claims.statements import PAPER

    rows = []
    for preset in ("A", "B", "C"):
        paper = PAPER["table1"][preset]
        rows.append([preset, "paper", f"{paper['diameter']:g}"] + [paper[k] for k in TABLE1_KEYS] + ["", ""])
        for name, info in infos.items():
            if name.startswith(preset + "-"):
                rows.append([preset, "granmech " + name.split("-", 1)[1], _diameters(preset)]
                            + [info[k] for k in TABLE1_KEYS] + [info["rattlers"], info.get("mean_stress") or ""])
    return rows


def _table3_rows(moduli: dict) -> list[list]:
    """Table 3 (Pa): per case and modulus the paper's values (packing C, frictional),
    ours, and the relative differences (US - sim)/sim of both."""
    from .claims.statements import table3_relative_differences

    paper_rel = table3_relative_differences()
    rows = []
    for name, m in moduli.items():
        for k in ("E_xx", "E_yy", "E_zz", "G_xy"):
            if k not in m["uniform-strain"]:
                continue
            us, sim = m["uniform-strain"][k], m["simulation"][k]
            paper = PAPER_TABLE3.get(k) if name == "C-frictional" else None
            rows.append([name, k, paper[0] if paper else "", paper[1] if paper else "", us, sim, (us - sim) / sim,
                         paper_rel[k] if paper else ""])
    return rows


# ---------------------------------------------------------------- report
_FIGURE_ORDER = [
    ("fig2_stress_strain", "Fig. 2: stress ratio and volumetric strain against axial strain", None),
    ("fig3a_contacts", "Fig. 3a: contacts sliding and lost against stress ratio", "A-frictional"),
    ("fig3b_normals", "Fig. 3b: contact-normal distributions at stages 1 and 4", "A-frictional"),
    ("fig4_displacements", "Fig. 4: incremental displacement field and its linear least-squares fit",
     "A-frictional"),
    ("fig5_zeta", "Fig. 5: frequency distribution of zeta (Eqs. 18-19)", "A-frictional"),
    ("fig6_rotations", "Fig. 6: frequency distribution of particle rotations", "A-frictional"),
    ("fig7_lambda", "Fig. 7: frequency distribution of Lambda_ij (Eq. 22)", "A-frictional"),
    ("fig9_rho", "Fig. 9: contact force ratio rho at the four stages, frictional A", "A-frictional"),
    ("fig9_rho", "Fig. 10: contact force ratio rho, bonded A", "A-bonded"),
]

_VERDICT_CLASS = {"holds": "v-holds", "partly": "v-partly", "does not hold": "v-fails", "undetermined": "v-und",
                  "not tested": "v-nt", "packing difference": "v-pack"}


def _embed(png: str) -> str:
    with open(png, "rb") as fh:
        data = base64.b64encode(fh.read()).decode("ascii")
    return f'<img alt="{html.escape(os.path.basename(png))}" src="data:image/png;base64,{data}">'


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _html_table(header, rows, cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table{f' class={cls!r}' if cls else ''}><tr>{head}</tr>{body}</table>"


def _sci(x: float, unit: str = "") -> str:
    """A number as the paper prints it: 5.49×10<sup>5</sup> (plain below 1e4 and above 1e-3)."""
    if x == 0 or 1e-3 <= abs(x) < 1e4:
        text = f"{x:.4g}"
    else:
        e = math.floor(math.log10(abs(x)))
        text = f"{x / 10 ** e:.2f}×10<sup>{e}</sup>"
    return text + (f" {unit}" if unit else "")


def _table1_html(summary: dict) -> str:
    from .claims.statements import PAPER

    head = ["packing", "source", "particle diameter (m)", "particles", "contacts N = Σ C_n",
            "coordination number", "area (m²) / volume (m³)", "void ratio", "rattlers", "mean stress (Pa)"]
    rows = []
    for r in summary["table1"]:
        if r[1] == "paper":
            p = PAPER["table1"][r[0]]
            unit = "m²" if p["dim"] == 2 else "m³"
            size = f"{1e3 * p['diameter']:g} mm ({p['n_particles']})"
            cells = [r[0], "paper (as printed)", size, str(p["n_particles"]), f"{p['n_contacts']:,}",
                     f"{p['coordination_number']:g}", _sci(p["area_or_volume"], unit), f"{p['void_ratio']:g}", "", ""]
            rows.append("<tr class='paper'>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
        else:
            rows.append("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in r) + "</tr>")
    return ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>" + "".join(rows)
            + "</table>")


def _order_html(summary: dict) -> str:
    """Order of each generated packing (granmech.order): random or crystalline."""
    from ..order import PSI6_CRYSTALLINE, Q6_CRYSTALLINE, crystalline_flag

    rows, flags = [], []
    for name, info in summary["packings"].items():
        o = info.get("order") or {}
        if not o:
            continue
        if "psi6" in o:
            measures = (f"|ψ<sub>6</sub>| = {o['psi6']:.3f}; largest 5° bin of the normal angle mod 60°: "
                        f"{100 * o['max_normal_bin_fraction']:.1f} % of the contacts")
        else:
            measures = f"Q<sub>6</sub> = {o['q6']:.3f} (FCC 0.575)"
        flag = crystalline_flag(o)
        flags += [name] if flag else []
        rows.append(f"<tr><td>{html.escape(name)}</td><td>{html.escape(str(info.get('protocol', '')))}</td>"
                    f"<td>{measures}</td><td>{o['random_bond_scale']:.3f}</td>"
                    f"<td class='{'v-fails' if flag else 'v-holds'}'>{html.escape(flag or 'random')}</td></tr>")
    if not rows:
        return ""
    warning = (f"<p class='v-fails'><b>Partly crystalline: {html.escape(', '.join(flags))}.</b> Their verdicts describe "
               "an ordered packing, not the random solid of the paper.</p>" if flags else "")
    return ("<p>Order of the packings (force-carrying contacts; a single triangular crystal has |ψ<sub>6</sub>| "
            "= 1 and one bin of 100 %, uniformly spread normals a bin of 8.3 %; 1/√C is the scale of |ψ<sub>6</sub>| "
            f"for C random bonds; flagged partly crystalline at |ψ<sub>6</sub>| ≥ {PSI6_CRYSTALLINE:g} or "
            f"Q<sub>6</sub> ≥ {Q6_CRYSTALLINE:.3g}, half the crystal's). Generation protocols: docs/conventions.md, "
            "Packings.</p>" + warning + "<table><tr><th>case</th>"
            "<th>protocol</th><th>order</th><th>1/√C</th><th>flag</th></tr>" + "".join(rows) + "</table>")


def _table3_html(summary: dict) -> str:
    from .claims.statements import PAPER

    head = ["case", "modulus", "paper: uniform strain (kPa)", "paper: simulation (kPa)", "paper: (US - sim)/sim",
            "granmech: uniform strain (kPa)", "granmech: simulation (kPa)", "granmech: (US - sim)/sim"]
    rows = []
    for r in summary["table3"]:
        name, k, _, _, us, sim, rel, paper_rel = r
        if paper_rel != "":
            p_us, p_sim = PAPER["table3"][k]
            paper = [_sci(p_us, "kPa"), _sci(p_sim, "kPa"), f"{100 * paper_rel:+.1f}%"]
        else:
            paper = ["", "", ""]
        cells = [html.escape(name), k] + paper + [_sci(us / 1e3), _sci(sim / 1e3), f"{100 * rel:+.1f}%"]
        rows.append(f"<tr{' class=paper' if paper_rel != '' else ''}>" + "".join(f"<td>{c}</td>" for c in cells)
                    + "</tr>")
    return ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>" + "".join(rows)
            + "</table>")


def _quote_cells(c: dict) -> str:
    """A claim's quote (with where and key) and packing cells of the claims tables."""
    return (f"<td class='quote'>&ldquo;{html.escape(c['quote'].replace('$', ''))}&rdquo;<div class='where'>"
            f"{html.escape(c['where'])} &middot; <code>{html.escape(c['key'])}</code></div></td>"
            f"<td class='packing'>{html.escape(c['packing'])}</td>")


def _claims_html(claims: list[dict]) -> str:
    counts = verdict_counts(claims)
    parts = ["<p class='counts'>" + " ".join(
        f"<span class='{_VERDICT_CLASS[v]}'>{n} {html.escape(v)}</span>" for v, n in counts.items())
        + f" &mdash; {len(claims)} statements in all.</p>",
        ("<p>Each statement is the paper's own words; the rule says how we read it (thresholds in it), "
        "<em>measured</em> the figures the verdict used. A statement the paper makes of several packings is "
        "judged per packing. The paper's own tables (last group) are checked on the printed numbers.</p>")]
    for title, _ in CLAIM_GROUPS:
        rows = [c for c in claims if c["group"] == title]
        if not rows:
            continue
        parts.append(f"<h3>{html.escape(title)}</h3><table class='claims'><tr><th class='verdict'>verdict</th>"
                     "<th class='quote'>the paper says</th><th class='packing'>packing</th>"
                     "<th class='measured'>measured</th><th class='rule'>rule</th></tr>")
        for c in rows:
            note = f"<div class='note'>{html.escape(c['note'])}</div>" if c["note"] else ""
            parts.append(
                f"<tr><td class='verdict {_VERDICT_CLASS[c['verdict']]}'>{html.escape(c['verdict'])}</td>"
                f"{_quote_cells(c)}"
                f"<td class='measured'>{html.escape(c['measured']) or '&mdash;'}{note}</td>"
                f"<td class='rule'>{html.escape(c['rule'])}</td></tr>")
        parts.append("</table>")
    return "".join(parts)


def _stop_phrase(case: str, method: str, status: str, loading: dict) -> str:
    """Where and why one method's run stopped, in plain words."""
    if status.startswith("failure"):
        return f"ran to failure: {status}"
    if "bonded" in case:
        return f"{status} (the bonded loading ends at stress ratio {loading['max_stress_ratio']:g}, as in the paper)"
    caps = (f"stress ratio {loading['max_stress_ratio']:g}, axial strain {100 * loading['max_axial_strain']:g}%, "
            f"{loading['max_increments']} increments")
    if method != "simulation":  # uniform strain and the kinematic hypotheses
        return f"did not fail within the loading's caps ({caps}): {status}"
    return (f"stopped before failure at a cap of the loading ({caps}): {status}; its stage 4 is the largest stress "
            "ratio reached, not failure")


def _limits_html(summary: dict) -> str:
    quick = summary["mode"] == "quick"
    lim = summary["limits"]
    sizes = ", ".join(f"{name} {info['n_particles']}" for name, info in summary["packings"].items())
    given = (f"<code>--particles {summary['particles']}</code> replaced every preset's number (at least "
             f"{STUDY_MIN_PARTICLES[3]} spheres in 3D, {STUDY_MIN_PARTICLES[2]} disks in 2D)"
             if summary["particles"] is not None
             else "the presets' numbers (Table 1; packing C with 95 spheres, see below)")
    items = [
        f"<li><b>Packing sizes</b>: {given}: {html.escape(sizes)} particles.</li>",
        ("<li><b>Packings</b>: generated by granmech, not the paper's: random positions, FIRE relaxation with a "
        "barostat, Newton to static equilibrium at the confining stress (docs/conventions.md, Packings); one "
        "packing per letter, loaded with both laws. <b>Packing A has a 10 % spread of diameters</b> (uniform, "
        "relative standard deviation 0.1, mean 12.7 mm), where the paper's disks are one-size: one-size disks "
        "quenched without friction order into one hexagonal crystal, and compacted with their friction they are "
        "random but loose and marginal (e about 0.25, Z about 3: the bonded network on them is at its rigidity "
        "threshold); the spread is the smallest tried that keeps every seed random (order measures below). "
        "Contacts, coordination numbers and void ratios differ from Table 1 (above): no random packing of disks "
        "is as dense as Table 1's A (e 0.117, Z 5.12, the values of a nearly hexagonal packing); Table 1 itself "
        "is not self-consistent (claim table1_contacts_consistent).</li>"),
        (f"<li><b>Increments</b>: {'<code>--quick</code>: coarse' if quick else 'the full study:'} bonded "
        f"{lim['bonded_steps']} stress increments to the top stress ratio; frictional stress increments of "
        f"{100 * lim['frictional_increment']:g}% of the confining stress until the packing fails (caps: stress "
        f"ratio {lim['max_stress_ratio']:g}, axial strain {100 * lim['max_axial_strain']:g}%).</li>"),
        ("<li><b>Solver</b>: our computer simulation is quasi-static and implicit: each stress increment is solved "
        "to static equilibrium of every particle (Newton on the global stiffness, with sliding, contact loss and "
        "new contacts iterated to convergence). The paper's simulation is also statical (after Serrano and "
        "Rodriguez-Ortiz, Appendix I), but its iteration, tolerances and increment sizes are not given, so "
        "curves near failure cannot be expected to match.</li>"),
        ("<li><b>Stages 1-4</b> are read off our simulation curves (1: isotropic; 3: the onset of dilation; 2: "
        "midway; 4: failure); a curve that does not dilate has no stage 3, one that does not fail no stage 4, "
        "and the claims that need them are not tested.</li>"),
        "<li>The 2D quantities are per unit thickness; rattlers are left out of the particle statistics.</li>",
        _engine_item(summary),
    ]
    early = [f"{r[0]} ({r[1]}): {r[2]}" for r in summary["runs"]
             if "frictional" in r[0] and r[1] == "simulation" and not str(r[2]).startswith("failure")]
    if early:
        items.append("<li><b>Frictional runs that stopped before failure</b> (at a cap of the loading, so their "
                     "stage 4 is the largest stress ratio reached, not failure): " + html.escape("; ".join(early))
                     + (". <code>--quick</code> caps the axial strain at "
                        f"{100 * lim['max_axial_strain']:g}% to keep the study to a few minutes; the full study "
                        "goes further." if quick else ".") + "</li>")
    return "<h2>Limits of this reproduction</h2><ul>" + "".join(items) + "</ul>"


def _runs_html(summary: dict) -> str:
    rows = []
    for r in summary["runs"]:
        rows.append([r[0], r[1], r[7] if len(r) > 7 else r[2], r[3], r[4], r[5], r[6]])
    return ("<h2>Runs: where each stopped and why</h2>" + _html_table(
        ["case", "method", "where it stopped and why", "increments", "peak stress ratio", "final axial strain (%)",
         "case time (s)"], rows))


_STYLE = (
    "body{font-family:sans-serif;max-width:1250px;margin:auto;padding:0 12px;line-height:1.35}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 6px;font-size:90%;"
    "vertical-align:top}th{background:#eee}img{max-width:100%}tr.paper td{background:#f4f4fb}"
    "table.claims{width:100%;table-layout:fixed}table.claims td{font-size:85%}"
    "th.verdict{width:8%}th.quote{width:30%}th.packing{width:9%}th.measured{width:30%}th.rule{width:23%}"
    "th.changed{width:2em}td.changed{text-align:center;font-weight:bold}"
    "td.measured,td.rule{word-wrap:break-word;overflow-wrap:anywhere}"
    ".where{color:#555;font-size:90%;margin-top:3px}.note{color:#444;font-style:italic;margin-top:4px}"
    "td.verdict{font-weight:bold;text-align:center}"
    ".v-holds{background:#d4edda;color:#155724}.v-partly{background:#fff3cd;color:#7a5a00}"
    ".v-fails{background:#f8d7da;color:#721c24}.v-nt{background:#e2e3e5;color:#383d41}"
    ".v-und{background:#fff3cd;color:#6c5200;font-style:italic}.v-pack{background:#d6e4f0;color:#1c3d5a}"
    "p.counts span{padding:2px 8px;border-radius:3px;margin-right:4px;font-weight:bold}")


def write_report(out: str, summary: dict, figures: dict) -> str:
    """``report.html`` in ``out``: tables, claims with verdicts, limits, runs, figures (embedded)."""
    parts = [(f"<h1>granmech: Chang &amp; Misra's study reproduced</h1>"
             f"<p>{html.escape(summary['mode'])} run, {summary['seconds']:.0f} s, granmech "
             f"{html.escape(summary['version'])}, {html.escape(summary['date'])}. Stress and strain compression "
             "positive; 2D quantities per unit thickness; SI units unless stated.</p>")]
    parts.append("<h2>Table 1: packings</h2><p>The paper's rows as printed, ours beside them.</p>"
                 + _table1_html(summary) + _order_html(summary))
    parts.append("<p>Table 1's counts are not all consistent: N = Σ C_n = (particles) × Z holds for A only "
                 "(276 × 5.12 = 1,413); B has 278 × 5.17 = 1,437, not 2,094; C has 490 / 5.16 = 95 spheres, not "
                 "25. Our packing C has 95 spheres. See docs/conventions.md.</p>")
    parts.append("<h2>Table 3: initial moduli</h2><p>The paper's Table 3 (packing C, frictional; kPa, as printed) "
                 "beside ours, and the initial moduli of every case.</p>" + _table3_html(summary))
    rel = summary["table3_paper_relative"]
    parts.append("<p>The paper's own (US - sim)/sim for packing C, from the printed values: "
                 + ", ".join(f"{k} {100 * v:+.1f}%" for k, v in rel.items())
                 + ". With one tangent stiffness the simulation's moduli (a Schur complement) are never stiffer "
                 "than the uniform strain ones, so the paper's negative differences cannot come from one state; "
                 "an independent code (YADE) gives relaxed moduli 20-33% below the uniform strain ones of its own "
                 "Hertz-Mindlin packing (tests/test_simulation.py), as we find.</p>")
    parts.append("<h2>The paper's statements</h2>" + _claims_html(summary["claims"]))
    parts.append(_limits_html(summary))
    parts.append(_runs_html(summary))
    beyond = os.path.join(out, "figures", "beyond", "hypotheses_moduli.png")
    parts.append(_hypotheses_html(summary, beyond if os.path.exists(beyond) else None))
    kinematic = os.path.join(out, "figures", "beyond", "kinematic_curves.png")
    parts.append(_kinematic_html(summary.get("kinematic_curves"), kinematic if os.path.exists(kinematic) else None))
    parts.append("<h2>Figures</h2>")
    for base, title, case in _FIGURE_ORDER:
        cases = [case] if case else list(figures)
        for name in cases:
            png = figures.get(name, {}).get(base)
            if png:
                parts.append(f"<h3>{html.escape(title)} ({html.escape(name)})</h3>{_embed(png)}")
    return _write_html(os.path.join(out, "report.html"), "granmech reproduction", parts)


def _write_html(path: str, title: str, parts: list[str]) -> str:
    """One self-contained HTML page (the report's style) of ``parts``; returns ``path``."""
    doc = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{_STYLE}</style></head><body>{''.join(parts)}</body></html>")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(doc)
    return path


# ---------------------------------------------------------------- beyond the paper
#: the hypotheses of :mod:`granmech.hypotheses.registry`, in the report's order (the
#: simulation is the reference of the relative differences)
HYPOTHESES = ("uniform-strain", "static", "particle", "pair", "simulation")

#: glass beads (Hertz-Mindlin) of the extra packings: those of data/yade and
#: examples/triaxial_yade.toml
GLASS_BEADS = {"shear_modulus": 29e9, "poisson_ratio": 0.2, "friction_angle": 15.0}

#: the generated glass-bead packing: spheres, diameter (m), pressure (Pa); with
#: ``particles`` (the testing aid) max(particles, BEADS_MIN) spheres
BEADS_N, BEADS_DIAMETER, BEADS_PRESSURE, BEADS_MIN = 1000, 0.6e-3, 69e3, 60

#: YADE's 100-sphere reference packing, shipped as package data (granmech/data)
YADE_PACKING = "yade_N100_13digits.spheres"

#: the packings of the section's figure (those present)
HYPOTHESES_FIGURE = ("A-frictional", "C-frictional", "beads", "YADE")


def _stiffness_keys(moduli: dict) -> list[str]:
    """The moduli of stiffness type (E_*, G_*; not the Poisson ratios)."""
    return [k for k in moduli if k.startswith(("E_", "G_"))]


def hypotheses_moduli(pk, contacts, state, law) -> dict:
    """The initial moduli of a packing by every hypothesis of :data:`HYPOTHESES`.

    Returns
    -------
    dict, method -> record
        ``{"moduli": {...}, "voigt": [[...]], "relative_difference": {...}, "seconds": t}``
        (relative difference ``(est - sim) / sim`` per modulus, when the simulation has
        moduli) or, for a method that raised :class:`GranmechError` (``static`` with
        sliding contacts, a mechanism), ``{"error": "<its first line>", "seconds": t}``.
    """
    from ..errors import GranmechError
    from ..hypotheses.registry import estimate_moduli

    out = {}
    for method in HYPOTHESES:
        t = time.time()
        try:
            res = estimate_moduli(pk, contacts, state, law, method)
        except GranmechError as exc:
            out[method] = {"error": (str(exc).strip().splitlines() or [type(exc).__name__])[0]}
        else:
            out[method] = {"moduli": {k: float(v) for k, v in res.moduli.items()},
                           "voigt": np.asarray(res.voigt, dtype=float).tolist()}
        out[method]["seconds"] = time.time() - t
    sim = out["simulation"].get("moduli")
    for rec in out.values():
        if sim and "moduli" in rec:
            rec["relative_difference"] = {k: (v - sim[k]) / sim[k] for k, v in rec["moduli"].items()
                                          if k in sim and sim[k] != 0}
    return out


def _all_failed(reason: str) -> dict:
    return {m: {"error": reason, "seconds": 0.0} for m in HYPOTHESES}


def yade_packing_path():
    """A context manager giving the path of the shipped YADE packing (importlib.resources)."""
    from importlib.resources import as_file, files

    return as_file(files("granmech").joinpath("data", YADE_PACKING))


def _beyond_packings(particles: int | None, seed: int, say) -> tuple[dict, dict]:
    """The section's extra packings: (hypotheses, packing descriptions) by name.

    ``beads``: a generated Hertz-Mindlin packing of glass beads (:data:`BEADS_N` spheres
    of :data:`BEADS_DIAMETER` at :data:`BEADS_PRESSURE`; max(particles, BEADS_MIN) with
    ``particles``); ``YADE``: YADE's 100-sphere packing (data/yade, shipped as package
    data), the law's initial state of its overlaps.  A packing that cannot be made or read
    has every method's record an error, not a failed study.
    """
    from ..contacts import detect_contacts
    from ..errors import GranmechError
    from ..generation.compaction import carry_state, generate_packing, make_radii
    from ..io import read_packing
    from ..laws import make_law
    from ..packing import Packing

    law = make_law("hertz-mindlin", **GLASS_BEADS)
    hyp, info = {}, {}
    n = BEADS_N if particles is None else max(int(particles), BEADS_MIN)
    say(f"beyond the paper: generating {n} glass beads at {BEADS_PRESSURE / 1e3:g} kPa", 1.0)
    t = time.time()
    try:
        res = generate_packing(n, 3, make_radii(n, 3, BEADS_DIAMETER), law, BEADS_PRESSURE, seed=seed)
        pk = res.packing
        pk = Packing.create(pk.positions, pk.radii, pk.cell, pk.periodic, pk.origin, wrap=True)
        contacts = detect_contacts(pk)
        state = carry_state(law, contacts, pk.radii, res)
        generated = time.time() - t
        hyp["beads"] = hypotheses_moduli(pk, contacts, state, law)
        info["beads"] = {"n_particles": int(pk.n_particles), "n_contacts": int(contacts.n_contacts),
                         "generation_seconds": generated}
    except GranmechError as exc:
        hyp["beads"] = _all_failed(f"the packing was not generated: {exc}".splitlines()[0])
        info["beads"] = {"n_particles": n, "n_contacts": 0, "generation_seconds": time.time() - t}
    info["beads"]["description"] = (
        f"{info['beads']['n_particles']} glass beads generated by granmech (one size, diameter "
        f"{1e3 * BEADS_DIAMETER:g} mm, Hertz-Mindlin G = {GLASS_BEADS['shear_modulus'] / 1e9:g} GPa, "
        f"ν = {GLASS_BEADS['poisson_ratio']:g}, friction {GLASS_BEADS['friction_angle']:g}°, isotropic "
        f"{BEADS_PRESSURE / 1e3:g} kPa, seed {seed}; generated in {info['beads']['generation_seconds']:.0f} s)")
    say("beyond the paper: YADE's 100-sphere packing", 1.0)
    try:
        with yade_packing_path() as path:
            pk = read_packing(str(path)).packing
        contacts = detect_contacts(pk)
        state = law.initial_state(contacts, pk.radii)
        hyp["YADE"] = hypotheses_moduli(pk, contacts, state, law)
        info["YADE"] = {"n_particles": int(pk.n_particles), "n_contacts": int(contacts.n_contacts)}
    except (GranmechError, OSError) as exc:
        hyp["YADE"] = _all_failed(f"the YADE packing was not read: {exc}".splitlines()[0])
        info["YADE"] = {"n_particles": 100, "n_contacts": 0}
    info["YADE"]["description"] = (
        f"YADE's reference packing ({info['YADE']['n_particles']} glass spheres of 0.6 mm, {YADE_PACKING}, "
        "Hertz-Mindlin as examples/triaxial_yade.toml, the law's initial state of its overlaps)")
    return hyp, info


def _hypotheses_rows(hypotheses: dict) -> list[list]:
    """hypotheses_moduli.csv: case, method, modulus (stiffness type), value_Pa,
    relative_difference_to_simulation, error (a method that raised has one row, its reason)."""
    rows = []
    for case, methods in hypotheses.items():
        for method in HYPOTHESES:
            rec = methods.get(method, {"error": "not computed"})
            if "moduli" not in rec:
                rows.append([case, method, "", "", "", rec.get("error", "")])
                continue
            rel = rec.get("relative_difference", {})
            for key in _stiffness_keys(rec["moduli"]):
                rows.append([case, method, key, rec["moduli"][key], rel.get(key, ""), ""])
    return rows


def hypotheses_verdicts(hypotheses: dict) -> dict:
    """Per packing, what the numbers say of the estimates (computed, for the report).

    Returns
    -------
    dict, packing -> {"closest": method or None, "mean_abs": {method: mean |(est - sim)/sim|
    over the stiffness moduli}, "above_sim": {method: [moduli above the simulation]},
    "above_us": {method: [moduli above uniform strain]}, "errors": {method: reason}}
    """
    tol = 1e-9
    out = {}
    for name, methods in hypotheses.items():
        sim = methods.get("simulation", {}).get("moduli")
        us = methods.get("uniform-strain", {}).get("moduli")
        v = {"closest": None, "mean_abs": {}, "above_sim": {}, "below_sim": {}, "above_us": {}, "errors": {},
             "max_rel": {}}
        for method in HYPOTHESES:
            rec = methods.get(method, {})
            if "error" in rec:
                v["errors"][method] = rec["error"]
        if sim:
            keys = _stiffness_keys(sim)
            for method in HYPOTHESES[:-1]:
                rec = methods.get(method, {})
                rel = rec.get("relative_difference")
                if not rel:
                    continue
                vals = [rel[k] for k in keys if k in rel]
                v["mean_abs"][method] = float(np.mean(np.abs(vals)))
                v["max_rel"][method] = float(np.max(vals))
                v["above_sim"][method] = [k for k in keys if rec["moduli"][k] > sim[k] * (1 + tol)]
                v["below_sim"][method] = [k for k in keys if rec["moduli"][k] < sim[k] * (1 - tol)]
                if us:
                    v["above_us"][method] = [k for k in keys if rec["moduli"][k] > us[k] * (1 + tol)]
            if v["mean_abs"]:
                v["closest"] = min(v["mean_abs"], key=v["mean_abs"].get)
        out[name] = v
    return out


def _hypotheses_sentences(hypotheses: dict, names: dict) -> list[str]:
    """Plain sentences (HTML-escaped) from :func:`hypotheses_verdicts`: the closest
    hypothesis per packing, and where each estimate leaves the bounds."""
    verdicts = hypotheses_verdicts(hypotheses)
    out = []
    for name, v in verdicts.items():
        label = html.escape(names.get(name, name))
        if v["closest"] is None:
            reason = v["errors"].get("simulation", "no estimate was computed")
            out.append(f"<b>{label}</b>: no comparison (the simulation's moduli: {html.escape(reason)}).")
            continue
        ranked = sorted(v["mean_abs"], key=v["mean_abs"].get)
        parts = [f"<b>{label}</b>: closest to the simulation is <b>{html.escape(v['closest'])}</b> "
                 f"(mean |(est − sim)/sim| {100 * v['mean_abs'][v['closest']]:.1f}% over the Young's and shear "
                 "moduli), then " + ", ".join(f"{html.escape(m)} ({100 * v['mean_abs'][m]:.1f}%)"
                                              for m in ranked[1:]) + "."]
        n = len(_stiffness_keys(hypotheses[name]["simulation"]["moduli"]))
        inside = []
        for m in ("particle", "pair"):
            if m not in v["mean_abs"]:
                continue
            outside = sorted(set(v["below_sim"][m]) | set(v["above_us"].get(m, [])))
            if outside:
                parts.append(f"{m} leaves the bounds in {', '.join(outside)}.")
            else:
                inside.append(m)
        if inside:
            parts.append(f"{' and '.join(inside)} {'lie' if len(inside) > 1 else 'lies'} between the simulation "
                         f"and uniform strain in all {n} moduli.")
        if "static" in v["mean_abs"]:
            above = v["above_sim"]["static"]
            if above:
                parts.append(f"static lies above the simulation in {len(above)} of {n} moduli (up to "
                             f"{100 * v['max_rel']['static']:+.1f}%): it is not a lower bound on this packing "
                             "(its forces are not statically admissible there).")
            else:
                parts.append(f"static lies below the simulation in all {n} moduli: a lower bound here.")
            if v["above_us"].get("static"):
                parts.append(f"static is even above uniform strain in {', '.join(v['above_us']['static'])}.")
        if "uniform-strain" in v["mean_abs"]:
            parts.append(f"uniform strain overestimates by {100 * v['mean_abs']['uniform-strain']:.1f}% on "
                         "average.")
        for m, reason in v["errors"].items():
            parts.append(f"{m} was not computed: {html.escape(reason)}.")
        out.append(" ".join(parts))
    counts = {}
    for v in verdicts.values():
        if v["closest"]:
            counts[v["closest"]] = counts.get(v["closest"], 0) + 1
    if counts:
        best = max(counts, key=counts.get)
        out.append(f"Over the {sum(counts.values())} packings compared, <b>{html.escape(best)}</b> is the closest "
                   f"on {counts[best]}.")
    return out


#: the case whose loading path is also run by the kinematic hypotheses (the report's
#: stress-strain curves "beyond the paper"), and those hypotheses (docs/hypotheses.md)
KINEMATIC_CASE = "A-frictional"
KINEMATIC_METHODS = ("particle", "pair")


def kinematic_stress_ratio(failure: float) -> float:
    """The stress ratio the kinematic hypotheses are loaded to: 25 % past the
    simulation's failure ratio ``failure`` (rounded up to 0.05; at most 10), far
    enough to show that they harden on where the simulation fails."""
    return min(10.0, math.ceil(1.25 * failure / 0.05) * 0.05)


def kinematic_curves(curves: dict, statuses: dict) -> dict:
    """The kinematic hypotheses' curves against the simulation's (measured, for the report).

    ``curves`` maps ``simulation``, ``uniform-strain`` and :data:`KINEMATIC_METHODS` to
    their stress-strain tables (:func:`_curve`) on the same packing and loading, and
    ``statuses`` each method to the status its path ended with.  At stress ratios
    from 1.25 in steps of 0.25 up to the simulation's largest (its failure, the last
    level), each method's axial strain (interpolated on its rising branch) and its
    relative difference to the simulation's, ``(eps - eps_sim) / eps_sim``.

    Returns
    -------
    dict
        ``levels`` (stress ratios), ``strain`` and ``gap`` (method -> list per level;
        None where a method's curve does not reach the level), ``closest`` (per level,
        the method of smallest ``|gap|``), ``ends`` (method -> stress_ratio,
        axial_strain and status where its path ended) and ``failure`` (the
        simulation's largest stress ratio).
    """
    failure = float(curves["simulation"]["stress_ratio"].max())
    levels = [float(x) for x in np.arange(1.25, failure - 1e-9, 0.25)] + [failure]

    def strain_at(c, level):
        ratio, strain = rising_branch(c["stress_ratio"], c["axial_strain"])
        return None if level > ratio[-1] + 1e-12 else float(np.interp(level, ratio, strain))

    strain = {m: [strain_at(c, x) for x in levels] for m, c in curves.items()}
    gap = {m: [None if e is None or s is None or s <= 0 else (e - s) / s for e, s in zip(strain[m],
                                                                                       strain["simulation"])]
           for m in curves if m != "simulation"}
    closest = []
    for k in range(len(levels)):
        known = {m: abs(g[k]) for m, g in gap.items() if g[k] is not None}
        closest.append(min(known, key=known.get) if known else None)
    ends = {m: {"stress_ratio": float(c["stress_ratio"].max()), "axial_strain": float(c["axial_strain"][-1]),
                "status": statuses[m]} for m, c in curves.items()}
    return {"levels": levels, "strain": strain, "gap": gap, "closest": closest, "ends": ends, "failure": failure}


def _kinematic_html(kin: dict | None, figure: str | None) -> str:
    """The report's stress-strain curves of the kinematic hypotheses on packing A frictional."""
    if not kin:
        return ""
    methods = [m for m in ("uniform-strain", *KINEMATIC_METHODS) if m in kin["gap"]]
    failed = kin["ends"]["simulation"]["status"].startswith("failure")
    top_word = "failure" if failed else "largest"  # (a simulation stopped by a cap did not fail)
    head = ["stress ratio", "simulation ε_axial (%)", *(f"({m} − sim)/sim" for m in methods), "closest"]
    rows = []
    for k, level in enumerate(kin["levels"]):
        sim = kin["strain"]["simulation"][k]
        cells = [f"{level:.3g}" + (f" ({top_word})" if k == len(kin["levels"]) - 1 else ""),
                 "—" if sim is None else f"{100 * sim:.3g}"]
        cells += ["—" if kin["gap"][m][k] is None else f"{100 * kin['gap'][m][k]:+.0f}%" for m in methods]
        cells.append(kin["closest"][k] or "—")
        rows.append(cells)
    gaps = {m: [g for g in kin["gap"][m] if g is not None] for m in methods}
    counts = {m: kin["closest"].count(m) for m in methods}
    best = max(counts, key=counts.get)
    ends = kin["ends"]
    sentences = [
        f"Closest to the simulation: <b>{html.escape(best)}</b>, at {counts[best]} of the {len(kin['levels'])} "
        "stress ratios; every kinematic hypothesis is stiffer than the simulation (negative differences: less "
        "axial strain at the same stress ratio)" if all(g < 0 for v in gaps.values() for g in v) else
        f"Closest to the simulation: <b>{html.escape(best)}</b>, at {counts[best]} of the {len(kin['levels'])} "
        "stress ratios.",
        "The gap grows with the stress ratio: " + "; ".join(
            f"{html.escape(m)} {100 * v[0]:+.0f}% at {kin['levels'][0]:.3g} to {100 * v[-1]:+.0f}% at the "
            f"simulation's {top_word} stress ratio" for m, v in gaps.items() if v) + ".",
        ("Where they fail: the simulation fails at a stress ratio of " if failed else
         f"Where they fail: the simulation did not fail ({html.escape(ends['simulation']['status'])}); its largest "
         "stress ratio is ")
        + f"{kin['failure']:.3g} ({100 * ends['simulation']['axial_strain']:.3g}% axial strain); "
        + "; ".join(f"{html.escape(m)} reaches {ends[m]['stress_ratio']:.3g} at "
                    f"{100 * ends[m]['axial_strain']:.3g}% ({html.escape(ends[m]['status'])})" for m in methods)
        + (". A kinematic field prescribed from the affine motion, locally relaxed, cannot form the "
           "rearrangements that make the packing fail: none has a peak where the simulation has one." if failed
           else "."),
    ]
    parts = ["<h3>Stress-strain curves of the kinematic hypotheses (packing A frictional)</h3>",
             "<p>The same packing and stress-controlled biaxial loading as Fig. 2 of A-frictional, with each "
             "increment's particle motion given by the hypothesis (uniform strain plus the particle or pair "
             "fluctuation field of the increment's start tangent, solved exactly; runs/A-frictional-hypotheses). "
             "Axial strain at equal stress ratio, relative to the simulation's:</p>",
             _html_table(head, rows),
             "<ul>" + "".join(f"<li>{s}</li>" for s in sentences) + "</ul>"]
    if figure:
        parts.append(_embed(figure))
    return "".join(parts)


def _hypotheses_html(summary: dict, figure: str | None) -> str:
    """The report's section "Beyond the paper: other micromechanical hypotheses"."""
    hyp = summary.get("hypotheses") or {}
    if not hyp:
        return ""
    extra = summary.get("hypotheses_packings") or {}
    names = {name: f"{name} ({info['n_particles']} spheres)" for name, info in extra.items()}
    estimates = HYPOTHESES[:-1]
    head = ["packing", "modulus", "simulation (Pa)", *(f"({m} − sim)/sim" for m in estimates)]
    rows = []
    for name, methods in hyp.items():
        sim = methods.get("simulation", {}).get("moduli")
        if not sim:
            rows.append([names.get(name, name), "—", "not computed"] + ["—"] * len(estimates))
            continue
        for key in _stiffness_keys(sim):
            cells = [html.escape(names.get(name, name)), key, _sci(sim[key])]
            for m in estimates:
                rel = methods.get(m, {}).get("relative_difference", {})
                cells.append(f"{100 * rel[key]:+.1f}%" if key in rel else "n/a")
            rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    table = ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"
             + "".join(r if isinstance(r, str) else "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r)
                       + "</tr>" for r in rows) + "</table>")
    described = "".join(f"<li><b>{html.escape(names.get(n, n))}</b>: {html.escape(i['description'])}</li>"
                        for n, i in extra.items())
    cost = summary.get("hypotheses_seconds")
    parts = [
        "<h2>Beyond the paper: other micromechanical hypotheses</h2>",
        ("<p>The paper compares two kinematic hypotheses: uniform strain and the full simulation. granmech has "
         "three more, on the same tangent stiffness at the packing's initial state (docs/hypotheses.md): "
         "<b>static</b> (the dual: contact forces from the stress through the fabric), <b>particle</b> (each "
         "particle relaxes alone, its neighbours affine) and <b>pair</b> (each contacting pair relaxes, the rest "
         "affine), the local solutions combined by Rayleigh-Ritz. In the energy sense C<sub>sim</sub> ≤ "
         "C<sub>particle</sub>, C<sub>pair</sub> ≤ C<sub>us</sub> and C<sub>static</sub> ≤ C<sub>us</sub>; "
         "C<sub>static</sub> ≤ C<sub>sim</sub> only where the static forces are statically admissible. A method "
         "that cannot be applied (static with sliding contacts) is named with its reason. The packings: the "
         "study's six cases (their initial states, as in Table 3) and two more:</p>"),
        f"<ul>{described}</ul>",
        "<p>Initial moduli of stiffness type (Young's E and shear G; the Poisson ratios are in summary.json); "
        "hypotheses_moduli.csv holds every value"
        + (f"; the section took {cost:.0f} s" if cost is not None else "") + ".</p>",
        table,
        "<ul>" + "".join(f"<li>{s}</li>" for s in _hypotheses_sentences(hyp, names)) + "</ul>",
    ]
    if figure:
        parts.append("<h3>Relative difference of each hypothesis to the simulation</h3>" + _embed(figure))
    return "".join(parts)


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


def _engine_item(summary: dict) -> str:
    """The report's line on which engine produced each simulation curve."""
    by = {}
    for name, eng in summary["engines"].items():
        by.setdefault(eng, []).append(name)
    words = {"newton": "Newton (the paper's static method: every increment in exact equilibrium of every "
                       "particle)",
             "relaxation": "the relaxation engine (matrix-free damped dynamics: every recorded state "
                           "relaxed to an unbalanced-force ratio of at most 1e-4 and its stress-controlled "
                           "components to 1e-4 of their targets; not exact equilibria)"}
    parts = [f"{html.escape(', '.join(names))}: {words[eng]}" for eng, names in sorted(by.items())]
    why = (" Chosen per case (<code>--engine auto</code>): Newton cannot carry the random, loose frictional "
           "packings past the first slip events (its rearrangement search finds no equilibrium: the packing "
           "\"flows\" at a stress ratio near 1 for packing A), where the relaxation engine follows the "
           "quasi-static path." if summary["engine"] == "auto" else "")
    return ("<li><b>Engine of the simulation curves</b>: " + "; ".join(parts) + "; the uniform strain curves are "
            "exact." + why + "</li>")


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


def _study(out: str, quick: bool, particles: int | None, seed: int, cases, progress, engine: str,
           load_step_scale: float, compaction_friction: dict | None, beyond: bool,
           bonding_pressure: dict | None) -> dict:
    """:func:`reproduce` in its claimed, locked folder."""
    from ..version import __version__
    from .figures import plot_run
    from ..runtime.folders import finished, mark_finished
    from ..io import write_packing
    from .run_analysis import analyze_run

    say = progress or (lambda message, fraction=None: None)
    t0 = time.time()
    for sub in ("packings", "runs", "figures"):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    infos, moduli, runs, figures, run_rows, ks_runs, engines = {}, {}, {}, {}, [], {}, {}
    hypotheses, t_hypotheses = {}, 0.0  # "Beyond the paper": every hypothesis's initial moduli
    names = [c.name for c in cases]
    n = len(cases) + ("A-bonded" in names) + (KINEMATIC_CASE in names)
    geometries = {}  # one packing per letter: the first case of a letter generates it
    kinematic = None  # the kinematic hypotheses' curves on packing A frictional
    slot = 0  # the runs started so far (the progress fraction)
    for case in cases:
        k, slot = slot, slot + 1
        frac = k / n
        t_case = time.time()
        done = finished(out, case.name)  # (a resume: the case is kept as it is)
        say(f"[{k + 1}/{n}] {case.name}: " + ("finished before: kept" if done is not None else
                                                "the packing of " + case.preset if case.preset in geometries
                                                else "generating the packing"), frac)
        bonding = (bonding_pressure or {}).get(case.preset) if case.law == "bonded" else None
        pre, law, pk, contacts, state, info = _generate(
            case, seed, particles, geometry=None if bonding is not None else geometries.get(case.preset),
            compaction_friction=(compaction_friction or {}).get(case.preset), bonding_pressure=bonding)
        if bonding is None:
            geometries.setdefault(case.preset, (pk, contacts))
        infos[case.name] = info
        pfile = os.path.join(out, "packings", f"{case.name}.npz")
        if done is None:
            write_packing(pfile, pk, contacts, state, {"law": {"name": law.name, **pre.law_parameters(case.law)}})
        else:
            _check_kept_packing(pfile, pk)
        moduli[case.name] = _moduli(pk, contacts, state, law)
        t_h = time.time()
        hypotheses[case.name] = hypotheses_moduli(pk, contacts, state, law)
        t_hypotheses += time.time() - t_h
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
            infos[case.name] = {**isotropic_info(run_dir), "order": info["order"], "protocol": info["protocol"]}
        runs[case.name] = run_dir
        engines[case.name] = case_engine(case, engine)
        figures[case.name] = {os.path.splitext(os.path.basename(f))[0]: f for f in written if f.endswith(".png")}
        hyp_statuses = {}
        if case.name == KINEMATIC_CASE:
            # the kinematic hypotheses' paths on the same packing and loading, to a little
            # past the simulation's failure (they harden on without a peak)
            t_case = time.time()
            k, slot = slot, slot + 1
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
            kinematic = kinematic_curves(curves, {**statuses, **hyp_statuses})
            if done is None:
                from .figures import fig_kinematic_curves

                fig_kinematic_curves(curves, os.path.join(out, "figures", "beyond"), dim=pre.dim,
                                     failed=statuses["simulation"].startswith("failure"))
        if case.name == "A-bonded":
            # the same packing with K_s = K_n ("other values of K_s ranging from 0.5K_n to K_n")
            t_case = time.time()
            k, slot = slot, slot + 1
            name = f"A-bonded-ks{KS_VARIATION:g}"
            ks_dir = os.path.join(out, "runs", name)
            if done is None:
                say(f"[{k + 1}/{n}] {name}: the bonded packing A with K_s = {KS_VARIATION:g} K_n", k / n)
                law_ks = {**pre.law_parameters(case.law), "ks": KS_VARIATION * pre.law_parameters(case.law)["kn"]}
                config = {**config, "law": {"name": case.law, **law_ks},
                          "output": {"folder": os.path.abspath(ks_dir)}}
                ks_statuses = _run_case(name, k, n, config, say, k / n)
                analyze_run(ks_dir, ratios=ratios)
                case_rows += _run_rows(name, ks_dir, ks_statuses, loading, time.time() - t_case)
            ks_runs[KS_VARIATION] = ks_dir
            engines[name] = case_engine(case, engine)
        if done is None:  # (the case, its figures and its extra runs are all written: kept by a resume)
            mark_finished(out, case.name, {"statuses": statuses, "hypotheses_statuses": hyp_statuses,
                                           "run_rows": case_rows})
        else:
            case_rows = done["run_rows"]
        run_rows += case_rows
    t_h = time.time()
    extra, extra_info = _beyond_packings(particles, seed, say) if beyond else ({}, {})
    hypotheses.update(extra)
    _write_csv(os.path.join(out, "hypotheses_moduli.csv"),
               ["case", "method", "modulus", "value_Pa", "relative_difference_to_simulation", "error"],
               _hypotheses_rows(hypotheses))
    from .figures import fig_hypotheses

    labels = {k: f"{k} ({i['n_particles']} spheres)" for k, i in extra_info.items()}
    shown = {labels.get(k, k): hypotheses[k] for k in HYPOTHESES_FIGURE if k in hypotheses}
    if shown:  # (a study of some cases only may have none of the figure's)
        fig_hypotheses(shown, os.path.join(out, "figures", "beyond"))
    t_hypotheses += time.time() - t_h
    say("claims, tables and report", 1.0)
    claims = evaluate_claims(runs, moduli, infos, ks_runs)
    table1 = _table1_rows(infos)
    table3 = _table3_rows(moduli)
    _write_csv(os.path.join(out, "table1_packings.csv"),
               ["packing", "source", "diameter_m", *TABLE1_KEYS, "rattlers", "mean_stress_Pa"], table1)
    _write_csv(os.path.join(out, "table3_moduli.csv"),
               ["case", "modulus", "paper_uniform_strain_Pa", "paper_simulation_Pa", "uniform_strain_Pa",
                "simulation_Pa", "relative_difference", "paper_relative_difference"], table3)
    _write_csv(os.path.join(out, "claims.csv"), list(CLAIM_FIELDS), [[c[f] for f in CLAIM_FIELDS] for c in claims])
    from .claims.statements import table3_relative_differences

    friction_case = Case("A", "hertz-mindlin")
    probe = _loading(friction_case, 1.0, quick, case_engine(friction_case, engine))
    limits = {"quick": quick, "particles": particles,
              "bonded_steps": round(3.0 / _loading(Case("A", "bonded"), 1.0, quick)["increment"]),
              "frictional_increment": probe["increment"], "max_stress_ratio": probe["max_stress_ratio"],
              "max_axial_strain": probe["max_axial_strain"], "generation": "see docs/conventions.md, Packings"}
    summary = {"mode": "quick" if quick else "full", "seconds": time.time() - t0, "version": __version__,
               "load_step_scale": float(load_step_scale),
               "engine": engine, "engines": engines,
               "date": time.strftime("%Y-%m-%d %H:%M:%S"), "particles": particles, "seed": seed,
               "table1": table1, "table3": table3, "table3_paper_relative": table3_relative_differences(),
               "claims": claims, "verdict_counts": verdict_counts(claims), "runs": run_rows, "limits": limits,
               "moduli": moduli, "packings": infos,
               "hypotheses": hypotheses, "hypotheses_packings": extra_info, "hypotheses_seconds": t_hypotheses,
               "hypotheses_verdicts": hypotheses_verdicts(hypotheses), "kinematic_curves": kinematic}
    with open(os.path.join(out, "summary.json"), "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1, default=float)
    summary["report"] = write_report(out, summary, figures)
    return summary


# ---------------------------------------------------------------- sizes
#: ``--sizes``: the keyword of the presets' own numbers of particles
PAPER_SIZE = "paper"


def parse_sizes(text: str) -> list[int | None]:
    """``--sizes`` as a list: ``"paper,1000"`` -> ``[None, 1000]`` (None: the presets'
    own numbers); at least :data:`~granmech.generation.presets.STUDY_MIN_SIZES` distinct sizes, each
    ``paper`` or a whole number of at least the smaller of
    :data:`~granmech.generation.presets.STUDY_MIN_PARTICLES`."""
    from ..errors import GranmechError

    least = min(STUDY_MIN_PARTICLES.values())
    sizes = []
    for item in (t.strip() for t in str(text).split(",")):
        if item.lower() == PAPER_SIZE:
            size = None
        elif re.fullmatch(r"[0-9]+", item) and int(item) >= least:
            size = int(item)
        else:
            raise GranmechError(f"--sizes takes a comma-separated list of '{PAPER_SIZE}' and whole numbers of "
                                f"particles of at least {least} (e.g. --sizes paper,1000), got {item!r}")
        if size in sizes:
            raise GranmechError(f"--sizes names {item!r} twice")
        sizes.append(size)
    require(len(sizes) >= STUDY_MIN_SIZES, f"--sizes needs at least {STUDY_MIN_SIZES} sizes to compare (e.g. --sizes "
                                           "paper,1000); for one, use --particles")
    return sizes


def size_label(size: int | None) -> str:
    """The name of a size in the report and its folder: ``paper`` or ``n1000``."""
    return PAPER_SIZE if size is None else f"n{size}"


def reproduce_sizes(out: str, sizes, quick: bool = False, seed: int = 0, progress=None,
                    engine: str = "auto", resume: bool = False, overwrite: bool = False) -> dict:
    """The study at several packing sizes, and one report of each claim's verdicts side by side.

    Each size runs :func:`reproduce` into ``out/<label>/`` (``paper``: the presets' own
    numbers of particles; ``n1000``: 1000 particles in every packing) with its own
    full report; ``out/report.html`` puts, per claim, the verdict and the measured
    figures at every size in one table, with the verdict counts per size, and
    ``out/sizes.csv`` holds the same (one row per claim and size).

    Returns the comparison summary (also ``out/sizes.json``).  ``resume`` and
    ``overwrite``: the folder's contract of :func:`reproduce` (a resume continues each
    size's study, keeping its finished cases).
    """
    from ..version import __version__
    from ..runtime.folders import claim
    from ..runtime.locking import folder_lock

    require(len(sizes) >= STUDY_MIN_SIZES, f"reproduce_sizes needs at least {STUDY_MIN_SIZES} sizes")
    say = progress or (lambda message, fraction=None: None)
    t0 = time.time()
    labels = [size_label(size) for size in sizes]
    with folder_lock(out, "study"):
        claim(out, "study at several sizes", {"sizes": labels, "quick": bool(quick), "seed": int(seed),
                                              "engine": engine, "version": __version__},
              (*labels, "sizes.csv", "sizes.json", "report.html"), resume=resume, overwrite=overwrite)
        return _sizes_study(out, sizes, quick, seed, say, engine, t0, resume)


def _sizes_study(out: str, sizes, quick: bool, seed: int, say, engine: str, t0: float, resume: bool) -> dict:
    """:func:`reproduce_sizes` in its claimed, locked folder."""
    from ..version import __version__
    from ..runtime.folders import sub_flags

    studies = {}
    for k, size in enumerate(sizes):
        label = size_label(size)

        def scaled(message, fraction=None, k=k, label=label):
            say(f"{label}: {message}", (k + (fraction or 0.0)) / len(sizes))

        folder = os.path.join(out, label)
        again, replace_it = sub_flags(folder, resume)
        summary = reproduce(folder, quick=quick, particles=size, seed=seed, progress=scaled, engine=engine,
                            resume=again, overwrite=replace_it)
        studies[label] = summary
    labels = list(studies)
    rows = []
    for label, summary in studies.items():
        for c in summary["claims"]:
            rows.append([c["key"], c["packing"], label, c["verdict"], c["measured"], c["rule"]])
    _write_csv(os.path.join(out, "sizes.csv"), ["key", "packing", "size", "verdict", "measured", "rule"], rows)
    comparison = {"sizes": labels, "seconds": time.time() - t0, "version": __version__, "seed": seed,
                  "mode": "quick" if quick else "full", "engine": engine,
                  "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                  "particles": {label: {name: info["n_particles"] for name, info in s["packings"].items()}
                                for label, s in studies.items()},
                  "verdict_counts": {label: s["verdict_counts"] for label, s in studies.items()},
                  "claims": _size_rows(studies),
                  "reports": {label: os.path.join(label, "report.html") for label in labels}}
    with open(os.path.join(out, "sizes.json"), "w", encoding="utf-8") as fh:
        json.dump(comparison, fh, indent=1, default=float)
    comparison["report"] = _write_sizes_report(out, comparison)
    return comparison


def by_statement(claim_lists: dict) -> list[tuple[dict, dict]]:
    """The claims of several studies grouped per statement (key, packing), in the order
    the statements first appear: ``[(first claim, {label: claim}), ...]``.

    ``claim_lists``: {label (a size, a seed, ...): list of claim records}."""
    order, groups = [], {}
    for label, claims in claim_lists.items():
        for c in claims:
            ident = (c["key"], c["packing"])
            if ident not in groups:
                order.append(ident)
                groups[ident] = (c, {})
            groups[ident][1][label] = c
    return [groups[ident] for ident in order]


def _size_rows(studies: dict) -> list[dict]:
    """One record per claim (key, packing) in the first study's order: its quote, group
    and, per size, verdict and measured figures; ``changed`` where the verdicts differ."""
    out = []
    for first, per in by_statement({label: s["claims"] for label, s in studies.items()}):
        rec = {k: first[k] for k in ("key", "packing", "quote", "group", "where")}
        rec["verdicts"] = {label: c["verdict"] for label, c in per.items()}
        rec["measured"] = {label: c["measured"] for label, c in per.items()}
        rec["changed"] = len(set(rec["verdicts"].values())) > 1 or len(per) < len(studies)
        out.append(rec)
    return out


def side_by_side_rows(records: list[dict], labels: list[str], cell) -> list[str]:
    """The rows of a table of statements by column (sizes, seeds): the ≠ mark of
    ``record["changed"]``, the quote cells, and per label ``cell(record, label)`` ->
    (verdict, note text) or None (a dash)."""
    rows = []
    for c in records:
        cells = []
        for label in labels:
            got = cell(c, label)
            if got is None:
                cells.append("<td>—</td>")
                continue
            verdict, note = got
            cells.append(f"<td class='measured'><span class='{_VERDICT_CLASS.get(verdict, '')}'>"
                         f"{html.escape(verdict)}</span><div class='note'>{html.escape(note) or '—'}</div></td>")
        rows.append(f"<tr><td class='changed'>{'≠' if c['changed'] else ''}</td>{_quote_cells(c)}"
                    f"{''.join(cells)}</tr>")
    return rows


def _write_sizes_report(out: str, comparison: dict) -> str:
    """``out/report.html`` of :func:`reproduce_sizes`."""
    labels = comparison["sizes"]
    sizes = "; ".join(f"<a href='{html.escape(comparison['reports'][label])}'>{html.escape(label)}</a>: "
                      + ", ".join(f"{html.escape(n)} {p}" for n, p in comparison["particles"][label].items())
                      for label in labels)
    counts = "".join(
        f"<tr><td>{html.escape(label)}</td>" + "".join(
            f"<td class='{_VERDICT_CLASS[v]}'>{n}</td>" for v, n in comparison["verdict_counts"][label].items())
        + "</tr>" for label in labels)
    verdict_names = list(next(iter(comparison["verdict_counts"].values())))
    changed = [c for c in comparison["claims"] if c["changed"]]
    parts = [
        "<h1>granmech: the paper's claims at several packing sizes</h1>",
        f"<p>{html.escape(comparison['mode'])} runs, {comparison['seconds']:.0f} s, granmech "
        f"{html.escape(comparison['version'])}, {html.escape(comparison['date'])}, seed {comparison['seed']}. The "
        "whole study (every case, run, analysis and claim of the single-size report) at each size, each with "
        f"its full report: {sizes} particles per case.</p>",
        "<h2>Verdicts per size</h2><table><tr><th>size</th>"
        + "".join(f"<th>{html.escape(v)}</th>" for v in verdict_names) + f"</tr>{counts}</table>",
        f"<p><b>{len(changed)}</b> of {len(comparison['claims'])} statements change their verdict with the size "
        "(marked ≠ below): a verdict at the paper's size that does not survive at a representative size is more "
        "likely a property of that packing than of the material.</p>",
        "<h2>Each statement at each size</h2><table class='claims'><tr><th class='changed'></th><th class='quote'>"
        "the paper says"
        "</th><th class='packing'>packing</th>"
        + "".join(f"<th>{html.escape(label)}</th>" for label in labels) + "</tr>",
    ]
    parts += side_by_side_rows(comparison["claims"], labels, lambda c, label: None if label not in c["verdicts"]
                               else (c["verdicts"][label], c["measured"][label]))
    parts.append("</table>")
    return _write_html(os.path.join(out, "report.html"), "granmech: claims by packing size", parts)


__all__ = [
    "CASES",
    "CLAIM_FIELDS",
    "CLAIM_GROUPS",
    "PAPER_TABLE3",
    "Case",
    "collect_measurements",
    "evaluate_claims",
    "hypotheses_moduli",
    "hypotheses_verdicts",
    "kinematic_curves",
    "parse_sizes",
    "reproduce",
    "reproduce_sizes",
    "strain_difference",
    "verdict_counts",
    "write_report",
]
