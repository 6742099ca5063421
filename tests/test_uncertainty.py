"""The noise verdicts are measured against (granmech.uncertainty): bootstrap errors
against their analytic values, and the interval rules on cases with a known answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granmech.uncertainty import (ABOVE, BELOW, UNDETERMINED, Z95, bootstrap, compare, fraction_error,
                                  mean_std_intervals, slope_fit, trend)


def test_bootstrap_error_of_a_mean_is_sigma_over_root_n():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, 900)
    b = mean_std_intervals(x)
    se = x.std() / math.sqrt(x.size)  # the bootstrap's own limit: the plug-in sigma / sqrt(n)
    assert b["mean"]["value"] == pytest.approx(x.mean(), rel=1e-15)
    assert b["mean"]["se"] == pytest.approx(se, rel=0.1)  # 400 resamples: ~4 % scatter of the se
    lo, hi = b["mean"]["ci95"]
    assert lo < x.mean() < hi and (hi - lo) == pytest.approx(2 * 1.96 * se, rel=0.15)
    # the std of a normal sample: se ~ sigma / sqrt(2 n)
    assert b["std"]["se"] == pytest.approx(x.std() / math.sqrt(2 * x.size), rel=0.15)


def test_bootstrap_is_reproducible_and_vectorised_statistics_agree():
    x = np.arange(50.0) ** 1.5
    a = bootstrap(x, lambda v: np.median(v, axis=1))
    b = bootstrap(x, lambda v: np.median(v, axis=1))
    assert a == b  # a fixed seed: the same data give the same interval
    assert a["value"] == np.median(x)
    one = bootstrap(np.array([2.0]), lambda v: v.mean(axis=1))
    assert one["value"] == 2.0 and math.isnan(one["se"])
    with pytest.raises(ValueError):
        bootstrap(np.array([]), lambda v: v.mean(axis=1))


def test_compare_and_trend_decide_only_beyond_the_noise():
    assert compare(2.0, 0.1, 1.0, 0.1)[0] == ABOVE
    assert compare(1.0, 0.1, 2.0, 0.1)[0] == BELOW
    outcome, d, half = compare(1.2, 0.1, 1.0, 0.1)  # 0.2 < 1.96 * 0.141
    assert outcome == UNDETERMINED and d == pytest.approx(0.2) and half == pytest.approx(1.96 * math.sqrt(0.02),
                                                                                        rel=1e-3)
    assert compare(1.2, None, 1.0, None)[0] == ABOVE  # no errors given: points
    # the slope of 1, 2, 3, 4 is 1; its error sqrt(sum c_k^2) se with c = (x - 2.5)/5
    outcome, slope, half = trend([1.0, 2.0, 3.0, 4.0], [0.5] * 4)
    assert outcome == ABOVE and slope == pytest.approx(1.0) and half == pytest.approx(Z95 * 0.5 / math.sqrt(5))
    assert trend([1.0, 2.0, 3.0, 4.0], [5.0] * 4)[0] == UNDETERMINED
    assert trend([4.0, 3.0, 2.0, 1.0], [0.1] * 4)[0] == BELOW


def test_slope_fit_finds_a_known_slope_within_its_interval():
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 1.0, 40)
    y = 0.3 * x + rng.normal(0, 0.05, x.size)
    outcome, slope, half = slope_fit(x, y)
    assert outcome == ABOVE and abs(slope - 0.3) < half
    assert slope_fit(x, 0.1 + rng.normal(0, 0.05, x.size))[0] == UNDETERMINED
    with pytest.raises(ValueError):
        slope_fit([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])


def test_fraction_error_is_binomial_and_a_zero_count_is_not_certainty():
    assert fraction_error(0.2, 400) == pytest.approx(0.02)
    assert fraction_error(0.0, 500) == pytest.approx(1 / 500)
