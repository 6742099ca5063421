"""What the study measures on its runs: the curves and stages read from the run
folders, the strain difference of two curves at equal stress ratio, and the
``measurements`` dict that :func:`granmech.study.claims.evaluate` judges
(:func:`collect_measurements`, :func:`evaluate_claims`).
"""

from __future__ import annotations

import os
import re

import numpy as np

from ..analysis import rising_branch
from .claims.statements import PAPER as _PAPER


#: the paper's Table 3 (packing C, frictional contacts) in Pa: (uniform strain,
#: simulation), from :data:`granmech.study.claims.statements.PAPER` (printed in kPa)
PAPER_TABLE3 = {k: (1e3 * us, 1e3 * sim) for k, (us, sim) in _PAPER["table3"].items()}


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
    """A JSON file of a run folder, with one-line errors (:func:`granmech.runs.folder.read_json`)."""
    from ..runs.folder import read_json

    return read_json(path)


def _stage_states(run_dir: str, method: str):
    """(stage, SystemState) of every stage in ``<method>/stages.json`` (state of the
    stage's increment, the file recomputed from its checkpoint if not kept)."""
    from ..runs.folder import load_state
    from ..runs.replay import materialize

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
    from ..runs.folder import method_finished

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
