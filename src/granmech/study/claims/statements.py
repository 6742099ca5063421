"""The paper's statements as data: the verdicts, the thresholds of the words, the
paper's tables as printed, the :class:`Claim` record and :data:`STATEMENTS` (each
statement's quote, where it stands, its rule in one sentence, its packing).

A declared data module: the quotes are the paper's words, copied (pieces split by a page
or figure break are joined by ``" [...] "``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass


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
