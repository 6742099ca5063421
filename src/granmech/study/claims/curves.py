"""The statements about the stress-strain curves, the moduli and the paper's tables
(Figs. 2-4, Tables 1-3, Eqs. 25-31): one function per statement, numbers in, a
:class:`~granmech.study.claims.statements.Claim` out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ...analysis import rising_branch
from ...uncertainty import fraction_error, slope_fit
from .statements import (CLOSE, Claim, FAILS, HOLDS, NOT_TESTED, PACKING_DIFFERENCE, PAPER, PARTLY, TABLE3_ABSOLUTE_REL,
                         UNDETERMINED, _claim, not_tested, table1_consistency, table3_relative_differences)
from .rules import _finite, _flag, _fmt, _pm, above, close_then_deviate, combine, combine_measured, within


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
