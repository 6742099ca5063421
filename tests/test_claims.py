"""The verdict rules of granmech.study.claims on hand-made inputs, including the cases an
audit found judged too leniently."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granmech.study import claims
from granmech.study.claims import curves, fields, rules, statements
from granmech.study.claims.statements import FAILS, HOLDS, NOT_TESTED, PARTLY, UNDETERMINED

# ---------------------------------------------------------------- generic rules


def test_monotone_increase_audit_zeta_is_not_monotone():
    verdict, text = rules.monotone_increase([11.9, 18.6, 46.6, 36.0], ["1", "2", "3", "4"])
    assert verdict == PARTLY  # ends higher, but falls from 3 to 4
    assert "3->4" in text


@pytest.mark.parametrize("values, expected", [
    ([1.0, 2.0, 3.0, 4.0], HOLDS),
    ([4.0, 3.0, 2.0, 1.0], FAILS),
    ([1.0, 1.0, 2.0], PARTLY),  # "increases" is strict: a flat step is not an increase
    ([2.0, 5.0, 1.0], FAILS),
])
def test_monotone_increase(values, expected):
    assert rules.monotone_increase(values)[0] == expected


def test_monotone_increase_margin_and_misuse():
    assert rules.monotone_increase([1.0, 1.01, 1.02], tol=0.05)[0] == FAILS
    with pytest.raises(ValueError):
        rules.monotone_increase([1.0])
    with pytest.raises(ValueError):
        rules.monotone_increase([1.0, 2.0], ["1"])


def test_close_then_deviate_tests_both_halves():
    # the audit: 31.9 % at low stress is not "close", however large the later deviation
    verdict, text = rules.close_then_deviate([0.05, -0.319], [0.8])
    assert verdict == PARTLY and "not close" in text
    assert rules.close_then_deviate([0.05, -0.08], [0.1, 0.4])[0] == HOLDS
    assert rules.close_then_deviate([0.05], [0.2])[0] == PARTLY  # close, but no rapid deviation
    assert rules.close_then_deviate([0.3], [0.2])[0] == FAILS
    assert rules.close_then_deviate([0.10], [0.26])[0] == HOLDS  # the limits are inclusive / strict
    with pytest.raises(ValueError):
        rules.close_then_deviate([], [0.5])


def test_near_within_similar_greater():
    assert rules.near_zero(0.1, 1.0, 0.2)[0] == HOLDS
    assert rules.near_zero(-0.3, 1.0, 0.2)[0] == FAILS
    assert rules.within(1.09, 1.0, 0.1)[0] == HOLDS
    assert rules.within(0.89, 1.0, 0.1)[0] == FAILS
    assert rules.similar(1.0, 1.2, 0.2)[0] == HOLDS
    assert rules.similar(1.0, 1.3, 0.2)[0] == FAILS
    assert rules.similar(0.0, 0.0, 0.1)[0] == HOLDS
    assert rules.greater(2.0, 1.0)[0] == HOLDS
    assert rules.greater(1.0, 1.0)[0] == FAILS


def test_combine_and_both():
    assert rules.combine([True, True]) == HOLDS
    assert rules.combine([True, False]) == PARTLY
    assert rules.combine([False]) == FAILS
    assert rules.both(HOLDS, PARTLY) == PARTLY
    assert rules.both(FAILS, FAILS) == FAILS


def test_robust_spread_ignores_outliers_unlike_std():
    values = np.r_[np.linspace(-1.0, 1.0, 101), 1e3]
    assert rules.robust_spread(values) == pytest.approx(1.0, rel=0.05)  # IQR of U(-1, 1) is 1
    assert np.std(values) > 50
    assert rules.robust_spread([1.0, 2.0, 3.0, 4.0, 100.0], kind="mad") == pytest.approx(1.0)
    assert rules.robust_spread([np.nan, 1.0, 3.0]) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        rules.robust_spread([np.nan])
    with pytest.raises(ValueError):
        rules.robust_spread([1.0], kind="std")


def test_spreads_per_component_audit_lambda_is_at_most_partly():
    std = {"xx": [0.234, 0.083], "xy": [0.116, 0.100], "yy": [0.199, 0.296]}
    verdict, text = rules.spreads_per_component(std)
    assert verdict in (PARTLY, FAILS)
    # the norm (off-diagonal twice) falls too: 0.348 -> 0.338
    assert rules.tensor_norm({"xx": 0.234, "xy": 0.116, "yy": 0.199}) == pytest.approx(0.3483, abs=1e-3)
    assert verdict == FAILS and "xx" in text and "xy" in text


def test_spreads_per_component_partly_and_holds():
    assert rules.spreads_per_component({"xx": [0.1, 0.09], "yy": [0.1, 0.3]})[0] == PARTLY
    assert rules.spreads_per_component({"xx": [0.1, 0.2], "xy": [0.05, 0.06]})[0] == HOLDS


# ---------------------------------------------------------------- the paper's numbers


def test_table3_relative_differences_as_printed():
    rel = statements.table3_relative_differences()
    assert {k: round(100 * v, 1) for k, v in rel.items()} == {"E_xx": 6.8, "E_yy": -4.3, "E_zz": -4.2, "G_xy": 3.5}
    assert statements.PAPER["table3_packing"] == "C" and statements.PAPER["table3_unit"] == "kPa"
    assert statements.PAPER["table3"]["E_xx"] == (5.49e5, 5.14e5)
    assert statements.PAPER["table3"]["G_xy"] == (2.68e5, 2.59e5)


def test_table1_as_printed_and_its_inconsistencies():
    t1 = statements.PAPER["table1"]
    assert [t1[p]["n_contacts"] for p in "ABC"] == [1414, 2094, 490]
    assert [t1[p]["n_particles"] for p in "ABC"] == [276, 278, 25]
    assert [t1[p]["coordination_number"] for p in "ABC"] == [5.12, 5.17, 5.16]
    assert [t1[p]["void_ratio"] for p in "ABC"] == [0.117, 0.108, 0.5]
    implied = statements.table1_consistency()
    assert implied["A"]["contacts_per_particle"] == pytest.approx(5.12, abs=0.01)
    assert implied["B"]["contacts_per_particle"] == pytest.approx(7.53, abs=0.01)
    assert implied["C"]["contacts_per_particle"] == pytest.approx(19.6, abs=0.01)
    assert implied["A"]["implied_void_ratio"] == pytest.approx(0.033, abs=0.001)
    assert implied["C"]["implied_void_ratio"] == pytest.approx(1.06, abs=0.01)


def test_paper_checks():
    by_key = {c.key: c for c in claims.check_paper()}
    assert by_key["table1_contacts_consistent"].verdict == PARTLY  # A agrees, B and C do not
    assert by_key["hertz_mindlin_ks_range"].verdict == HOLDS
    assert "0.947" in by_key["hertz_mindlin_ks_range"].measured  # 2(1 - 0.1)/(2 - 0.1)
    assert by_key["bonded_ks_half_kn"].verdict == HOLDS


# ---------------------------------------------------------------- the registry


def test_registry_size_and_statements():
    assert len(claims.ALL_CLAIMS) >= 26
    for key in list(claims.ALL_CLAIMS) + list(claims.PAPER_CHECKS):
        s = statements.STATEMENTS[key]
        assert s.quote.strip() and s.where.strip() and s.rule.strip() and s.packing.strip()
        assert any(word in s.where for word in ("Fig.", "Table", "section", "Eq"))
        assert all(piece.strip() for piece in s.quote.split(" [...] "))


def test_evaluate_empty_is_all_not_tested_with_reasons():
    out = claims.evaluate({})
    assert [c.key for c in out] == list(claims.ALL_CLAIMS)
    for c in out:
        assert c.verdict == NOT_TESTED
        assert "missing input" in c.note and "measurements[" in c.note
        assert c.quote == statements.STATEMENTS[c.key].quote


def test_claim_rejects_unknown_verdict():
    with pytest.raises(ValueError):
        statements.Claim("k", "q", "w", "r", "n/a", "", "all")


# ---------------------------------------------------------------- claims on hand-made inputs


def test_zeta_claims_on_the_audit_numbers():
    """A trend is judged as a trend against its noise: the audit's 3 -> 4 fall does not
    undo a rise whose slope clears its interval, and the same numbers with ten times the
    error are undetermined, not a verdict either way."""
    z = [11.9, 18.6, 46.6, 36.0]
    assert fields.zeta_std_increases(z, [1.0, 1.5, 3.0, 3.0]).verdict == HOLDS
    assert fields.zeta_std_increases(z, [10.0, 15.0, 30.0, 30.0]).verdict == UNDETERMINED
    assert fields.zeta_std_increases(z[::-1], [1.0, 1.5, 3.0, 3.0]).verdict == FAILS
    # "good at stage 2" is anchored to the bonded field (no number in the paper)
    c = fields.fit_good_stage2_worse_3_4(z, [1.0, 1.5, 3.0, 3.0], bonded_stage2=12.0, bonded_stage2_se=1.0)
    assert c.verdict == PARTLY and "bonded" in c.measured  # 18.6 +- 1.5 is above the bonded 12 +- 1
    assert fields.fit_good_stage2_worse_3_4([5.0, 10.0, 30.0, 60.0], [1, 1, 1, 1], 11.0, 1.0).verdict == HOLDS
    assert fields.fit_good_stage2_worse_3_4([5.0, 40.0, 30.0, 20.0], [1, 1, 1, 1], 11.0, 1.0).verdict == FAILS
    # without the bonded anchor "good" is not decided
    assert fields.fit_good_stage2_worse_3_4([5.0, 10.0, 30.0, 60.0], [1, 1, 1, 1]).verdict == UNDETERMINED
    assert fields.zeta_mean_near_zero([1.0, -3.0, 2.0, 4.0], mean_se=[1, 1, 1, 1]).verdict == HOLDS
    assert fields.zeta_mean_near_zero([1.0, -3.0, 14.0, 4.0], mean_se=[1, 1, 1, 1]).verdict == PARTLY
    assert fields.zeta_mean_near_zero([1.0, -3.0, 9.0, 4.0], mean_se=[1, 1, 2, 1]).verdict == UNDETERMINED


def test_frictional_low_high_31_9_percent_is_not_close():
    ratio = [1.1, 1.3, 1.5, 2.0, 2.5]
    c = curves.frictional_low_high("A", ratio, [0.1, 0.2, 0.319, 0.5, 0.9])
    assert c.verdict != HOLDS and c.key == "frictional_low_high_A" and c.packing == "A-frictional"
    assert curves.frictional_low_high("B", ratio, [0.01, 0.03, 0.06, 0.2, 0.6]).verdict == HOLDS
    assert curves.frictional_low_high("C", [2.0, 3.0], [0.5, 0.9]).verdict == NOT_TESTED


def test_lambda_claim_on_the_audit_numbers():
    std = {"xx": [0.234, 0.2, 0.1, 0.083], "xy": [0.116, 0.11, 0.105, 0.100], "yy": [0.199, 0.2, 0.25, 0.296]}
    se = {c: [0.01] * 4 for c in std}
    # xx falls, xy is flat, yy rises; the norm 0.348 -> 0.338 moves inside its noise
    assert fields.lambda_spread_increases(std, se).verdict == UNDETERMINED
    falling = {c: [2 * v[0], v[1], v[2], v[0] / 2] for c, v in std.items()}
    assert fields.lambda_spread_increases(falling, se).verdict == FAILS
    rising = {"xx": [0.2, 0.2, 0.25, 0.3], "xy": [0.1, 0.1, 0.15, 0.2], "yy": [0.2, 0.3, 0.4, 0.5]}
    assert fields.lambda_spread_increases(rising, se).verdict == HOLDS
    assert fields.lambda_spread_increases(rising, {c: [0.2] * 4 for c in std}).verdict == UNDETERMINED
    # the magnitude of the particle shear stress itself (Pa): stage 1 against stage 4
    assert fields.particle_shear_grows([7.0e3, 8e3, 9e3, 1.4e4], [800.0] * 4).verdict == HOLDS
    assert fields.particle_shear_grows([7.0e3, 8e3, 9e3, 7.5e3], [800.0] * 4).verdict == UNDETERMINED
    assert fields.particle_shear_grows([7.0e3, 8e3, 9e3, 3e3], [800.0] * 4).verdict == FAILS


def test_bonded_within_10pct_all_packings():
    assert curves.bonded_within_10pct({"A": [0.02, -0.05], "B": [0.08]}).verdict == HOLDS
    assert "isotropic state" in statements.STATEMENTS["bonded_within_10pct"].rule
    c = curves.bonded_within_10pct({"A": [0.02], "B": [0.08, 0.22]})
    assert c.verdict == PARTLY and "22.0%" in c.measured


def test_table3_claims():
    us = {k: v[0] * 1e3 for k, v in statements.PAPER["table3"].items()}
    sim = {k: v[1] * 1e3 for k, v in statements.PAPER["table3"].items()}
    assert curves.table3_within_10pct(us, sim).verdict == HOLDS  # the paper's own values
    assert curves.table3_absolute(us, sim).verdict == HOLDS
    assert curves.table3_absolute({k: 0.5 * v for k, v in us.items()}, sim).verdict == PARTLY
    assert curves.table3_absolute({k: 0.5 * v for k, v in us.items()},
                                  {k: 2.0 * v for k, v in sim.items()}).verdict == FAILS
    far = dict(us, E_xx=1.3 * sim["E_xx"])
    assert curves.table3_within_10pct(far, sim).verdict == PARTLY


def test_coordination_number_A_is_a_packing_difference():
    """The paper's Z of its packing A describes the packing, not a behaviour: reported as
    our packing's difference, never as a verdict on the paper."""
    for z in (5.12, 4.0):
        c = curves.coordination_number_A(z)
        assert c.verdict == statements.PACKING_DIFFERENCE and f"{z - 5.12:+.2f}" in c.measured
    assert statements.PACKING_DIFFERENCE not in statements.CLAIM_VERDICTS


def _fabric(angle_deg: float, anisotropy: float) -> np.ndarray:
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return rot @ np.diag([0.5 * (1 - anisotropy), 0.5 * (1 + anisotropy)]) @ rot.T


def test_stress_axis_material_axis():
    aligned = [_fabric(0, 0.001), _fabric(3, 0.1), _fabric(0, 0.2), _fabric(-5, 0.3)]
    tight = [(0.0, 40.0), (1.0, 6.0), (0.0, 3.0), (2.0, 8.0)]  # stage 1 isotropic: its axis anywhere
    assert fields.stress_axis_material_axis(aligned, angle_ci95=tight).verdict == HOLDS
    tilted = aligned[:3] + [_fabric(30, 0.3)]
    assert fields.stress_axis_material_axis(tilted, angle_ci95=tight[:3] + [(25.0, 35.0)]).verdict == PARTLY
    # an interval that straddles 10 deg: the fabric is as isotropic as its noise
    noisy = tight[:3] + [(1.0, 31.0)]
    assert fields.stress_axis_material_axis(aligned, angle_ci95=noisy).verdict == UNDETERMINED
    assert fields.minor_direction_contacts_disappear(aligned, [0.01] * 4).verdict == HOLDS
    assert fields.minor_direction_contacts_disappear(aligned[::-1], [0.01] * 4).verdict == FAILS
    assert fields.minor_direction_contacts_disappear(aligned, [0.5] * 4).verdict == UNDETERMINED


def test_combine_measured():
    assert rules.combine_measured([True, True]) == HOLDS
    assert rules.combine_measured([True, None]) == UNDETERMINED
    assert rules.combine_measured([True, False, None]) == PARTLY
    assert rules.combine_measured([False, None]) == FAILS
    assert rules.combine_measured([None]) == UNDETERMINED


def test_rotation_claims():
    assert fields.rotation_mean_near_zero([0.0, 1e-6, -1e-6, 0.0], [1e-5, 2e-5, 3e-5, 4e-5]).verdict == HOLDS
    assert fields.rotation_mean_near_zero([0.0, 1e-5, 0.0, 0.0], [1e-5, 2e-5, 3e-5, 4e-5]).verdict == PARTLY
    # a mean whose interval straddles the limit is not "almost zero" for certain
    assert fields.rotation_mean_near_zero([0.0, 3e-6, 0.0, 0.0], [1e-5, 2e-5, 3e-5, 4e-5],
                                          mean_se=[1e-7, 1e-6, 1e-7, 1e-7]).verdict == UNDETERMINED
    assert fields.rotation_std_increases([1.0, 2.0, 1.5, 3.0], [0.1] * 4).verdict == HOLDS  # stage 4 vs 1
    assert fields.rotation_std_increases([1.0, 2.0, 1.5, 1.2], [0.1] * 4).verdict == UNDETERMINED
    ok = fields.bonded_rotation_negligible({"simulation": [1e-8, 1e-8], "uniform-strain": [0.0, 0.0]}, [1e-4, 1e-4])
    assert ok.verdict == HOLDS
    one = fields.bonded_rotation_negligible({"simulation": [1e-8, 1e-8]}, [1e-4, 1e-4])
    assert one.verdict == PARTLY  # the statement names both methods
    bad = fields.bonded_rotation_negligible({"simulation": [1e-5, 1e-8], "uniform-strain": [0.0, 0.0]},
                                            [1e-4, 1e-4])
    assert bad.verdict == PARTLY


def test_bonded_displacement_linear():
    e = [1.0] * 4
    assert fields.bonded_displacement_linear([5, 5.5, 5, 6], [10, 20, 40, 60], e, e).verdict == HOLDS
    assert fields.bonded_displacement_linear([5, 30, 35, 40], [10, 40, 50, 60], e, e).verdict == PARTLY  # rises
    assert fields.bonded_displacement_linear([5, 30, 70, 80], [10, 40, 50, 60], e, e).verdict == FAILS
    assert fields.bonded_displacement_linear([5, 5, 5, 5], [10, 20, 6, 6], e, e).verdict == UNDETERMINED


def test_particle_stress_claims():
    sig = np.array([[1.0, 0.0], [0.0, 3.0]])
    assert fields.particle_stress_mean_equals_stress([sig * (1 + 1e-13)], [sig]).verdict == HOLDS
    assert fields.particle_stress_mean_equals_stress([sig + 1e-6], [sig]).verdict == FAILS
    c = fields.particle_shear_with_zero_mean([0.0, 1e-3], [4.0, 5.0], [0.08, 0.1])
    assert c.verdict == HOLDS
    assert fields.particle_shear_with_zero_mean([0.0, 1e-3], [4.0, 5.0], [0.08, 0.06],
                                                lambda_xy_se=[0.005, 0.01]).verdict == UNDETERMINED
    assert fields.particle_shear_with_zero_mean([0.0, 0.5], [4.0, 5.0], [0.08, 0.1]).verdict == PARTLY
    assert fields.particle_shear_with_zero_mean([0.0, 0.0], [4.0, 5.0], [0.0, 0.0]).verdict == PARTLY


def test_rho_claims():
    rng = np.random.default_rng(0)
    angle = rng.uniform(0, math.pi, 600)
    trend = -0.5 * np.sin(2 * angle)
    noisy = trend + rng.normal(0, 0.2, angle.size)
    c = fields.rho_similar_more_scatter_in_simulation([trend], [noisy], [angle], [angle])
    assert c.verdict == HOLDS
    # a scatter difference inside the bootstrap noise of 600 contacts decides nothing
    slightly = trend + rng.normal(0, 0.2, angle.size)
    c = fields.rho_similar_more_scatter_in_simulation([noisy], [slightly * 1.01 - 0.01 * trend], [angle], [angle])
    assert c.verdict == UNDETERMINED
    assert fields.rho_similar_more_scatter_in_simulation([noisy], [trend], [angle], [angle]).verdict == PARTLY
    assert fields.rho_similar_more_scatter_in_simulation([trend], [-trend + 0.0 * noisy], [angle],
                                                         [angle]).verdict == FAILS
    # without angles the spread of rho mixes the orientation trend with the scatter
    assert fields.rho_similar_more_scatter_in_simulation([trend], [noisy]).verdict == NOT_TESTED

    concentrated = (np.abs(angle - math.pi / 4) < 0.3) | (np.abs(angle - 3 * math.pi / 4) < 0.3)
    assert fields.sliding_orientation_ranges(angle, concentrated).verdict == HOLDS
    uniform = rng.uniform(size=angle.size) < 0.2
    assert fields.sliding_orientation_ranges(angle, uniform).verdict == FAILS
    assert fields.sliding_orientation_ranges(angle, np.zeros(angle.size, bool)).verdict == FAILS

    assert fields.bonded_rho_exceeds_one([-0.5, -0.9], [0.8, 1.2]).verdict == HOLDS
    assert fields.bonded_rho_exceeds_one([-1.3], [0.8]).verdict == PARTLY
    assert fields.bonded_rho_exceeds_one([-0.9], [0.9]).verdict == FAILS

    bonded = rng.normal(0, 0.1, 500)
    frictional = rng.normal(0, 0.6, 500)  # f_s/(f_n tan phi): f_s/f_n 0.6 tan 15 = 0.16
    assert fields.bonded_rho_less_scatter(bonded, frictional, math.tan(math.radians(15))).verdict == HOLDS
    assert fields.bonded_rho_less_scatter(bonded * 2, frictional, math.tan(math.radians(15))).verdict == PARTLY
    assert fields.bonded_rho_less_scatter(bonded * 10, frictional).verdict == FAILS


def test_ks_range_and_other_packings():
    c = curves.ks_range_similar(None)
    assert c.verdict == NOT_TESTED and "K_s" in c.note
    assert curves.ks_range_similar({0.5: 0.05, 0.75: 0.06, 1.0: 0.08}).verdict == HOLDS
    assert curves.ks_range_similar({0.5: 0.05}).verdict == PARTLY
    assert curves.ks_range_similar({0.5: 0.05, 1.0: 0.2}).verdict == PARTLY
    assert curves.ks_range_similar({0.5: 0.15, 1.0: 0.2}).verdict == FAILS

    a = {"zeta_std_increases": HOLDS, "lambda_spread_increases": PARTLY}
    assert curves.other_packings_similar({"A": a, "B": dict(a)}).verdict == HOLDS
    assert curves.other_packings_similar({"A": a, "B": dict(a, zeta_std_increases=FAILS)}).verdict == PARTLY
    assert curves.other_packings_similar({"A": a}).verdict == NOT_TESTED


def test_sliding_curve_claims():
    ratio = np.linspace(1.0, 3.0, 41)
    sliding = 0.02 * (ratio - 1.0) ** 2
    lost = np.where(ratio > 1.6, 0.01 * (ratio - 1.6), 0.0)
    assert curves.sliding_at_ratio_1p5(ratio, sliding, lost, n_contacts=500).verdict == HOLDS
    assert curves.sliding_at_ratio_1p5(ratio, sliding + 0.1, lost, n_contacts=500).verdict == PARTLY
    # 4.5 % of 100 contacts: the binomial interval straddles 5 %
    assert curves.sliding_at_ratio_1p5(ratio, sliding + 0.04, lost, n_contacts=100).verdict == UNDETERMINED
    assert curves.sliding_at_ratio_1p5(ratio[:5], sliding[:5], lost[:5]).verdict == NOT_TESTED
    assert curves.sliding_and_lost_increase(ratio, sliding, lost).verdict == HOLDS
    rng = np.random.default_rng(1)
    flat = 0.1 + rng.normal(0, 0.01, ratio.size)  # noise about a constant: no trend either way
    assert curves.sliding_and_lost_increase(ratio, flat, lost).verdict == UNDETERMINED
    falling = 0.3 - 0.1 * ratio
    assert curves.sliding_and_lost_increase(ratio, falling, lost).verdict == PARTLY


# ---------------------------------------------------------------- evaluate on stage summaries


def _stat(mean, std, lo=None, hi=None):
    out = {"n": 100, "mean": mean, "std": std}
    if lo is not None:
        out.update(min=lo, max=hi)
    return out


def _stages(zeta_std, lam):
    st = {}
    for k in range(4):
        st[str(k + 1)] = {
            "increment": 10 * (k + 1),
            "stress": [[1.0e4, 0.0], [0.0, 1.0e4 * (1 + k)]],
            "fabric": _fabric(0, 0.05 * k).tolist(),
            "zeta": _stat(0.5, zeta_std[k]),
            "rotation_increment": _stat(1e-9, 1e-6 * (k + 1)),
            "lambda": {c: _stat(0.0, v[k]) for c, v in lam.items()},
            "rho": _stat(0.0, 0.3, -0.8 - 0.2 * k, 0.7 + 0.2 * k),
        }
    return st


def test_evaluate_reads_stage_summaries():
    lam = {"xx": [0.234, 0.2, 0.1, 0.083], "xy": [0.116, 0.11, 0.105, 0.100], "yy": [0.199, 0.2, 0.25, 0.296]}
    frictional = _stages([11.9, 18.6, 46.6, 36.0], lam)
    bonded = _stages([4.0, 4.0, 4.0, 4.0], lam)
    curve = {"increment": np.arange(1, 50), "axial_strain": 1e-4 * np.arange(1, 50)}
    m = {"stages": {"A-frictional": {"simulation": frictional}, "B-frictional": {"simulation": frictional},
                    "A-bonded": {"simulation": bonded, "uniform-strain": bonded}},
         "curves": {"A-bonded": {"simulation": curve, "uniform-strain": curve}},
         "packing_info": {"A-bonded": {"coordination_number": 4.3}}}
    by_key = {c.key: c for c in claims.evaluate(m)}
    assert by_key["zeta_std_increases"].verdict == HOLDS  # no errors in these stages: points
    assert by_key["fit_good_stage2_worse_3_4"].verdict == PARTLY  # 18.6 above the bonded 4.0
    assert by_key["lambda_spread_increases"].verdict in (PARTLY, FAILS)
    assert by_key["particle_shear_grows"].verdict == NOT_TESTED  # no particle_shear_xy in these stages
    assert by_key["minor_direction_contacts_disappear"].verdict == HOLDS
    assert by_key["stress_axis_material_axis"].verdict == HOLDS
    assert by_key["bonded_displacement_linear"].verdict == HOLDS
    assert by_key["bonded_rotation_negligible"].verdict == HOLDS  # 1e-9 rad against 5e-6 of 1e-4
    assert by_key["bonded_rho_exceeds_one"].verdict == HOLDS
    assert by_key["coordination_number_A"].verdict == statements.PACKING_DIFFERENCE
    assert by_key["other_packings_similar"].verdict == HOLDS
    assert by_key["zeta_mean_near_zero"].verdict == HOLDS
    assert by_key["rotation_mean_near_zero"].verdict == HOLDS
    assert by_key["table3_absolute"].verdict == NOT_TESTED
    assert "moduli" in by_key["table3_absolute"].note


def test_evaluate_names_a_missing_stage():
    lam = {"xx": [0.1, 0.2, 0.3, 0.4]}
    st = _stages([1.0, 2.0, 3.0, 4.0], lam)
    del st["4"]  # an unfinished run
    by_key = {c.key: c for c in claims.evaluate({"stages": {"A-frictional": {"simulation": st}}})}
    assert by_key["zeta_std_increases"].verdict == NOT_TESTED
    assert "'4'" in by_key["zeta_std_increases"].note
