"""The paper's checkable statements and the rules that judge them (pure functions).

Chang & Misra, "Application of uniform strain theory to heterogeneous granular
solids": every statement of the paper that a run can check gets

* a :class:`~granmech.study.claims.statements.Claim` -- the paper's own words
  (``quote``), where they stand (``where``), the rule in one sentence with its
  thresholds (``rule``), the verdict, the figures it used (``measured``), the packing,
  and a note;
* one function per statement (registered under its key in :data:`ALL_CLAIMS`) that takes
  plain numbers -- sequences over the stages 1-4, per-contact arrays, dicts of moduli
  -- and returns the Claim.

What lives here: :mod:`~granmech.study.claims.statements` (data: the verdicts, the
paper's tables as printed, each statement's quote, place and rule),
:mod:`~granmech.study.claims.rules` (the generic rules: comparisons beyond the noise,
point rules), :mod:`~granmech.study.claims.curves` (the statements about the
stress-strain curves, the moduli and the tables), :mod:`~granmech.study.claims.fields`
(the statements about a stage's fields: fabric, zeta, rotations, Lambda, rho), and in
this module the registry (:data:`ALL_CLAIMS`, :data:`PAPER_CHECKS`) and
:func:`evaluate`, which picks each statement's inputs out of one dict of measurements.

May import: :mod:`granmech.analysis` and :mod:`granmech.uncertainty` (pure numbers);
nothing that reads files or runs a model.

The verdicts are measurements (docs/conventions.md, "Verdicts are measurements"): a
comparison is decided only beyond the noise of its figures (:func:`above`,
:func:`rising`, :func:`small_against_spread`, on :mod:`granmech.uncertainty`), parts
are combined by :func:`combine_measured`, and inside the noise a verdict is
"undetermined".  The point rules of exact figures (:func:`close_then_deviate`,
:func:`within`, :func:`combine`) judge what has no sampling noise (the strain
differences of two curves, the paper's own tables); :func:`monotone_increase`,
:func:`near_zero`, :func:`similar`, :func:`greater` and :func:`spreads_per_component`
are kept for callers that compare points without errors.  Nothing here reads files
or runs a model:
:func:`evaluate` takes one dict of measurements, picks out what each statement needs
and says "not tested", naming the missing input, where it is absent.  Statements
that the paper's own tables check (Table 1 against the text's N = sum_n C_n, the
K_s/K_n of Table 2 and Eq. 31) are in :data:`PAPER_CHECKS`, judged by
:func:`check_paper`.

Verdicts: ``"holds"``, ``"partly"`` (one half of a two-part statement),
``"does not hold"``, ``"undetermined"`` (the figure lies inside its noise), ``"not
tested"``; ``"packing difference"`` for the paper's description of its own packing.

Reading of words (the choices the paper leaves open):

* "increases" over the stages is a least-squares slope over the stages positive
  beyond its 95 % interval (a trend, not strict monotonicity of noisy points); where
  the paper shows stages 1 and 4 only (Figs. 6, 7), stage 4 above stage 1 beyond the
  noise.
* "close" is a relative difference of at most 10 % (the paper's own "within 10%");
  "deviate rapidly" is more than 25 %.
* scatter of the contact force ratio rho is judged by a robust spread (the
  interquartile range, :func:`robust_spread`), not the standard deviation, which a
  few contacts near f_n = 0 dominate.

Quotes are copied from the paper's text; where a quote is split by a page or figure
break (or joins two sentences), its pieces are separated by ``" [...] "``.

The measurements dict read by :func:`evaluate` (every key optional)::

    "curve_differences": {case: {"stress_ratio": (L,), "difference": (L,)}}
        (US - sim)/sim of the axial strain at equal stress ratio (fractions), e.g.
        from :func:`granmech.study.measurements.strain_difference`; case "A-bonded", ...
    "curves": {case: {method: {"increment", "axial_strain", "stress_ratio",
               "sliding_fraction", "lost_fraction"}}}
        the columns of ``stress_strain.csv`` (arrays), method "simulation" /
        "uniform-strain"
    "stages": {case: {method: stages.json}}
        the stage summaries of :mod:`granmech.study.run_analysis` (keys "1"-"4", each with
        "increment", "stress", "fabric", "zeta", "rotation_increment", "lambda",
        "rho" statistics)
    "moduli": {case: {method: {"E_xx", "E_yy", "E_zz", "G_xy"}}}     Pa
    "packing_info": {case: {"coordination_number": float, ...}}
    "particle_stress_average": {case: {"weighted_mean": [(d, d)], "stress": [(d, d)]}}
        per stage, Eq. 21's volume-weighted mean of the particle stresses and Eq. 13's
        stress of the same contact forces (Pa)
    "contacts": {case: {method: {stage: {"rho": (C,), "angle": (C,),
                 "sliding": (C,) bool}}}}
        per-contact rho (Eq. 23), contact-normal angle atan2(n_y, n_x) in rad, and
        the sliding flags, at a stage ("1"-"4")
    "ks_variation": {ks_over_kn: largest |(US - sim)/sim| of the bonded curves}
    "friction_coefficient": tan(phi_mu) of the frictional runs (default tan 15 deg)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from functools import partial

import numpy as np

from .statements import Claim, PAPER, not_tested
from .curves import (bonded_ks_half_kn, bonded_within_10pct, coordination_number_A, frictional_low_high,
                     hertz_mindlin_ks_range, ks_range_similar, other_packings_similar, sliding_and_lost_increase,
                     sliding_at_ratio_1p5, table1_contacts_consistent, table3_absolute, table3_within_10pct)
from .fields import (bonded_displacement_linear, bonded_rho_exceeds_one, bonded_rho_less_scatter,
                     bonded_rotation_negligible, fit_good_stage2_worse_3_4, lambda_spread_increases,
                     minor_direction_contacts_disappear, particle_shear_grows, particle_shear_with_zero_mean,
                     particle_stress_mean_equals_stress, rho_similar_more_scatter_in_simulation,
                     rotation_mean_near_zero, rotation_std_increases, sliding_orientation_ranges,
                     stress_axis_material_axis, zeta_mean_near_zero, zeta_std_increases)


# ---------------------------------------------------------------- the registry
ALL_CLAIMS: dict[str, Callable[..., Claim]] = {
    "bonded_within_10pct": bonded_within_10pct,
    "table3_within_10pct": table3_within_10pct,
    "frictional_low_high_A": partial(frictional_low_high, "A"),
    "frictional_low_high_B": partial(frictional_low_high, "B"),
    "frictional_low_high_C": partial(frictional_low_high, "C"),
    "sliding_at_ratio_1p5": sliding_at_ratio_1p5,
    "sliding_and_lost_increase": sliding_and_lost_increase,
    "minor_direction_contacts_disappear": minor_direction_contacts_disappear,
    "zeta_std_increases": zeta_std_increases,
    "bonded_displacement_linear": bonded_displacement_linear,
    "rotation_mean_near_zero": rotation_mean_near_zero,
    "rotation_std_increases": rotation_std_increases,
    "lambda_spread_increases": lambda_spread_increases,
    "table3_absolute": table3_absolute,
    "coordination_number_A": coordination_number_A,
    "stress_axis_material_axis": stress_axis_material_axis,
    "fit_good_stage2_worse_3_4": fit_good_stage2_worse_3_4,
    "zeta_mean_near_zero": zeta_mean_near_zero,
    "bonded_rotation_negligible": bonded_rotation_negligible,
    "particle_stress_mean_equals_stress": particle_stress_mean_equals_stress,
    "particle_shear_with_zero_mean": particle_shear_with_zero_mean,
    "particle_shear_grows": particle_shear_grows,
    "rho_similar_more_scatter_in_simulation": rho_similar_more_scatter_in_simulation,
    "sliding_orientation_ranges": sliding_orientation_ranges,
    "bonded_rho_exceeds_one": bonded_rho_exceeds_one,
    "bonded_rho_less_scatter": bonded_rho_less_scatter,
    "other_packings_similar": other_packings_similar,
    "ks_range_similar": ks_range_similar,
}

#: Statements the paper's own numbers check (no run needed): key -> function of no
#: argument.  Kept apart from :data:`ALL_CLAIMS`, which judges a reproduction.
PAPER_CHECKS: dict[str, Callable[[], Claim]] = {
    "table1_contacts_consistent": table1_contacts_consistent,
    "hertz_mindlin_ks_range": hertz_mindlin_ks_range,
    "bonded_ks_half_kn": bonded_ks_half_kn,
}

#: the stages of Fig. 9 judged: those where the contacts carry shear (at the isotropic
#: stage 1 every rho is 0, and "more scatter" could never hold)
RHO_STAGES = ("2", "3", "4")

#: the stage claims compared across packings by ``other_packings_similar``
STAGE_CLAIMS = ("minor_direction_contacts_disappear", "zeta_std_increases", "lambda_spread_increases",
                "rotation_std_increases")


# ---------------------------------------------------------------- reading the measurements
class Missing(LookupError):
    """An input a statement needs is absent from the measurements (the message names it)."""


def _get(measurements: Mapping, *path):
    node, where = measurements, ""
    for key in path:
        where += f"[{key!r}]"
        if not isinstance(node, Mapping) or key not in node or node[key] is None:
            raise Missing(f"measurements{where}")
        node = node[key]
    return node


def _stage_values(stages: Mapping, what: str, stat: str | None, name: str, stage_keys=("1", "2", "3", "4")):
    out = []
    for s in stage_keys:
        item = _get({name: stages}, name, s, what) if stat is None else _get({name: stages}, name, s, what, stat)
        value = np.asarray(item, dtype=float)
        if not np.all(np.isfinite(value)):
            raise Missing(f"{name}[{s!r}][{what!r}]{'' if stat is None else f'[{stat!r}]'} (not finite)")
        out.append(item)
    return out


def _stage_se(stages: Mapping, what, stat: str, stage_keys=("1", "2", "3", "4")) -> list | None:
    """The bootstrap errors of ``stages[s][what][stat]`` (``stages[s][what]["se"][stat]``;
    for ``fabric_estimates``, ``[stat]["se"]``), None where a stage has none (older
    stage files).  ``what``: a key, or a path of keys (``("lambda", "xy")``)."""
    out = []
    for s in stage_keys:
        node = stages.get(s)
        for key in (what,) if isinstance(what, str) else what:
            node = node.get(key) if isinstance(node, Mapping) else None
        if not isinstance(node, Mapping):
            return None
        se = node.get(stat, {}).get("se") if what == "fabric_estimates" else node.get("se", {}).get(stat)
        if se is None:
            return None
        out.append(float(se))
    return out


def _fabric_estimate(stages: Mapping, name: str, stat: str, field: str = "value", stage_keys=("1", "2", "3", "4")):
    return [_get({name: stages}, name, s, "fabric_estimates", stat, field) for s in stage_keys]


def _stages_of(m: Mapping, case: str, method: str = "simulation") -> tuple[Mapping, str]:
    return _get(m, "stages", case, method), f"stages[{case!r}][{method!r}]"


def _lambda_stat(stages: Mapping, name: str, stat: str, components=None) -> dict[str, list]:
    """``{component: [stat at stages 1-4]}`` of Lambda (all components unless given)."""
    comps = list(_get({name: stages}, name, "1", "lambda")) if components is None else list(components)
    out = {}
    for c in comps:
        values = [float(_get({name: stages}, name, s, "lambda", c, stat)) for s in ("1", "2", "3", "4")]
        if not np.all(np.isfinite(values)):
            raise Missing(f"{name}[<stage>]['lambda'][{c!r}][{stat!r}] (not finite)")
        out[c] = values
    return out


def _strain_increments(curve: Mapping, increments: Sequence[int]) -> list[float]:
    inc = np.asarray(curve["increment"], dtype=int)
    eps = np.asarray(curve["axial_strain"], dtype=float)
    out = []
    for index in increments:
        rows = np.flatnonzero(inc == int(index))
        if rows.size == 0:
            raise Missing(f"curves: increment {index} not in the stress-strain table")
        k = int(rows[0])
        out.append(float(eps[k] - (eps[k - 1] if k > 0 else 0.0)))
    return out


def _contact_arrays(m: Mapping, case: str, method: str, stage: str) -> Mapping:
    return _get(m, "contacts", case, method, stage)


def _inputs_stage_claim(m: Mapping, key: str, case: str) -> dict:
    stages, name = _stages_of(m, case)
    if key == "minor_direction_contacts_disappear":
        return {"fabric_by_stage": _stage_values(stages, "fabric", None, name),
                "ratio_se": _stage_se(stages, "fabric_estimates", "axial_ratio")}
    if key == "stress_axis_material_axis":
        try:
            ci = _fabric_estimate(stages, name, "axis_angle", "ci95")
        except Missing:
            ci = None
        return {"fabric_by_stage": _stage_values(stages, "fabric", None, name), "angle_ci95": ci}
    if key == "zeta_std_increases":
        return {"zeta_std": _stage_values(stages, "zeta", "std", name),
                "zeta_std_se": _stage_se(stages, "zeta", "std")}
    if key == "fit_good_stage2_worse_3_4":
        out = {"zeta_std": _stage_values(stages, "zeta", "std", name), "zeta_std_se": _stage_se(stages, "zeta", "std")}
        try:
            bonded, bname = _stages_of(m, case.split("-")[0] + "-bonded")
            out["bonded_stage2"] = float(_stage_values(bonded, "zeta", "std", bname, ("2",))[0])
            se = _stage_se(bonded, "zeta", "std", ("2",))
            out["bonded_stage2_se"] = None if se is None else se[0]
        except Missing:
            pass
        return out
    if key == "lambda_spread_increases":
        std = _lambda_stat(stages, name, "std")
        ses = {c: _stage_se(stages, ("lambda", c), "std") for c in std}
        return {"lambda_std": std, "lambda_se": None if any(v is None for v in ses.values()) else ses}
    if key == "rotation_std_increases":
        return {"stds": _stage_values(stages, "rotation_increment", "std", name),
                "stds_se": _stage_se(stages, "rotation_increment", "std")}
    raise KeyError(key)


def _inputs(m: Mapping, key: str) -> dict:
    """The keyword arguments of claim ``key`` from the measurements (raises Missing)."""
    for reader in (_curve_inputs, _field_inputs):
        found = reader(m, key)
        if found is not None:
            return found
    raise KeyError(f"no inputs known for claim {key!r}")


def _curve_inputs(m: Mapping, key: str) -> dict | None:
    """:func:`_inputs` of the statements about the curves, moduli and packings (None: not one)."""
    if key == "bonded_within_10pct":
        table = _get(m, "curve_differences")
        diffs = {c.split("-")[0]: np.asarray(_get(table, c, "difference"), dtype=float)
                 for c in table if c.endswith("bonded")}
        diffs = {p: d for p, d in diffs.items() if d.size}
        if not diffs:
            raise Missing("measurements['curve_differences'][<packing>-bonded]['difference']")
        return {"differences": diffs}
    if key in ("table3_within_10pct", "table3_absolute"):
        return {"us": _get(m, "moduli", "C-frictional", "uniform-strain"),
                "sim": _get(m, "moduli", "C-frictional", "simulation")}
    if key.startswith("frictional_low_high_"):
        d = _get(m, "curve_differences", f"{key[-1]}-frictional")
        return {"stress_ratio": _get(d, "stress_ratio"), "difference": _get(d, "difference")}
    if key in ("sliding_at_ratio_1p5", "sliding_and_lost_increase"):
        c = _get(m, "curves", "A-frictional", "simulation")
        out = {"stress_ratio": _get(c, "stress_ratio"), "sliding_fraction": _get(c, "sliding_fraction"),
               "lost_fraction": _get(c, "lost_fraction")}
        if key == "sliding_at_ratio_1p5":
            info = m.get("packing_info", {}).get("A-frictional", {})
            out["n_contacts"] = info.get("n_contact_pairs")
        return out
    if key == "coordination_number_A":
        for case in ("A-bonded", "A-frictional"):
            try:
                return {"coordination_number": _get(m, "packing_info", case, "coordination_number")}
            except Missing:
                continue
        raise Missing("measurements['packing_info']['A-bonded' or 'A-frictional']['coordination_number']")
    if key == "other_packings_similar":
        verdicts: dict[str, dict] = {}
        for packing in ("A", "B", "C"):
            judged = {}
            for claim_key in STAGE_CLAIMS:
                if claim_key == "rotation_std_increases" and packing == "C":
                    continue  # 3-d rotations are stored as magnitudes: not the signed 2-d field of Fig. 6
                try:
                    judged[claim_key] = ALL_CLAIMS[claim_key](**_inputs_stage_claim(m, claim_key,
                                                                                   f"{packing}-frictional")).verdict
                except Missing:
                    continue
            if judged:
                verdicts[packing] = judged
        if "A" not in verdicts or len(verdicts) < 2:
            raise Missing("measurements['stages'] of A-frictional and of B- or C-frictional (simulation)")
        return {"verdicts": verdicts}
    if key == "ks_range_similar":
        return {"max_difference_by_ratio": _get(m, "ks_variation")}
    return None


def _field_inputs(m: Mapping, key: str) -> dict | None:
    """:func:`_inputs` of the statements about a stage's fields (None: not one)."""
    if key in ("minor_direction_contacts_disappear", "stress_axis_material_axis", "zeta_std_increases",
               "fit_good_stage2_worse_3_4", "lambda_spread_increases", "rotation_std_increases"):
        return _inputs_stage_claim(m, key, "A-frictional")
    if key == "bonded_displacement_linear":
        bonded, bname = _stages_of(m, "A-bonded")
        fr, fname = _stages_of(m, "A-frictional")
        return {"bonded_zeta_std": _stage_values(bonded, "zeta", "std", bname),
                "frictional_zeta_std": _stage_values(fr, "zeta", "std", fname),
                "bonded_se": _stage_se(bonded, "zeta", "std"), "frictional_se": _stage_se(fr, "zeta", "std")}
    if key == "rotation_mean_near_zero":
        st, name = _stages_of(m, "A-frictional")
        return {"means": _stage_values(st, "rotation_increment", "mean", name),
                "stds": _stage_values(st, "rotation_increment", "std", name),
                "mean_se": _stage_se(st, "rotation_increment", "mean")}
    if key == "zeta_mean_near_zero":
        st, name = _stages_of(m, "A-frictional")
        return {"means": _stage_values(st, "zeta", "mean", name), "mean_se": _stage_se(st, "zeta", "mean")}
    if key == "bonded_rotation_negligible":
        means, increments = {}, None
        for method in ("simulation", "uniform-strain"):
            st, name = _stages_of(m, "A-bonded", method)
            means[method] = _stage_values(st, "rotation_increment", "mean", name)
            if increments is None:
                # the rotations are those of the stage's field increment (stage 1: the first
                # deviatoric one, its state the isotropic start), so is the strain increment
                try:
                    idx = _stage_values(st, "field_increment", None, name)
                except Missing:
                    idx = _stage_values(st, "increment", None, name)
                increments = _strain_increments(_get(m, "curves", "A-bonded", method), idx)
        return {"mean_by_method": means, "strain_increment": increments}
    if key == "particle_stress_mean_equals_stress":
        avg = _get(m, "particle_stress_average", "A-frictional")
        return {"weighted_mean_stress": _get(avg, "weighted_mean"), "stress": _get(avg, "stress")}
    if key in ("particle_shear_with_zero_mean", "particle_shear_grows"):
        st, name = _stages_of(m, "A-frictional")
        lam = _lambda_stat(st, name, "std", ["xy"])["xy"]
        lam_se = _stage_se(st, ("lambda", "xy"), "std")
        if key == "particle_shear_grows":
            return {"shear_std": _stage_values(st, "particle_shear_xy", "std", name),
                    "shear_std_se": _stage_se(st, "particle_shear_xy", "std"), "lambda_xy_std": lam}
        stress = [np.asarray(s, dtype=float) for s in _stage_values(st, "stress", None, name)]
        normal = [float(np.trace(s)) for s in stress]
        return {"shear_stress": [float(s[0, 1]) for s in stress], "normal_sum": normal, "lambda_xy_std": lam,
                "lambda_xy_se": lam_se}
    if key == "rho_similar_more_scatter_in_simulation":
        rho_us, rho_sim, a_us, a_sim = [], [], [], []
        for s in RHO_STAGES:
            cu = _contact_arrays(m, "A-frictional", "uniform-strain", s)
            cs = _contact_arrays(m, "A-frictional", "simulation", s)
            rho_us.append(_get(cu, "rho"))
            rho_sim.append(_get(cs, "rho"))
            a_us.append(cu.get("angle"))
            a_sim.append(cs.get("angle"))
        with_angles = all(a is not None for a in a_us + a_sim)
        return {"rho_us": rho_us, "rho_sim": rho_sim, "angle_us": a_us if with_angles else None,
                "angle_sim": a_sim if with_angles else None, "stages": list(RHO_STAGES)}
    if key == "sliding_orientation_ranges":
        c = _contact_arrays(m, "A-frictional", "simulation", "4")
        rho = np.asarray(_get(c, "rho"), dtype=float)
        carrying = np.isfinite(rho)
        sliding = np.asarray(c["sliding"], dtype=bool) if c.get("sliding") is not None else np.abs(rho) >= 1 - 1e-6
        return {"angle": np.asarray(_get(c, "angle"), dtype=float)[carrying], "sliding": sliding[carrying]}
    if key == "bonded_rho_exceeds_one":
        st, name = _stages_of(m, "A-bonded")
        return {"rho_min": _stage_values(st, "rho", "min", name), "rho_max": _stage_values(st, "rho", "max", name)}
    if key == "bonded_rho_less_scatter":
        mu = m.get("friction_coefficient", math.tan(math.radians(PAPER["table2"]["A"]["phi_mu"])))
        return {"rho_bonded": _get(_contact_arrays(m, "A-bonded", "simulation", "3"), "rho"),
                "rho_frictional": _get(_contact_arrays(m, "A-frictional", "simulation", "3"), "rho"),
                "friction_coefficient": mu}
    return None


def evaluate(measurements: Mapping) -> list[Claim]:
    """Judge every statement of :data:`ALL_CLAIMS` on ``measurements``.

    Parameters
    ----------
    measurements : dict
        See the module docstring for the keys; every key is optional.

    Returns
    -------
    list of Claim
        In the registry's order; a statement whose inputs are absent (or not finite)
        is "not tested", its note naming the missing input.
    """
    out = []
    for key, fn in ALL_CLAIMS.items():
        try:
            kwargs = _inputs(measurements, key)
        except Missing as exc:
            out.append(not_tested(key, f"missing input: {exc}"))
            continue
        out.append(fn(**kwargs))
    return out


def check_paper() -> list[Claim]:
    """The statements of :data:`PAPER_CHECKS`, judged on the paper's own tables."""
    return [fn() for fn in PAPER_CHECKS.values()]
