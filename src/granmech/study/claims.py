"""The paper's checkable statements and the rules that judge them (pure functions).

Chang & Misra, "Application of uniform strain theory to heterogeneous granular
solids": every statement of the paper that a run can check gets

* a :class:`Claim` -- the paper's own words (``quote``), where they stand (``where``),
  the rule in one sentence with its thresholds (``rule``), the verdict, the figures it
  used (``measured``), the packing, and a note;
* one function per statement (registered under its key in :data:`ALL_CLAIMS`) that takes
  plain numbers -- sequences over the stages 1-4, per-contact arrays, dicts of moduli
  -- and returns the Claim.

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
        from :func:`granmech.study.reproduce.strain_difference`; case "A-bonded", ...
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
from dataclasses import dataclass
from functools import partial

import numpy as np

from ..analysis import rising_branch
from ..uncertainty import (ABOVE, BELOW, BOOTSTRAP_SAMPLES, BOOTSTRAP_SEED, Z95, bootstrap, compare, fraction_error,
                           slope_fit, trend)
from ..uncertainty import UNDETERMINED as UNDETERMINED_OUTCOME

HOLDS, PARTLY, FAILS, NOT_TESTED = "holds", "partly", "does not hold", "not tested"
#: the difference a verdict rests on lies inside its noise (bootstrap or binomial
#: errors, :mod:`granmech.uncertainty`): a win for neither side
UNDETERMINED = "undetermined"
#: the paper describes its packing, not a behaviour: ours is compared, not judged
PACKING_DIFFERENCE = "packing difference"
VERDICTS = (HOLDS, PARTLY, FAILS, UNDETERMINED, NOT_TESTED, PACKING_DIFFERENCE)
#: the verdicts of statements about behaviour (counted in the report's totals)
CLAIM_VERDICTS = (HOLDS, PARTLY, FAILS, UNDETERMINED, NOT_TESTED)

#: "close": |relative difference| at most this (the paper's own "within 10%")
CLOSE = 0.10
#: "deviate rapidly": |relative difference| above this
DEVIATE = 0.25
#: tolerance of Table 3's absolute values (see :func:`table3_absolute`)
TABLE3_ABSOLUTE_REL = 0.25
#: Eq. 21 to round-off: relative to Delta sigma_mm
ROUND_OFF = 1e-9

# ---------------------------------------------------------------- the paper's numbers
#: The paper's tables, as printed.  Table 1 (``table1``): per packing the particle
#: diameter (m) and number of particles, the number of contacts N = sum_n C_n, the
#: coordination number, the area (m^2, 2-d) or volume (m^3, 3-d), the void ratio.
#: Table 2 (``table2``): G_g (kPa), nu_g, phi_mu (deg) of the frictional contacts and
#: K_n, K_s (N/m) of the bonded ones.  Table 3 (``table3``, packing C, frictional,
#: kPa): modulus -> (uniform strain method, computer simulation).
PAPER = {
    "table1": {
        "A": {"diameter": 12.7e-3, "n_particles": 276, "n_contacts": 1414, "coordination_number": 5.12,
              "area_or_volume": 3.61e-2, "void_ratio": 0.117, "dim": 2},
        "B": {"diameter": 12.7e-3, "n_particles": 278, "n_contacts": 2094, "coordination_number": 5.17,
              "area_or_volume": 3.8e-2, "void_ratio": 0.108, "dim": 2},
        "C": {"diameter": 0.6e-3, "n_particles": 25, "n_contacts": 490, "coordination_number": 5.16,
              "area_or_volume": 5.83e-9, "void_ratio": 0.5, "dim": 3},
    },
    "table2": {
        "A": {"G_g": 2.1e6, "nu_g": 0.1, "phi_mu": 15.0, "K_n": 17.5e5, "K_s": 8.8e5},
        "B": {"G_g": 2.1e6, "nu_g": 0.1, "phi_mu": 15.0, "K_n": 17.5e5, "K_s": 8.8e5},
        "C": {"G_g": 29e6, "nu_g": 0.2, "phi_mu": 15.0, "K_n": 17.5e5, "K_s": 8.8e5},
    },
    "table3": {"E_xx": (5.49e5, 5.14e5), "E_yy": (5.39e5, 5.63e5), "E_zz": (5.21e5, 5.44e5),
               "G_xy": (2.68e5, 2.59e5)},
    "table3_unit": "kPa",
    "table3_packing": "C",
}


def table3_relative_differences(table3: Mapping[str, tuple[float, float]] | None = None) -> dict[str, float]:
    """(US - sim)/sim of Table 3 (packing C) from the printed values, fractions.

    From the paper's numbers: E_xx +6.8 %, E_yy -4.3 %, E_zz -4.2 %, G_xy +3.5 %.
    """
    table3 = PAPER["table3"] if table3 is None else table3
    return {k: (us - sim) / sim for k, (us, sim) in table3.items()}


def table1_consistency(table1: Mapping[str, dict] | None = None) -> dict[str, dict]:
    """What Table 1's columns imply about each other, per packing.

    ``contacts_per_particle`` = N / particles (Z if N = sum_n C_n, as the text says);
    ``particles_for_z`` = N / Z; ``solid`` the solid area/volume of the printed count of
    particles of the printed diameter (one size; B's second size is not printed) and
    ``implied_void_ratio`` = area_or_volume / solid - 1.
    """
    table1 = PAPER["table1"] if table1 is None else table1
    out = {}
    for name, row in table1.items():
        r = row["diameter"] / 2.0
        one = math.pi * r ** 2 if row["dim"] == 2 else 4.0 / 3.0 * math.pi * r ** 3
        solid = row["n_particles"] * one
        out[name] = {"contacts_per_particle": row["n_contacts"] / row["n_particles"],
                     "particles_for_z": row["n_contacts"] / row["coordination_number"],
                     "solid": solid, "implied_void_ratio": row["area_or_volume"] / solid - 1.0}
    return out


# ---------------------------------------------------------------- the claim record
@dataclass(frozen=True)
class Claim:
    """One statement of the paper with its verdict.

    Attributes
    ----------
    key : str
        Stable identifier (the key of :data:`ALL_CLAIMS`).
    quote : str
        The paper's exact words; pieces split by a page break are joined by " [...] ".
    where : str
        Section, figure or table of the paper.
    rule : str
        The rule, in one sentence with its thresholds.
    verdict : str
        One of :data:`VERDICTS`.
    measured : str
        The figures the verdict used ("" when not tested).
    packing : str
        Which packing / case ("A-frictional", ..., or "all").
    note : str
        Anything a reader needs beside the verdict (why not tested, caveats).
    figure : float
        The deciding figure: the one number the verdict turns on (NaN where there is
        none), compared over seeds by the ensemble (:mod:`granmech.ensembles.seeds`).
    threshold : float
        Where the deciding figure flips the verdict (NaN: none).
    holds_above : bool
        True if the statement holds on the side above ``threshold``, False below.
    """

    key: str
    quote: str
    where: str
    rule: str
    verdict: str
    measured: str
    packing: str
    note: str = ""
    figure: float = math.nan
    threshold: float = math.nan
    holds_above: bool = True

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict {self.verdict!r} is not one of {VERDICTS}")


@dataclass(frozen=True)
class _Statement:
    quote: str
    where: str
    rule: str
    packing: str


_S = "section 'Stress-Strain Curves'"
STATEMENTS: dict[str, _Statement] = {
    # ------------------------------------------------------ today's claims
    "bonded_within_10pct": _Statement(
        "For packings with bonded contacts, the difference of the results from the micro-structural continuum and "
        "the computer simulation methods is within 10% at all levels of deviatoric stress.",
        f"Fig. 2(a, b), {_S}",
        "holds if |(US - sim)/sim| of the axial strain (from the isotropic state both methods start the "
        "deviatoric loading from: the confinement is not deviatoric stress) at equal stress ratio is <= 10 % (the "
        "paper's number) at every common stress level of every bonded packing; partly if so for some packings "
        "only; does not hold if for none",
        "A-, B-, C-bonded"),
    "table3_within_10pct": _Statement(
        "For example, the initial [...] moduli for the 3-d packing computed under the initial confining "
        "pressure based on the two "
        "methods are within 10% of each other, as shown in Table 3",
        f"Table 3, {_S}",
        "holds if |(US - sim)/sim| <= 10 % for each of E_xx, E_yy, E_zz, G_xy; partly if for some; "
        "does not hold if for none",
        "C-frictional"),
    **{f"frictional_low_high_{packing}": _Statement(
        "For packings with frictional contacts, the stress-strain curves obtained from the two methods match "
        "closely at low stress levels. [...] However, at higher stress levels the stress-curves obtained from "
        "the two methods deviate rapidly.",
        f"Fig. 2({figure}), {_S}",
        "axial strain from the isotropic state; close: max |(US - sim)/sim| <= 10 % (the paper's 'within 10%' "
        "of the same section) at stress ratios <= 1.5 (its 'stress ratio ~ 1.5'); deviate: max > 25 % above 1.5 "
        "(our reading of 'rapidly': more than twice 'close'); holds if both, partly if one, does not hold if "
        "neither",
        f"{packing}-frictional") for packing, figure in (("A", "a"), ("B", "a"), ("C", "b"))},
    "sliding_at_ratio_1p5": _Statement(
        "For the stress ratio of about 1.5, the number of contacts sliding are within 5% of the total contacts "
        "while no contact has been lost.",
        f"Fig. 3(a), {_S}",
        "at stress ratio 1.5 (interpolated on the rising branch of the simulation): sliding fraction <= 5 % (the "
        "paper's numbers) beyond its binomial 95 % interval over the contacts (straddling 5 %: undetermined) and "
        "lost fraction = 0 (a count); holds if both, partly if one, does not hold if neither",
        "A-frictional"),
    "sliding_and_lost_increase": _Statement(
        "As the stress ratio increases, the percentages of both contacts sliding and contacts lost increase.",
        f"Fig. 3(a), {_S}",
        "the least-squares slope of each fraction against the stress ratio, over the increments of the rising "
        "branch from 1.5 to the peak, is positive beyond its 95 % interval (a trend, not strict monotonicity of "
        "noisy points); holds if both, partly if one rises and the other falls, undetermined if a slope lies "
        "inside its noise",
        "A-frictional"),
    "minor_direction_contacts_disappear": _Statement(
        "With the increase of the deviatoric loading, the contacts along the minor principal direction "
        "continually disappear.",
        f"Fig. 3(b), {_S}",
        "the fabric ratio F_axial / mean F_lateral rises over stages 1-4: its least-squares slope against the "
        "stage positive beyond its 95 % interval (bootstrap errors over the contacts); falling: does not hold; "
        "inside the noise: undetermined",
        "A-frictional"),
    "zeta_std_increases": _Statement(
        "As the loading progresses, the distribution in Fig. 5 indicates an increase of standard deviation of "
        "coefficient ζ",
        "Fig. 5, section 'Displacement Field in Packing'",
        "the std of zeta (Eq. 18) rises over stages 1-4: its least-squares slope against the stage positive "
        "beyond its 95 % interval (bootstrap errors over the particles); falling: does not hold; inside the "
        "noise: undetermined",
        "A-frictional"),
    "bonded_displacement_linear": _Statement(
        "In contrast, the displacement field obtained for the packings with bonded contacts is found to be "
        "fairly linear at all stress levels (Sharma 1989).",
        "section 'Displacement Field in Packing'",
        "'in contrast' to the frictional field: the bonded std of zeta does not rise over stages 1-4 (its slope "
        "not positive beyond its 95 % interval) and is below the frictional one at stages 3 and 4 beyond the "
        "noise (the paper gives no number for 'fairly linear'); holds if both, partly if one, undetermined where "
        "a comparison lies inside its noise",
        "A-bonded"),
    "rotation_mean_near_zero": _Statement(
        "From Fig. 6 it can be seen that the mean particle rotation is almost zero at the all stages of loading.",
        "Fig. 6, section 'Particle Rotations'",
        "|mean| <= 0.2 std of the incremental particle rotations (a fifth of the width of Fig. 6's histogram: "
        "our reading, no number in the paper) at each stage 1-4, the 95 % interval of the mean below the limit "
        "(above: does not; straddling: undetermined); holds if at all, partly if at some, does not hold if at none",
        "A-frictional"),
    "rotation_std_increases": _Statement(
        "However, from Fig. 6 it is seen that the standard deviation of the particle rotations increases "
        "slightly with stress level.",
        "Fig. 6, section 'Particle Rotations'",
        "the std of the incremental particle rotations (each stage's probe increment) is larger at stage 4 than "
        "at stage 1 (the stages of Fig. 6) beyond the 95 % interval of the difference (bootstrap over the "
        "particles); inside it: undetermined",
        "A-frictional"),
    "lambda_spread_increases": _Statement(
        "As expected, the stress field becomes increasingly heterogeneous with loading.",
        "Fig. 7, section 'Stress in Packing'",
        "holds if the std of every component of Lambda (Eq. 22) is larger at stage 4 than at stage 1 (the stages "
        "of Fig. 7) beyond the 95 % interval of the difference (bootstrap over the particles); partly if only "
        "the norm of the std tensor (off-diagonal counted twice) is; does not hold if the norm falls beyond its "
        "noise; undetermined otherwise",
        "A-frictional"),
    # ------------------------------------------------------ statements new to the report
    "table3_absolute": _Statement(
        "TABLE 3. Initial Moduli for 3-d Packing C",
        "Table 3",
        f"holds if each of the 8 moduli (E_xx, E_yy, E_zz, G_xy by both methods) is within "
        f"{100 * TABLE3_ABSOLUTE_REL:g} % of the printed value; partly if some are; does not hold if none",
        "C-frictional"),
    "coordination_number_A": _Statement(
        "The coordination number of the packing A is 5.1.",
        "section 'Particle Rotations' (and Table 1)",
        "not judged: the paper describes its packing; ours is reported beside it as a packing difference "
        "(coordination number over all particles, Table 1's count)",
        "A"),
    "stress_axis_material_axis": _Statement(
        "This result is expected, because the stress axis coincides with the material axis, as can be seen "
        "from the contact normal distribution shown in Fig. 3.",
        "Fig. 3(b), section 'Particle Rotations'",
        "at every loaded stage 2-4 the fabric tensor has a principal axis within 10 deg of the load axis: the "
        "bootstrap 95 % interval of that angle over the contacts below 10 deg (above: does not; straddling: "
        "undetermined, a fabric as isotropic as its noise); 10 deg is our reading, the paper gives no number; "
        "holds if at all, partly if at some, does not hold if at none",
        "A-frictional"),
    "fit_good_stage2_worse_3_4": _Statement(
        "While in stage 2 [see Figs. 4(a) and (b)] the least-squares approximation agrees quite well with the "
        "displacement field from computer simulation, the agreement increasingly deteriorates for stages 3 "
        "and 4.",
        "Fig. 4, section 'Displacement Field in Packing'",
        "good: the std of zeta at stage 2 not above the bonded packing's at stage 2 beyond the noise (the paper "
        "gives no number for 'quite well'; its anchor is the bonded field, 'fairly linear at all stress levels'); "
        "increasingly worse: the slope of std zeta over stages 2, 3, 4 positive beyond its 95 % interval; holds "
        "if both, partly if one, undetermined where a part lies inside its noise",
        "A-frictional"),
    "zeta_mean_near_zero": _Statement(
        "ζ over all the particles is expected to be close to zero.",
        "Eqs. 18-19, section 'Displacement Field in Packing'",
        "|mean zeta| <= 10 (zeta is in % of Delta U: a tenth of the spread of |Delta u|; the paper gives no "
        "number) at each stage 1-4, the 95 % interval of the mean below 10 (above: does not; straddling: "
        "undetermined); holds if at all, partly if at some, does not hold if at none",
        "A-frictional"),
    "bonded_rotation_negligible": _Statement(
        "For packing A with bonded contacts under the same loading condition, the mean particle rotation is "
        "found, as expected, to be negligibly small from computer simulation and micro-structural continuum "
        "methods.",
        "section 'Particle Rotations'",
        "|mean incremental rotation| (rad) <= 0.05 |axial strain increment| at each stage, for each method (our "
        "reading of 'negligibly small': a twentieth of the increment's strain, the scale of a rotation it could "
        "drive; the paper gives no number); holds if for both methods at every stage, partly if for one method, "
        "does not hold otherwise",
        "A-bonded"),
    "particle_stress_mean_equals_stress": _Statement(
        "It can be easily shown that the mean stress defined in Eq. 13 is same as the average of particle "
        "stresses given by",
        "Eqs. 20-21, section 'Stress in Packing'",
        f"holds if |(1/V) sum_n V_s(1+e) sigma^n - sigma| / |sigma| <= {ROUND_OFF:g} (round-off; Frobenius "
        "norms, sigma of Eq. 13 from the same contact forces) at every stage; does not hold otherwise",
        "A-frictional"),
    "particle_shear_with_zero_mean": _Statement(
        "Another interesting observation from this result is the presence of shear stresses at particles even "
        "though the mean shear stress is zero.",
        "Fig. 7, section 'Stress in Packing'",
        "mean shear zero: |sigma_xy| <= 0.01 |sigma_mm|; shear at particles present: std Lambda_xy >= 0.05 (our "
        "reading: a spread of 5 % of sigma_mm, visible on Fig. 7's axes) beyond its 95 % interval; at every "
        "stage; holds if both, partly if one, does not hold if neither",
        "A-frictional"),
    "particle_shear_grows": _Statement(
        "Moreover, the magnitude of particle shear stresses increases with the loading.",
        "Fig. 7, section 'Stress in Packing'",
        "the std over the particles of their shear stress sigma^n_xy (Eq. 20, Pa: the magnitude the text speaks "
        "of) is larger at stage 4 than at stage 1 (the stages of Fig. 7) beyond the 95 % interval of the "
        "difference (bootstrap over the particles); inside it: undetermined",
        "A-frictional"),
    "rho_similar_more_scatter_in_simulation": _Statement(
        "The general trend of dis- [...] tribution of ρ is similar for both methods; however, large scatter is "
        "observed in the computer simulation method.",
        "Fig. 9, section 'Contact Forces'",
        "at the stages where the contacts carry shear (2-4: at the isotropic stage 1 every rho is 0): similar: "
        "the median rho in 12 orientation bins of 15 deg differs between methods by at most half the larger RMS "
        "of the two trends (our reading, no number in the paper); more scatter: the interquartile range of rho "
        "about its own trend larger in the simulation beyond the 95 % interval of the difference (bootstrap over "
        "the contacts); holds if both at every stage, partly if one, undetermined where the scatter difference "
        "lies inside its noise",
        "A-frictional"),
    "sliding_orientation_ranges": _Statement(
        "The results show the presence of distinct ranges of orientations along which the contacts are sliding.",
        "Fig. 9, section 'Contact Forces'",
        "in 12 orientation bins of 15 deg, the 4 bins with the largest sliding fraction hold >= 2 times their "
        "share of the contacts in sliding contacts (uniform sliding: 1; 2 and 1.5 are our reading, the paper "
        "gives no number); holds if the 95 % interval of that enrichment (bootstrap over the contacts) lies at "
        ">= 2, partly if within [1.5, 2), does not hold if below 1.5, undetermined where it straddles a limit",
        "A-frictional, stage 4"),
    "bonded_rho_exceeds_one": _Statement(
        "For packing A with bonded contact, the contact force ratio ρ defined in Eq. 23 can be greater than 1.",
        "Fig. 10, section 'Contact Forces'",
        "holds if rho = f_s/f_n > 1 at some contact at some stage; partly if only rho < -1 occurs (|rho| > 1 "
        "on the negative side); does not hold otherwise",
        "A-bonded"),
    "bonded_rho_less_scatter": _Statement(
        "In the case of bonded contacts, it is found that the scatter of the contact force ratio is lower than "
        "that of the frictional contacts as shown in Fig. 10 for the stage 3 of the stress-strain curve.",
        "Fig. 10, section 'Contact Forces'",
        "holds if the interquartile range of bonded rho (f_s/f_n) at stage 3 is below that of frictional rho "
        "(f_s/(f_n tan phi)) and below that of the frictional f_s/f_n, each beyond the 95 % interval of the "
        "difference (bootstrap over the contacts); partly if only the first; undetermined if the first lies "
        "inside its noise; does not hold otherwise",
        "A-bonded vs A-frictional, stage 3"),
    "other_packings_similar": _Statement(
        "The subsequent results are discussed for packing A only; however, similar behavior was found for the "
        "other packings as well.",
        "section 'Variation of Micro-mechanical Quantities in Packing'",
        "the stage claims (fabric, zeta std, Lambda spread; rotation std in 2-d) judged for B and C get the "
        "verdict they get for A, compared where both are decided (not 'undetermined'): holds if all agree, partly "
        "if at least half do, does not hold otherwise",
        "B-, C-frictional vs A-frictional"),
    "ks_range_similar": _Statement(
        "Other values of K_s ranging from $0.5K_n$ to K_n have been used and found to give similar results.",
        "Table 2, section 'Packing and Loading Conditions'",
        "with bonded runs at K_s/K_n = 0.5 and 1 (and any between): holds if each keeps the bonded methods "
        "within 10 % at all stress levels; partly if some do or the range is not covered; does not hold if none",
        "bonded"),
    "table1_contacts_consistent": _Statement(
        "The total number of contacts N is obtained as $\\sum_n C_n$, where C_n is the number of contacts for "
        "the n th particle and the summation is carried over all the particles.",
        "Table 1, section 'Packing and Loading Conditions'",
        "with N = sum_n C_n the coordination number is N / particles: holds if Table 1's Z equals it within "
        "0.01 for every packing, partly for some, does not hold for none",
        "A, B, C (paper only)"),
    "hertz_mindlin_ks_range": _Statement(
        "It is noted that, for Hertz-Mindlin contact, the value of K_s is within the range of $0.66K_n$ to K_n "
        "when the contact shear force is absent.",
        "Eqs. 25, 29, 31 and Table 2",
        "K_s/K_n = C_2 = 2(1 - nu)/(2 - nu) (Eq. 31) at f_s = 0 lies in [0.66, 1] for Table 2's nu and for every "
        "nu in [0, 0.5]: holds if both, partly if only Table 2's",
        "A, B, C (paper only)"),
    "bonded_ks_half_kn": _Statement(
        "For the bonded contact, K_s is chosen to be $0.5K_n$ for the examples in Table 2.",
        "Table 2",
        "holds if Table 2's K_s / K_n is 0.5 to the printed precision (within 1 %)",
        "A, B, C (paper only)"),
}


def _claim(key: str, verdict: str, measured: str, note: str = "", decide: tuple | None = None) -> Claim:
    """The Claim of ``key``; ``decide``: (figure, threshold, holds_above), the deciding figure."""
    s = STATEMENTS[key]
    figure, threshold, holds_above = decide if decide is not None else (math.nan, math.nan, True)
    return Claim(key, s.quote, s.where, s.rule, verdict, measured, s.packing, note, float(figure), float(threshold),
                 bool(holds_above))


def not_tested(key: str, reason: str) -> Claim:
    """The Claim of ``key`` with verdict "not tested" and ``reason`` as its note."""
    return _claim(key, NOT_TESTED, "", reason)


# ---------------------------------------------------------------- generic rules
def _finite(values) -> np.ndarray:
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 0:
        raise ValueError("no values: give at least one number")
    return a


def _fmt(values, digits: int = 3) -> str:
    return ", ".join(f"{v:.{digits}g}" for v in np.asarray(values, dtype=float).ravel())


def combine(flags: Sequence[bool]) -> str:
    """holds if every flag is true, partly if some are, does not hold if none."""
    flags = [bool(f) for f in flags]
    if not flags:
        raise ValueError("combine needs at least one flag")
    return HOLDS if all(flags) else (PARTLY if any(flags) else FAILS)


def combine_measured(flags: Sequence[bool | None]) -> str:
    """The verdict of parts each decided beyond its noise (True/False) or not (None).

    holds if every part holds; partly if some hold and some do not; does not hold if
    none holds and at least one is decided against; undetermined if the decided parts
    all hold but some part is inside its noise (or none is decided).
    """
    flags = list(flags)
    if not flags:
        raise ValueError("combine_measured needs at least one flag")
    decided = [bool(f) for f in flags if f is not None]
    if any(decided) and not all(decided):
        return PARTLY
    if decided and not any(decided):
        return FAILS
    return HOLDS if len(decided) == len(flags) else UNDETERMINED


def _flag(outcome: str, want: str = ABOVE) -> bool | None:
    """True if ``outcome`` (:mod:`granmech.uncertainty`) is ``want``, None if
    undetermined, False if the opposite."""
    return None if outcome == UNDETERMINED_OUTCOME else outcome == want


def _log_ratio(a: float, b: float) -> float:
    """log10(a / b): the deciding figure of "a larger than b" (a ratio's spread over seeds
    is lopsided; its logarithm's is not); +-inf where one of them is 0."""
    a, b = float(a), float(b)
    if a <= 0 or b <= 0:
        return math.inf if a > 0 else -math.inf if b > 0 else math.nan
    return math.log10(a / b)


def _pm(value: float, half: float, digits: int = 3) -> str:
    return f"{value:.{digits}g} ± {half:.{digits - 1}g}" if half > 0 else f"{value:.{digits}g}"


def _ses(ses, n: int) -> list:
    return [None] * n if ses is None else list(ses)


def rising(values: Sequence[float], ses: Sequence[float] | None = None, labels: Sequence[str] | None = None,
           what: str = "") -> tuple[bool | None, str]:
    """Does a statistic rise over the stages beyond its noise?  The least-squares slope
    against the stage index with its 95 % interval (:func:`granmech.uncertainty.trend`).

    Returns (True rising / False falling / None inside the noise, measured text)."""
    v = _finite(values)
    labels = [str(k + 1) for k in range(v.size)] if labels is None else [str(x) for x in labels]
    e = _ses(ses, v.size)
    outcome, slope, half = trend(v, e)
    pts = "; ".join(f"{lab}: {_pm(x, Z95 * (se or 0.0))}" for lab, x, se in zip(labels, v, e))
    word = {ABOVE: "rising", BELOW: "falling"}.get(outcome, "no trend beyond the noise")
    return _flag(outcome), f"{what}{pts}; slope per stage {_pm(slope, half)} ({word})"


def above(a: float, se_a: float | None, b: float, se_b: float | None, names: tuple[str, str] = ("a", "b"),
          ) -> tuple[bool | None, str]:
    """Is ``a`` above ``b`` beyond the noise (:func:`granmech.uncertainty.compare`)?"""
    outcome, d, half = compare(a, se_a, b, se_b)
    word = {ABOVE: ">", BELOW: "<"}.get(outcome, "~")
    return _flag(outcome), (f"{names[0]} {_pm(float(a), Z95 * (se_a or 0.0))} {word} {names[1]} "
                            f"{_pm(float(b), Z95 * (se_b or 0.0))}")


def both(first: str, second: str) -> str:
    """Verdict of a two-part statement: holds if both parts hold, partly if at least one
    holds or is partly, does not hold if neither."""
    if first == HOLDS and second == HOLDS:
        return HOLDS
    if HOLDS in (first, second) or PARTLY in (first, second):
        return PARTLY
    return FAILS


def monotone_increase(values: Sequence[float], labels: Sequence[str] | None = None,
                      tol: float = 0.0) -> tuple[str, str]:
    """Does a quantity increase over all the stages?

    Parameters
    ----------
    values : sequence of float, (S,), S >= 2
        The quantity at each stage, in order.
    labels : sequence of str, optional
        The stage names (default "1", "2", ...).
    tol : float
        Relative margin: a step counts as an increase if ``v[k+1] > v[k] + tol |v[k]|``.

    Returns
    -------
    verdict, measured : str
        holds if every step increases; partly if the last value exceeds the first
        (by the margin) but some step does not; does not hold otherwise.
    """
    v = _finite(values)
    if v.size < 2:
        raise ValueError("monotone_increase needs at least two stages")
    labels = [str(k + 1) for k in range(v.size)] if labels is None else [str(x) for x in labels]
    if len(labels) != v.size:
        raise ValueError("labels and values differ in length")
    steps = v[1:] > v[:-1] + tol * np.abs(v[:-1])
    text = "; ".join(f"{lab}: {x:.3g}" for lab, x in zip(labels, v))
    if np.all(steps):
        return HOLDS, text + " (increasing)"
    falls = [f"{labels[k]}->{labels[k + 1]}" for k in np.flatnonzero(~steps)]
    if v[-1] > v[0] + tol * abs(v[0]):
        return PARTLY, text + f" (not monotone: no increase {', '.join(falls)})"
    return FAILS, text + " (does not end higher)"


def close_then_deviate(diffs_at_low: Sequence[float], diffs_at_high: Sequence[float],
                       close: float = CLOSE, deviate: float = DEVIATE) -> tuple[str, str]:
    """Two methods close at low stress and deviating at high stress; both halves tested.

    Parameters
    ----------
    diffs_at_low, diffs_at_high : sequence of float
        Relative differences (fractions) at the low and at the high stress levels.
    close : float
        "Close": every ``|diff|`` at low stress at most this (default 10 %).
    deviate : float
        "Deviate rapidly": the largest ``|diff|`` at high stress above this (default 25 %).

    Returns
    -------
    verdict, measured : str
        holds if close and deviating, partly if one of the two, does not hold if neither.
    """
    low = float(np.max(np.abs(_finite(diffs_at_low))))
    high = float(np.max(np.abs(_finite(diffs_at_high))))
    is_close, deviates = low <= close, high > deviate
    text = (f"low stress: largest |diff| {100 * low:.1f}% ({'close' if is_close else 'not close'}, limit "
            f"{100 * close:g}%); high stress: {100 * high:.1f}% ({'deviates' if deviates else 'does not deviate'}, "
            f"limit {100 * deviate:g}%)")
    return combine([is_close, deviates]), text


def near_zero(mean: float, scale: float, tol: float) -> tuple[str, str]:
    """holds if ``|mean| <= tol |scale|``, else does not hold."""
    ok = abs(float(mean)) <= tol * abs(float(scale))
    return (HOLDS if ok else FAILS), f"|{float(mean):.3g}| {'<=' if ok else '>'} {tol:g} x {abs(float(scale)):.3g}"


def within(value: float, target: float, rel: float) -> tuple[str, str]:
    """holds if ``|value - target| <= rel |target|``, else does not hold."""
    value, target = float(value), float(target)
    d = (value - target) / target if target else math.inf
    ok = abs(value - target) <= rel * abs(target)
    return (HOLDS if ok else FAILS), f"{value:.4g} vs {target:.4g} ({100 * d:+.1f}%, limit {100 * rel:g}%)"


def similar(a: float, b: float, rel: float) -> tuple[str, str]:
    """holds if ``|a - b| <= rel max(|a|, |b|)`` (two zeros are similar), else does not hold."""
    a, b = float(a), float(b)
    ok = abs(a - b) <= rel * max(abs(a), abs(b))
    return (HOLDS if ok else FAILS), f"{a:.3g} vs {b:.3g} (limit {100 * rel:g}% of the larger)"


def greater(a: float, b: float) -> tuple[str, str]:
    """holds if ``a > b``, else does not hold."""
    a, b = float(a), float(b)
    return (HOLDS if a > b else FAILS), f"{a:.3g} {'>' if a > b else '<='} {b:.3g}"


def robust_spread(values: Sequence[float], kind: str = "iqr") -> float:
    """A spread that a few outliers do not dominate: the interquartile range
    (``kind="iqr"``, q75 - q25) or the median absolute deviation (``"mad"``) of the
    finite values."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("robust_spread needs at least one finite value")
    if kind == "iqr":
        q25, q75 = np.percentile(v, [25, 75])
        return float(q75 - q25)
    if kind == "mad":
        return float(np.median(np.abs(v - np.median(v))))
    raise ValueError(f"kind must be 'iqr' or 'mad', not {kind!r}")


def _is_offdiagonal(component: str) -> bool:
    return len(component) == 2 and component[0] != component[1]


def tensor_norm(std_by_component: Mapping[str, float]) -> float:
    """Frobenius norm of a symmetric tensor given by its upper components ("xx", "xy",
    ...): off-diagonal components count twice."""
    return math.sqrt(sum((2.0 if _is_offdiagonal(c) else 1.0) * float(v) ** 2 for c, v in std_by_component.items()))


def spreads_per_component(std_by_stage_by_component: Mapping[str, Sequence[float]]) -> tuple[str, str]:
    """Does a tensor field spread out from the first to the last stage?

    Parameters
    ----------
    std_by_stage_by_component : dict, component ("xx", "xy", "yy", ...) -> (S,)
        The standard deviation of each component at each stage, first to last.

    Returns
    -------
    verdict, measured : str
        holds if every component's std is larger at the last stage than at the first;
        partly if the norm of the std tensor (:func:`tensor_norm`) is but not every
        component; does not hold if the norm is not larger.
    """
    if not std_by_stage_by_component:
        raise ValueError("no components")
    first = {c: float(_finite(v)[0]) for c, v in std_by_stage_by_component.items()}
    last = {c: float(_finite(v)[-1]) for c, v in std_by_stage_by_component.items()}
    rising = {c: last[c] > first[c] for c in first}
    n0, n1 = tensor_norm(first), tensor_norm(last)
    text = "; ".join(f"{c} {first[c]:.3g} -> {last[c]:.3g}" for c in first) + f"; norm {n0:.3g} -> {n1:.3g}"
    if all(rising.values()):
        return HOLDS, text
    falling = ", ".join(c for c, r in rising.items() if not r)
    if n1 > n0:
        return PARTLY, text + f" (not rising: {falling})"
    return FAILS, text + f" (norm does not rise; not rising: {falling})"


def orientation_bins(angle: Sequence[float], n_bins: int = 12) -> np.ndarray:
    """Bin index of contact-normal angles (rad), folded to [0, pi) (n and -n alike)."""
    a = np.mod(np.asarray(angle, dtype=float), math.pi)
    return np.minimum((a / math.pi * n_bins).astype(int), n_bins - 1)


def _binned_median(values: np.ndarray, bins: np.ndarray, n_bins: int) -> np.ndarray:
    return np.array([np.median(values[bins == b]) if np.any(bins == b) else np.nan for b in range(n_bins)])


# ---------------------------------------------------------------- helpers on curves
# ---------------------------------------------------------------- today's claims
def bonded_within_10pct(differences: Mapping[str, Sequence[float]]) -> Claim:
    """Bonded packings: the methods within 10 % at all levels of deviatoric stress.

    Parameters
    ----------
    differences : dict, packing -> (L,)
        (US - sim)/sim of the axial strain at the common stress levels of each bonded
        packing's two curves (fractions).
    """
    worst = {p: float(np.max(np.abs(_finite(d)))) for p, d in differences.items()}
    if not worst:
        return not_tested("bonded_within_10pct", "no bonded curve differences")
    verdict = combine([w <= CLOSE for w in worst.values()])
    return _claim("bonded_within_10pct", verdict,
                  "largest |diff|: " + ", ".join(f"{p} {100 * w:.1f}%" for p, w in worst.items()),
                  "the difference is the non-affine relaxation that uniform strain leaves out",
                  (max(worst.values()), CLOSE, False))


def _relative(us: Mapping[str, float], sim: Mapping[str, float]) -> dict[str, float]:
    return {k: (float(us[k]) - float(sim[k])) / float(sim[k]) for k in PAPER["table3"] if k in us and k in sim}


def table3_within_10pct(us: Mapping[str, float], sim: Mapping[str, float]) -> Claim:
    """Packing C, frictional: initial moduli of the two methods within 10 % (Table 3).

    Parameters
    ----------
    us, sim : dict, "E_xx", "E_yy", "E_zz", "G_xy" -> Pa
        The initial moduli by uniform strain and by simulation.
    """
    rel = _relative(us, sim)
    if not rel:
        return not_tested("table3_within_10pct", "no E_xx, E_yy, E_zz, G_xy by both methods")
    paper = table3_relative_differences()
    return _claim("table3_within_10pct", combine([abs(v) <= CLOSE for v in rel.values()]),
                  "(US - sim)/sim: " + ", ".join(f"{k} {100 * v:+.1f}%" for k, v in rel.items()),
                  "paper (from the printed Table 3): " + ", ".join(f"{k} {100 * v:+.1f}%" for k, v in paper.items())
                  + "; with one tangent stiffness the simulation (a Schur complement) is never stiffer than "
                  "uniform strain, so the paper's negative differences cannot come from one state",
                  decide=(max(abs(v) for v in rel.values()), CLOSE, False))


def frictional_low_high(packing: str, stress_ratio: Sequence[float], difference: Sequence[float],
                        low_ratio: float = 1.5) -> Claim:
    """Frictional packing: close at low stress, deviating rapidly at high stress.

    Parameters
    ----------
    packing : {"A", "B", "C"}
    stress_ratio, difference : (L,)
        Common stress levels (sigma_axial/sigma_lateral) and (US - sim)/sim of the
        axial strain there (fractions).
    low_ratio : float
        Upper end of "low stress levels" (the paper: "(stress ratio ~ 1.5)").
    """
    key = f"frictional_low_high_{packing}"
    r, d = np.asarray(stress_ratio, dtype=float), np.asarray(difference, dtype=float)
    low, high = d[r <= low_ratio], d[r > low_ratio]
    if low.size == 0 or high.size == 0:
        have = _fmt(r[[0, -1]]) if r.size else "none"
        return not_tested(key, f"needs stress levels both <= and > {low_ratio:g} (have {have})")
    verdict, text = close_then_deviate(low, high)
    return _claim(key, verdict, text + f"; highest common ratio {r.max():.2f}",
                  decide=(float(np.max(np.abs(low))), CLOSE, False))


def sliding_at_ratio_1p5(stress_ratio: Sequence[float], sliding_fraction: Sequence[float],
                         lost_fraction: Sequence[float], ratio: float = 1.5, n_contacts: int | None = None) -> Claim:
    """Frictional A at a stress ratio of about 1.5: sliding <= 5 %, none lost (Fig. 3a).

    Parameters
    ----------
    stress_ratio, sliding_fraction, lost_fraction : (I,)
        The simulation's columns per increment (fractions of the contacts).
    n_contacts : int, optional
        The number of contacts the fractions are of: the sliding fraction's binomial
        error (:func:`granmech.uncertainty.fraction_error`); without it the fraction
        is compared as a point.
    """
    r, s, lost = rising_branch(stress_ratio, sliding_fraction, lost_fraction)
    if r.max() < ratio:
        return not_tested("sliding_at_ratio_1p5", f"the run peaks at stress ratio {r.max():.2f} < {ratio:g}")
    s15, l15 = float(np.interp(ratio, r, s)), float(np.interp(ratio, r, lost))
    se = fraction_error(s15, int(n_contacts)) if n_contacts else None
    few, text = above(0.05, None, s15, se, ("limit 5%", "sliding"))
    return _claim("sliding_at_ratio_1p5", combine_measured([few, l15 <= 0.0]),
                  f"at stress ratio {ratio:g}: {text.replace('limit 5%', '5%')} (fractions; binomial 95% of "
                  f"{n_contacts or '?'} contacts), lost {100 * l15:.2f}% (limit 0: a count)",
                  decide=(s15, 0.05, False))


def sliding_and_lost_increase(stress_ratio: Sequence[float], sliding_fraction: Sequence[float],
                              lost_fraction: Sequence[float], start: float = 1.5, n_points: int = 5) -> Claim:
    """Frictional A: the sliding and lost fractions increase with the stress ratio (Fig. 3a).

    A trend tested as a trend: the least-squares slope of each fraction against the
    stress ratio over the increments of the rising branch from ``start`` to the peak,
    with its 95 % interval from the residuals (:func:`granmech.uncertainty.slope_fit`);
    ``n_points`` is kept for the signature's sake and unused.
    """
    r, s, lost = rising_branch(stress_ratio, sliding_fraction, lost_fraction)
    keep = r >= start
    if r.max() <= start or keep.sum() < 3:
        return not_tested("sliding_and_lost_increase", f"the run peaks at stress ratio {r.max():.2f} <= {start:g} "
                                                       f"or has fewer than 3 increments beyond it")
    flags, parts, slopes = [], [], []
    for name, y in (("sliding", s[keep]), ("lost", lost[keep])):
        outcome, slope, half = slope_fit(r[keep], y)
        slopes.append(slope)
        flags.append(_flag(outcome))
        parts.append(f"{name}: {100 * y[0]:.1f}% -> {100 * y[-1]:.1f}%, slope {_pm(100 * slope, 100 * half)} "
                     f"% per unit of stress ratio")
    return _claim("sliding_and_lost_increase", combine_measured(flags),
                  f"{int(keep.sum())} increments from stress ratio {start:g} to the peak {r.max():.2f}: "
                  + "; ".join(parts), decide=(min(slopes), 0.0, True))


def fabric_axial_ratio(fabric) -> float:
    """F_axial / mean F_lateral of a (d, d) fabric tensor, the axial axis the last."""
    f = np.asarray(fabric, dtype=float)
    return float(f[-1, -1] / np.mean(np.diag(f)[:-1]))


def minor_direction_contacts_disappear(fabric_by_stage: Sequence, ratio_se: Sequence[float] | None = None) -> Claim:
    """Contacts along the minor principal direction continually disappear (Fig. 3b).

    Parameters
    ----------
    fabric_by_stage : sequence of (d, d)
        The fabric tensor <n n> at stages 1-4 (axial axis the last).
    ratio_se : (S,), optional
        Bootstrap errors of F_axial/F_lateral over the contacts at each stage.
    """
    ratios = [fabric_axial_ratio(f) for f in fabric_by_stage]
    flag, text = rising(ratios, ratio_se, what="F_axial/F_lateral at stages ")
    return _claim("minor_direction_contacts_disappear", combine_measured([flag]), text,
                  decide=(trend(ratios)[1], 0.0, True))


def zeta_std_increases(zeta_std: Sequence[float], zeta_std_se: Sequence[float] | None = None) -> Claim:
    """The std of zeta increases as loading progresses (Fig. 5); zeta_std at stages 1-4
    (%), with its bootstrap errors over the particles (``zeta_std_se``)."""
    flag, text = rising(zeta_std, zeta_std_se, what="std of zeta at stages ")
    return _claim("zeta_std_increases", combine_measured([flag]), text, decide=(trend(zeta_std)[1], 0.0, True))


def bonded_displacement_linear(bonded_zeta_std: Sequence[float], frictional_zeta_std: Sequence[float],
                               bonded_se: Sequence[float] | None = None,
                               frictional_se: Sequence[float] | None = None) -> Claim:
    """Bonded: the displacement field is fairly linear at all stress levels ("in contrast"
    to the frictional one, whose std of zeta rises).

    Parameters
    ----------
    bonded_zeta_std, frictional_zeta_std : (S,)
        The std of zeta (%) at the same stages (1-4) for bonded and frictional A.
    bonded_se, frictional_se : (S,), optional
        Their bootstrap errors over the particles.
    """
    b, f = _finite(bonded_zeta_std), _finite(frictional_zeta_std)
    if b.size != f.size or b.size < 3:
        raise ValueError("give the bonded and frictional std of zeta at the same stages (at least 3)")
    be, fe = _ses(bonded_se, b.size), _ses(frictional_se, f.size)
    flag, trend_text = rising(b, be, what="bonded std of zeta at stages ")
    no_rise = flag is not True  # a trend flat within the noise is "fairly linear" too
    below, parts = [], []
    for k in range(b.size - 2, b.size):  # stages 3 and 4, where the frictional field deteriorates
        lower, text = above(f[k], fe[k], b[k], be[k], ("frictional", "bonded"))
        below.append(lower)
        parts.append(f"stage {k + 1}: {text}")
    contrast = {HOLDS: True, UNDETERMINED: None}.get(combine_measured(below), False)
    return _claim("bonded_displacement_linear", combine_measured([no_rise, contrast]),
                  trend_text + "; " + "; ".join(parts), decide=(trend(b)[1], 0.0, False))


def small_against_spread(means: Sequence[float], spreads: Sequence[float], mean_se: Sequence[float] | None,
                         tol: float) -> tuple[list, list[str]]:
    """Per stage: is |mean| below ``tol`` x spread beyond the mean's noise?  (True: the
    95 % interval of |mean| lies below, False: above, None: it straddles the limit.)"""
    flags, parts = [], []
    m, sp = _finite(means), _finite(spreads)
    for k, (mean, spread, se) in enumerate(zip(m, sp, _ses(mean_se, m.size))):
        flag, text = above(tol * abs(spread), None, abs(mean), se, (f"{tol:g} x spread", "|mean|"))
        flags.append(flag)
        parts.append(f"stage {k + 1}: {text}")
    return flags, parts


def rotation_mean_near_zero(means: Sequence[float], stds: Sequence[float], tol: float = 0.2,
                            mean_se: Sequence[float] | None = None) -> Claim:
    """The mean particle rotation is almost zero at all stages (Fig. 6).

    Parameters
    ----------
    means, stds : (S,)
        Mean and std of the incremental particle rotations (rad) at stages 1-4.
    mean_se : (S,), optional
        Bootstrap errors of the means over the particles.
    """
    flags, parts = small_against_spread(means, stds, mean_se, tol)
    ratio = float(np.max(np.abs(_finite(means)) / np.abs(_finite(stds))))
    return _claim("rotation_mean_near_zero", combine_measured(flags), "; ".join(parts), decide=(ratio, tol, False))


def _first_last(values, ses, what: str, unit: str = "") -> tuple[bool | None, str]:
    v = _finite(values)
    e = _ses(ses, v.size)
    flag, text = above(v[-1], e[-1], v[0], e[0], (f"stage {v.size}", "stage 1"))
    return flag, f"{what}{unit}: {text}"


def rotation_std_increases(stds: Sequence[float], stds_se: Sequence[float] | None = None) -> Claim:
    """The std of the particle rotations increases with stress level (Fig. 6, stages 1
    and 4); stds (rad) at stages 1-4 with their bootstrap errors."""
    flag, text = _first_last(stds, stds_se, "std of the incremental rotations", " (rad)")
    _, trend_text = rising(stds, stds_se, what="all stages: ")
    v = _finite(stds)
    return _claim("rotation_std_increases", combine_measured([flag]), text + "; " + trend_text,
                  "Fig. 6 shows stages 1 and 4; every stage's rotations are those of the same probe load increment",
                  decide=(_log_ratio(v[-1], v[0]), 0.0, True))


def lambda_spread_increases(lambda_std: Mapping[str, Sequence[float]],
                            lambda_se: Mapping[str, Sequence[float]] | None = None) -> Claim:
    """The stress field becomes increasingly heterogeneous (Fig. 7, stages 1 and 4).

    Parameters
    ----------
    lambda_std : dict, component ("xx", "xy", "yy") -> (S,)
        The std of Lambda_ij (Eq. 22, dimensionless) at stages 1-4.
    lambda_se : dict, same keys, optional
        Their bootstrap errors over the particles.
    """
    if not lambda_std:
        raise ValueError("no components")
    flags, parts = [], []
    for c, v in lambda_std.items():
        flag, text = _first_last(v, None if lambda_se is None else lambda_se.get(c), f"Lambda_{c}")
        flags.append(flag)
        parts.append(text)
    # the norm of the std tensor, its error propagated from the components'
    first = {c: float(_finite(v)[0]) for c, v in lambda_std.items()}
    last = {c: float(_finite(v)[-1]) for c, v in lambda_std.items()}

    def norm_se(values, k):
        if lambda_se is None:
            return None
        n = tensor_norm(values) or 1.0
        return math.sqrt(sum(((2.0 if _is_offdiagonal(c) else 1.0) * values[c] / n * float(
            _ses(lambda_se.get(c), len(lambda_std[c]))[k] or 0.0)) ** 2 for c in values))

    nflag, ntext = above(tensor_norm(last), norm_se(last, -1), tensor_norm(first), norm_se(first, 0),
                         ("norm at stage 4", "stage 1"))
    verdict = combine_measured(flags)
    if verdict == PARTLY and nflag is not True:
        verdict = UNDETERMINED if nflag is None else FAILS
    elif verdict in (FAILS, UNDETERMINED) and nflag is True:
        verdict = PARTLY
    return _claim("lambda_spread_increases", verdict, "std of Lambda: " + "; ".join(parts) + "; " + ntext,
                  decide=(_log_ratio(tensor_norm(last), tensor_norm(first)), 0.0, True))


# ---------------------------------------------------------------- new statements
def table3_absolute(us: Mapping[str, float], sim: Mapping[str, float], rel: float = TABLE3_ABSOLUTE_REL) -> Claim:
    """Table 3's absolute values: our initial moduli of packing C against the printed ones.

    Tolerance 25 %: our packing C cannot be Table 1's (25 spheres with 490 contacts and
    Z = 5.16 contradict each other; the void ratio implied by 25 spheres in 5.83e-9 m^3
    is 1.06, not 0.5), and Hertz-Mindlin moduli scale about as (Z (1 - n))^(2/3), so a
    10 % difference in Z and in solid fraction alone moves them by ~13 %; small random
    packings add their sample-to-sample spread.

    Parameters
    ----------
    us, sim : dict, "E_xx", "E_yy", "E_zz", "G_xy" -> Pa
    """
    parts, flags = [], []
    for method, ours, column in (("US", us, 0), ("sim", sim, 1)):
        for k, printed in PAPER["table3"].items():
            if k not in ours:
                continue
            verdict, _ = within(float(ours[k]) / 1e3, printed[column], rel)
            flags.append(verdict == HOLDS)
            parts.append(f"{method} {k} {float(ours[k]) / 1e3:.3g} vs {printed[column]:.3g} kPa "
                         f"({100 * (float(ours[k]) / 1e3 / printed[column] - 1):+.0f}%)")
    if not flags:
        return not_tested("table3_absolute", "no moduli E_xx, E_yy, E_zz, G_xy")
    return _claim("table3_absolute", combine(flags), "; ".join(parts),
                  f"limit {100 * rel:g}%: Table 1's packing C is not self-consistent, and moduli scale as "
                  "(Z(1-n))^(2/3)")


def coordination_number_A(coordination_number: float) -> Claim:
    """"The coordination number of the packing A is 5.1": ours against the statement.

    Parameters
    ----------
    coordination_number : float
        Sum over particles of their contacts / number of particles, of our packing A.
    """
    z = float(coordination_number)
    check = table1_consistency()["A"]["contacts_per_particle"]
    return _claim("coordination_number_A", PACKING_DIFFERENCE,
                  f"Z = {z:.3f} against the paper's 5.1 (Table 1 5.12): {z - 5.12:+.2f}", decide=(z, 5.12, True), note=
                  ("a description of the paper's packing, not a behaviour: it says how far our packing is from "
                  f"the paper's (see the report's 'At the paper's Z'); the paper agrees with itself for A "
                  f"(1,414 / 276 = {check:.3f}), not for B and C (see table1_contacts_consistent)"))


def _principal_angle_to_axis(fabric) -> tuple[float, float, float]:
    """(angle in deg between the load axis (last) and the nearest principal axis of the
    fabric, anisotropy (F_max - F_min)/(F_max + F_min), angle of the major axis)."""
    f = np.asarray(fabric, dtype=float)
    w, v = np.linalg.eigh(0.5 * (f + f.T))
    cosines = np.clip(np.abs(v[-1, :]), 0.0, 1.0)  # component along the load axis of each eigenvector
    nearest = float(np.degrees(np.arccos(cosines.max())))
    major = float(np.degrees(np.arccos(cosines[np.argmax(w)])))
    return nearest, float((w[-1] - w[0]) / (w[-1] + w[0])), major


def stress_axis_material_axis(fabric_by_stage: Sequence, max_angle: float = 10.0,
                              angle_ci95: Sequence | None = None, first_loaded: int = 2) -> Claim:
    """The stress axis coincides with the material axis (Fig. 3).

    Parameters
    ----------
    fabric_by_stage : sequence of (d, d)
        The fabric tensor at stages 1-4, the load axis the last.
    max_angle : float
        Largest angle (deg) between the load axis and the nearest principal fabric axis.
    angle_ci95 : sequence of (2,), optional
        The bootstrap 95 % interval of that angle over the contacts at each stage: a
        stage holds if the interval lies below ``max_angle``, does not if it lies
        above, and is undetermined if it straddles it (a fabric as isotropic as its
        noise has no axis to coincide with).  Without it the angle is a point.
    first_loaded : int
        The first stage judged (2: stage 1 is the isotropic state, reported only).
    """
    flags, parts = [], []
    for k, f in enumerate(fabric_by_stage):
        nearest, aniso, major = _principal_angle_to_axis(f)
        lo, hi = (nearest, nearest) if angle_ci95 is None else (float(angle_ci95[k][0]), float(angle_ci95[k][1]))
        flag = True if hi <= max_angle else (False if lo > max_angle else None)
        judged = k + 1 >= first_loaded
        if judged:
            flags.append(flag)
        parts.append(f"stage {k + 1}{'' if judged else ' (not judged)'}: {nearest:.1f} deg (95% {lo:.1f}-{hi:.1f}; "
                     f"anisotropy {aniso:.3f})")
    if not flags:
        return not_tested("stress_axis_material_axis", "no loaded stage")
    return _claim("stress_axis_material_axis", combine_measured(flags), "; ".join(parts),
                  "'coincides' read as: the load axis is a principal axis of the fabric (within 10 deg)",
                  decide=(max(_principal_angle_to_axis(f)[0] for f in list(fabric_by_stage)[first_loaded - 1:]),
                          max_angle, False))


def fit_good_stage2_worse_3_4(zeta_std: Sequence[float], zeta_std_se: Sequence[float] | None = None,
                              bonded_stage2: float | None = None, bonded_stage2_se: float | None = None) -> Claim:
    """The least-squares fit is good at stage 2 and increasingly worse at 3 and 4 (Fig. 4).

    Parameters
    ----------
    zeta_std : (4,)
        The std of zeta (%) at stages 1-4 (stage 1 is not used).
    zeta_std_se : (4,), optional
        Their bootstrap errors over the particles.
    bonded_stage2, bonded_stage2_se : float, optional
        The std of zeta of the bonded packing at stage 2 and its error: the paper's
        anchor of "good" (its bonded fields are "fairly linear at all stress levels";
        it gives no number).  Without it "good" is not decided.
    """
    z = _finite(zeta_std)
    if z.size != 4:
        raise ValueError("give the std of zeta at stages 1-4")
    e = _ses(zeta_std_se, 4)
    if bonded_stage2 is None:
        good, gtext = None, "no bonded stage 2 to anchor 'good'"
    else:
        worse_than_bonded, gtext = above(z[1], e[1], bonded_stage2, bonded_stage2_se, ("stage 2", "bonded stage 2"))
        good = worse_than_bonded is not True  # not above the bonded field beyond the noise
    worse, ttext = rising(z[1:], e[1:], ["2", "3", "4"], what="std of zeta at stages ")
    return _claim("fit_good_stage2_worse_3_4", combine_measured([good, worse]), f"good: {gtext}; worse: {ttext}",
                  decide=(trend(z[1:])[1], 0.0, True))


def zeta_mean_near_zero(means: Sequence[float], tol: float = 0.1, mean_se: Sequence[float] | None = None) -> Claim:
    """The mean of zeta is close to zero; means (%) at stages 1-4 against ``tol`` x 100
    (zeta's unit, Delta U), with the means' bootstrap errors over the particles."""
    m = _finite(means)
    flags, parts = small_against_spread(m, [100.0] * m.size, mean_se, tol)
    return _claim("zeta_mean_near_zero", combine_measured(flags), "mean zeta: " + "; ".join(parts),
                  "zeta compares magnitudes |Delta u|, so its mean need not vanish even for a linear field",
                  decide=(float(np.max(np.abs(m))), 100.0 * tol, False))


def bonded_rotation_negligible(mean_by_method: Mapping[str, Sequence[float]], strain_increment: Sequence[float],
                               tol: float = 0.05) -> Claim:
    """Bonded A: the mean particle rotation negligibly small by both methods.

    Parameters
    ----------
    mean_by_method : dict, method -> (S,)
        Mean incremental particle rotation (rad) at each stage by "simulation" and
        "uniform-strain".
    strain_increment : (S,)
        The axial strain increment of the same increments (the scale of "negligible").
    """
    eps = np.abs(_finite(strain_increment))
    per_method, parts = {}, []
    for method, means in mean_by_method.items():
        m = np.abs(_finite(means))
        if m.size != eps.size:
            raise ValueError("give the mean rotation and the strain increment at the same stages")
        per_method[method] = bool(np.all(m <= tol * eps))
        parts.append(f"{method}: |mean| {_fmt(m)} rad")
    if not per_method:
        return not_tested("bonded_rotation_negligible", "no method's rotations")
    flags = list(per_method.values())
    if len(flags) < 2 and all(flags):
        verdict = PARTLY  # the statement names both methods
    else:
        verdict = combine(flags)
    return _claim("bonded_rotation_negligible", verdict,
                  "; ".join(parts) + f"; limit {tol:g} x |axial strain increment| = {_fmt(tol * eps)}")


def particle_stress_mean_equals_stress(weighted_mean_stress: Sequence, stress: Sequence,
                                       tol: float = ROUND_OFF) -> Claim:
    """Eq. 21: the volume-weighted average of the particle stresses is the stress of Eq. 13.

    Parameters
    ----------
    weighted_mean_stress : sequence over stages of (d, d)
        ``(1/V) sum_n V_s (1 + e) sigma^n`` (Eqs. 20-21), Pa.
    stress : sequence over stages of (d, d)
        Eq. 13's stress of the *same* contact forces, Pa.  (Against the held, applied
        stress the difference is the equilibrium residual of the solver, ~1e-6 of
        sigma_mm, not a test of Eq. 21.)
    """
    errors = []
    for mean, sig in zip(weighted_mean_stress, stress):
        mean, sig = np.asarray(mean, dtype=float), np.asarray(sig, dtype=float)
        errors.append(float(np.linalg.norm(mean - sig) / np.linalg.norm(sig)))
    if not errors:
        return not_tested("particle_stress_mean_equals_stress", "no stage's particle stresses")
    worst = max(errors)
    return _claim("particle_stress_mean_equals_stress", HOLDS if worst <= tol else FAILS,
                  f"largest |mean particle stress - sigma| / |sigma| {worst:.2e} over {len(errors)} stage(s) "
                  f"(limit {tol:g})")


def particle_shear_with_zero_mean(shear_stress: Sequence[float], normal_sum: Sequence[float],
                                  lambda_xy_std: Sequence[float], zero: float = 0.01,
                                  present: float = 0.05, lambda_xy_se: Sequence[float] | None = None) -> Claim:
    """Shear stresses at particles though the mean shear stress is zero (Fig. 7).

    Parameters
    ----------
    shear_stress, normal_sum : (S,)
        sigma_xy and sigma_mm of the packing (Pa) at each stage.
    lambda_xy_std : (S,)
        std of Lambda_xy over the particles at each stage.
    """
    s, n, lam = _finite(shear_stress), _finite(normal_sum), _finite(lambda_xy_std)
    zero_mean = bool(np.all(np.abs(s) <= zero * np.abs(n)))
    flags = [above(x, se, present, None)[0] for x, se in zip(lam, _ses(lambda_xy_se, lam.size))]
    at_particles = {HOLDS: True, UNDETERMINED: None}.get(combine_measured(flags), False)
    return _claim("particle_shear_with_zero_mean", combine_measured([zero_mean, at_particles]),
                  f"|sigma_xy/sigma_mm| {_fmt(np.abs(s / n))} (limit {zero:g}: the stress-controlled mean); std "
                  f"Lambda_xy {_fmt(lam)} (at least {present:g} beyond its 95% interval at every stage)")


def particle_shear_grows(shear_std: Sequence[float], shear_std_se: Sequence[float] | None = None,
                         lambda_xy_std: Sequence[float] | None = None) -> Claim:
    """The magnitude of the particle shear stresses increases with loading (Fig. 7,
    stages 1 and 4).

    Parameters
    ----------
    shear_std : (S,)
        std over the particles of their shear stress sigma^n_xy (Eq. 20, Pa) at stages
        1-4: the "magnitude of particle shear stresses" itself, not Lambda_xy, which
        divides it by a sigma_mm that grows with the loading too.
    shear_std_se : (S,), optional
        Their bootstrap errors over the particles.
    lambda_xy_std : (S,), optional
        The normalized spread Fig. 7 plots, reported beside.
    """
    flag, text = _first_last(shear_std, shear_std_se, "std of the particle shear stress sigma_xy", " (Pa)")
    v = _finite(shear_std)
    note = "Fig. 7 shows stages 1 and 4"
    if lambda_xy_std is not None:
        note += "; std Lambda_xy (normalized by sigma_mm, as plotted): " + _fmt(_finite(lambda_xy_std))
    return _claim("particle_shear_grows", combine_measured([flag]), text, note,
                  decide=(_log_ratio(v[-1], v[0]), 0.0, True))


def iqr_estimate(values) -> tuple[float, float]:
    """The interquartile range of the finite ``values`` and its bootstrap error."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("no finite values")

    def iqr(a):
        q = np.percentile(a, [25, 75], axis=1)
        return q[1] - q[0]

    b = bootstrap(v, iqr)
    return b["value"], b["se"]


def _trend_and_scatter(rho, angle, n_bins: int = 12):
    """Median rho per orientation bin (the trend), the IQR of rho about it and that
    IQR's bootstrap error over the contacts (the trend held fixed)."""
    rho, angle = np.asarray(rho, dtype=float), np.asarray(angle, dtype=float)
    ok = np.isfinite(rho)
    bins = orientation_bins(angle[ok], n_bins)
    med = _binned_median(rho[ok], bins, n_bins)
    spread, se = iqr_estimate(rho[ok] - med[bins])
    return med, spread, se


def rho_similar_more_scatter_in_simulation(rho_us: Sequence, rho_sim: Sequence, angle_us: Sequence | None = None,
                                           angle_sim: Sequence | None = None,
                                           stages: Sequence[str] | None = None) -> Claim:
    """rho: similar trend by both methods, larger scatter in the simulation (Fig. 9).

    Parameters
    ----------
    rho_us, rho_sim : sequence over stages of (C,) arrays
        rho (Eq. 23) of every contact by each method at each stage tested.
    angle_us, angle_sim : same shapes
        Contact-normal angles (rad): the trend is rho against orientation, the scatter
        the spread about it.  Without them: not tested (the spread of rho alone mixes
        the orientation trend with the scatter).
    stages : sequence of str, optional
        The names of the stages given (default "1", "2", ...).
    """
    key = "rho_similar_more_scatter_in_simulation"
    if angle_us is None or angle_sim is None:
        return not_tested(key, "needs the contact-normal angles: the IQR of rho alone mixes the orientation "
                               "trend with the scatter")
    sim_flags, scatter_flags, parts, ratios = [], [], [], []
    labels = list(stages) if stages is not None else [str(k + 1) for k in range(len(rho_us))]
    for k, (ru, rs) in enumerate(zip(rho_us, rho_sim)):
        tu, su, su_se = _trend_and_scatter(ru, angle_us[k])
        ts, ss, ss_se = _trend_and_scatter(rs, angle_sim[k])
        both_bins = np.isfinite(tu) & np.isfinite(ts)
        gap = float(np.sqrt(np.mean((tu[both_bins] - ts[both_bins]) ** 2)))
        scale = max(float(np.sqrt(np.mean(tu[both_bins] ** 2))), float(np.sqrt(np.mean(ts[both_bins] ** 2))))
        sim_flags.append(gap <= 0.5 * scale)
        more, text = above(ss, ss_se, su, su_se, ("IQR about the trend: sim", "US"))
        scatter_flags.append(more)
        ratios.append(_log_ratio(ss, su))
        parts.append(f"[{labels[k]}] trend RMS gap {gap:.3g} vs RMS {scale:.3g}; {text}")
    if not parts:
        return not_tested(key, "no stage's rho")
    scatter = {HOLDS: True, UNDETERMINED: None}.get(combine_measured(scatter_flags), False)
    return _claim(key, combine_measured([all(sim_flags), scatter]), "; ".join(parts),
                  "the stages where the contacts carry shear (2-4; at the isotropic stage 1 every rho is 0)",
                  decide=(min(ratios), 0.0, True))


def _enrichment(bins: np.ndarray, sliding: np.ndarray, n_bins: int, n_top: int) -> float:
    """Share of the sliding contacts in the ``n_top`` bins of largest sliding fraction,
    over those bins' share of all contacts (uniform sliding: 1)."""
    count = np.bincount(bins, minlength=n_bins).astype(float)
    slide = np.bincount(bins[sliding], minlength=n_bins).astype(float)
    if slide.sum() == 0:
        return math.nan
    fraction = np.where(count > 0, slide / np.maximum(count, 1), 0.0)
    top = np.argsort(fraction, kind="stable")[-n_top:]
    return float((slide[top].sum() / slide.sum()) / (count[top].sum() / count.sum()))


def sliding_orientation_ranges(angle: Sequence[float], sliding: Sequence[bool], n_bins: int = 12,
                               n_top: int = 4) -> Claim:
    """Distinct ranges of orientations along which the contacts slide (Fig. 9).

    Parameters
    ----------
    angle : (C,)
        Contact-normal angles (rad) of the force-carrying contacts.
    sliding : (C,) bool
        Which of them slide.

    The enrichment of the top bins carries its bootstrap error over the contacts (the
    bins re-chosen in every resample).
    """
    bins = orientation_bins(angle, n_bins)
    sliding = np.asarray(sliding, dtype=bool)
    if not sliding.any():
        return _claim("sliding_orientation_ranges", FAILS, "no contact slides")
    enrichment = _enrichment(bins, sliding, n_bins, n_top)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    resampled = []
    for _ in range(BOOTSTRAP_SAMPLES):
        idx = rng.integers(0, bins.size, bins.size)
        resampled.append(_enrichment(bins[idx], sliding[idx], n_bins, n_top))
    resampled = np.asarray(resampled)
    se = float(np.nanstd(resampled, ddof=1)) if np.isfinite(resampled).sum() > 1 else 0.0
    lo, hi = enrichment - Z95 * se, enrichment + Z95 * se
    if lo >= 2.0:
        verdict = HOLDS
    elif hi < 1.5:
        verdict = FAILS
    elif lo >= 1.5 and hi < 2.0:
        verdict = PARTLY
    else:
        verdict = UNDETERMINED
    count = np.bincount(bins, minlength=n_bins).astype(float)
    slide = np.bincount(bins[sliding], minlength=n_bins).astype(float)
    top = np.argsort(np.where(count > 0, slide / np.maximum(count, 1), 0.0), kind="stable")[-n_top:]
    centres = sorted(float((b + 0.5) * 180.0 / n_bins) for b in top)
    return _claim("sliding_orientation_ranges", verdict,
                  f"{int(slide.sum())} sliding of {int(count.sum())}; the {n_top} bins centred at "
                  f"{', '.join(f'{c:.0f}' for c in centres)} deg hold {_pm(enrichment, Z95 * se)} x their share",
                  decide=(enrichment, 2.0, True))


def bonded_rho_exceeds_one(rho_min: Sequence[float], rho_max: Sequence[float]) -> Claim:
    """Bonded A: rho = f_s/f_n can be greater than 1 (Fig. 10).

    Parameters
    ----------
    rho_min, rho_max : (S,)
        The smallest and largest rho over the contacts at each stage.
    """
    lo, hi = float(np.min(_finite(rho_min))), float(np.max(_finite(rho_max)))
    verdict = HOLDS if hi > 1.0 else (PARTLY if lo < -1.0 else FAILS)
    return _claim("bonded_rho_exceeds_one", verdict, f"rho from {lo:.3g} to {hi:.3g} over the stages")


def bonded_rho_less_scatter(rho_bonded: Sequence[float], rho_frictional: Sequence[float],
                            friction_coefficient: float | None = None) -> Claim:
    """Bonded rho scatters less than frictional rho at stage 3 (Figs. 9, 10).

    Parameters
    ----------
    rho_bonded : (C,)
        f_s/f_n of the bonded contacts at stage 3.
    rho_frictional : (C,)
        f_s/(f_n tan phi) of the frictional contacts at stage 3.
    friction_coefficient : float, optional
        tan phi: also compares with the frictional f_s/f_n (the two rho of Eq. 23 are
        normalized differently, by a factor 1/tan 15 deg = 3.7).
    """
    (b, be), (f, fe) = iqr_estimate(rho_bonded), iqr_estimate(rho_frictional)
    first, text = above(f, fe, b, be, ("IQR of rho at stage 3: frictional", "bonded"))
    if friction_coefficient is None:
        verdict = {True: PARTLY, None: UNDETERMINED}.get(first, FAILS)
        return _claim("bonded_rho_less_scatter", verdict, text,
                      "the same normalization (f_s/f_n for both) not compared: no friction coefficient")
    f2, f2e = iqr_estimate(np.asarray(rho_frictional, dtype=float) * friction_coefficient)
    second, text2 = above(f2, f2e, b, be, ("frictional f_s/f_n", "bonded"))
    if first is True and second is True:
        verdict = HOLDS
    elif first is True:
        verdict = PARTLY
    else:
        verdict = {None: UNDETERMINED}.get(first, FAILS)
    return _claim("bonded_rho_less_scatter", verdict, text + "; " + text2, decide=(_log_ratio(f, b), 0.0, True))


def other_packings_similar(verdicts: Mapping[str, Mapping[str, str]], reference: str = "A") -> Claim:
    """Similar behaviour in the other packings: B and C agree with A's verdicts.

    Parameters
    ----------
    verdicts : dict, packing -> {claim key -> verdict}
        The stage claims judged for each packing (:data:`STAGE_CLAIMS`).
    """
    if reference not in verdicts or len(verdicts) < 2:
        return not_tested("other_packings_similar", f"needs packing {reference} and another packing")
    ref = verdicts[reference]
    agree, total, parts = 0, 0, []
    for packing, theirs in verdicts.items():
        if packing == reference:
            continue
        for key, v in theirs.items():
            if key in ref and not {NOT_TESTED, UNDETERMINED} & {v, ref[key]}:  # compare decided verdicts
                total += 1
                agree += v == ref[key]
                parts.append(f"{packing} {key}: {v} ({reference}: {ref[key]})")
    if total == 0:
        return not_tested("other_packings_similar", "no stage claim judged for both packings")
    verdict = HOLDS if agree == total else (PARTLY if 2 * agree >= total else FAILS)
    return _claim("other_packings_similar", verdict, f"{agree} of {total} agree; " + "; ".join(parts))


def ks_range_similar(max_difference_by_ratio: Mapping[float, float] | None = None) -> Claim:
    """Other K_s from 0.5 K_n to K_n give similar results (bonded).

    Parameters
    ----------
    max_difference_by_ratio : dict, K_s/K_n -> float, optional
        For bonded runs at each ratio, the largest |(US - sim)/sim| of the axial strain
        over the common stress levels (fraction).  None: not tested.
    """
    if not max_difference_by_ratio:
        return not_tested("ks_range_similar", "no bonded runs at other K_s/K_n (ks_variation)")
    ratios = sorted(float(r) for r in max_difference_by_ratio)
    flags = [abs(float(max_difference_by_ratio[r])) <= CLOSE for r in max_difference_by_ratio]
    covered = ratios[0] <= 0.5 + 1e-9 and ratios[-1] >= 1.0 - 1e-9
    verdict = combine(flags)
    if verdict == HOLDS and not covered:
        verdict = PARTLY
    return _claim("ks_range_similar", verdict,
                  "; ".join(f"K_s/K_n {float(r):g}: {100 * abs(float(d)):.1f}%" for r, d in
                            sorted(max_difference_by_ratio.items())) + ("" if covered else " (0.5-1 not covered)"))


def table1_contacts_consistent(table1: Mapping[str, dict] | None = None) -> Claim:
    """Table 1 against the text's N = sum_n C_n (so Z = N / particles): the paper alone."""
    table1 = PAPER["table1"] if table1 is None else table1
    implied = table1_consistency(table1)
    flags = [abs(implied[p]["contacts_per_particle"] - row["coordination_number"]) <= 0.01
             for p, row in table1.items()]
    return _claim("table1_contacts_consistent", combine(flags),
                  "; ".join(f"{p}: N/particles {implied[p]['contacts_per_particle']:.3g} vs Z "
                            f"{row['coordination_number']:g} (Z gives {implied[p]['particles_for_z']:.0f} particles)"
                            for p, row in table1.items()),
                  "area and void ratio disagree with the diameter too: implied void ratio "
                  + ", ".join(f"{p} {implied[p]['implied_void_ratio']:.3f} (printed {row['void_ratio']:g})"
                              for p, row in table1.items() if p != "B")
                  + "; B's second diameter is not printed")


def hertz_mindlin_ks_range(poisson_ratios: Sequence[float] | None = None) -> Claim:
    """K_s/K_n = C_2 = 2(1 - nu)/(2 - nu) at f_s = 0 (Eqs. 25, 29, 31) within [0.66, 1]."""
    nus = [PAPER["table2"][p]["nu_g"] for p in sorted(PAPER["table2"])] if poisson_ratios is None else poisson_ratios
    c2 = [2 * (1 - nu) / (2 - nu) for nu in nus]
    grid = np.linspace(0.0, 0.5, 51)
    all_c2 = 2 * (1 - grid) / (2 - grid)
    in_table = all(0.66 <= c <= 1.0 for c in c2)
    everywhere = bool(np.all((all_c2 >= 0.66) & (all_c2 <= 1.0)))
    verdict = HOLDS if in_table and everywhere else (PARTLY if in_table else FAILS)
    return _claim("hertz_mindlin_ks_range", verdict,
                  "C_2 " + ", ".join(f"{c:.3f} (nu {nu:g})" for c, nu in zip(c2, nus))
                  + f"; nu in [0, 0.5]: {all_c2.min():.3f} to {all_c2.max():.3f}",
                  "0.66 is 2/3 (nu = 0.5) rounded down")


def bonded_ks_half_kn(table2: Mapping[str, dict] | None = None) -> Claim:
    """Table 2's bonded K_s / K_n against the text's 0.5."""
    table2 = PAPER["table2"] if table2 is None else table2
    ratios = {p: row["K_s"] / row["K_n"] for p, row in table2.items()}
    return _claim("bonded_ks_half_kn", combine([abs(r - 0.5) <= 0.005 for r in ratios.values()]),
                  ", ".join(f"{p} {r:.4f}" for p, r in ratios.items()), "8.8/17.5 = 0.503: 0.5 to rounding")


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
    if key == "coordination_number_A":
        for case in ("A-bonded", "A-frictional"):
            try:
                return {"coordination_number": _get(m, "packing_info", case, "coordination_number")}
            except Missing:
                continue
        raise Missing("measurements['packing_info']['A-bonded' or 'A-frictional']['coordination_number']")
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
    raise KeyError(f"no inputs known for claim {key!r}")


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


__all__ = [
    "ALL_CLAIMS",
    "FAILS",
    "HOLDS",
    "NOT_TESTED",
    "PAPER",
    "PAPER_CHECKS",
    "PARTLY",
    "STAGE_CLAIMS",
    "STATEMENTS",
    "VERDICTS",
    "Claim",
    "Missing",
    "both",
    "check_paper",
    "close_then_deviate",
    "combine",
    "evaluate",
    "greater",
    "monotone_increase",
    "near_zero",
    "not_tested",
    "robust_spread",
    "similar",
    "spreads_per_component",
    "table1_consistency",
    "table3_relative_differences",
    "tensor_norm",
    "within",
]
