"""The statements about the fields of a stage (Figs. 5-10): fabric, the displacement
field's fit (zeta), rotations, particle stresses (Lambda), contact force ratios (rho)
and the orientations of sliding contacts; one function per statement, numbers in, a
:class:`~granmech.study.claims.statements.Claim` out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ...uncertainty import BOOTSTRAP_SAMPLES, BOOTSTRAP_SEED, Z95, trend
from .statements import Claim, FAILS, HOLDS, PARTLY, ROUND_OFF, UNDETERMINED, _claim, not_tested
from .rules import (_binned_median, _finite, _first_last, _fmt, _is_offdiagonal, _log_ratio, _pm, _ses, above, combine,
                    combine_measured, iqr_estimate, orientation_bins, rising, small_against_spread, tensor_norm)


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
