"""The noise a verdict is measured against: bootstrap intervals and interval rules.

A statistic of one state (the std of zeta over the particles, the anisotropy of the
fabric over the contacts, a fraction of sliding contacts) is one draw from a packing:
another packing of the same kind, or another sample of its particles, gives another
value.  Each statistic the study's verdicts rest on therefore carries its **bootstrap
standard error** over the items it is computed from (particles or contacts,
resampled with replacement, :data:`BOOTSTRAP_SAMPLES` resamples from a fixed seed, so
that a rerun gives the same interval) and its 95 % percentile interval.

Comparisons use the standard errors (normal approximation, :data:`Z95`):

* :func:`compare` -- is ``a`` above ``b``?  "above" when ``a - b`` clears zero by
  ``Z95`` combined standard errors, "below" when it falls short by as much,
  "undetermined" in between: a difference inside the noise is a win for neither side;
* :func:`trend` -- the least-squares slope of a statistic against the stage index with
  its standard error, rising/falling/undetermined by the same rule (a trend tested as
  a trend, not as strict monotonicity of noisy points);
* :func:`against` -- a statistic against a fixed threshold.

Stages of one run share their particles, so their statistics are positively
correlated; combining their errors as independent (as here) overestimates the
error of a difference: the rules err towards "undetermined", never towards a verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

#: bootstrap resamples of a statistic (the standard error to ~4 %)
BOOTSTRAP_SAMPLES = 400
#: seed of the resampling (fixed: the same data give the same interval)
BOOTSTRAP_SEED = 20231
#: two-sided 95 % quantile of the normal distribution
Z95 = 1.959963984540054

ABOVE, BELOW, UNDETERMINED = "above", "below", "undetermined"


def bootstrap(values, statistic: Callable[[np.ndarray], np.ndarray], n_samples: int = BOOTSTRAP_SAMPLES,
              seed: int = BOOTSTRAP_SEED) -> dict:
    """A statistic with its bootstrap standard error and 95 % percentile interval.

    Parameters
    ----------
    values : array, (n, ...)
        The items (particles or contacts) along the first axis.
    statistic : callable
        Vectorised over resamples: maps an array (B, n, ...) to (B,).
    n_samples : int
        Number of resamples B.
    seed : int
        Seed of the resampling.

    Returns
    -------
    dict
        ``value`` (the statistic of ``values``), ``se`` (the std of the resampled
        statistics), ``ci95`` ([2.5 %, 97.5 %] percentiles), ``n`` (items).  With
        fewer than two items ``se`` is NaN.
    """
    a = np.asarray(values, dtype=float)
    n = len(a)
    if n == 0:
        raise ValueError("bootstrap needs at least one value")
    value = float(statistic(a[None])[0])
    if n < 2:
        return {"value": value, "se": math.nan, "ci95": [math.nan, math.nan], "n": n}
    rng = np.random.default_rng(seed)
    out = np.empty(n_samples)
    chunk = max(1, min(n_samples, 2_000_000 // max(a[0].size * n, 1)))  # bound the memory of one block
    for start in range(0, n_samples, chunk):
        idx = rng.integers(0, n, size=(min(chunk, n_samples - start), n))
        out[start:start + len(idx)] = statistic(a[idx])
    out = out[np.isfinite(out)]
    if out.size < 2:
        return {"value": value, "se": math.nan, "ci95": [math.nan, math.nan], "n": n}
    lo, hi = np.percentile(out, [2.5, 97.5])
    return {"value": value, "se": float(out.std(ddof=1)), "ci95": [float(lo), float(hi)], "n": n}


def mean_std_intervals(values) -> dict:
    """Bootstrap errors of the mean and of the (population) std of ``values`` (n,):
    ``{"mean": {...}, "std": {...}}`` as :func:`bootstrap` returns them."""
    v = np.asarray(values, dtype=float).ravel()
    return {"mean": bootstrap(v, lambda a: a.mean(axis=1)), "std": bootstrap(v, lambda a: a.std(axis=1))}


def fraction_error(fraction: float, n: int) -> float:
    """Binomial standard error of a fraction of ``n`` items, ``sqrt(p (1 - p) / n)``;
    at p = 0 or 1 the error of one item, ``1/n``, so that a count of zero is not
    certainty."""
    p = float(fraction)
    if n <= 0:
        return math.nan
    return max(math.sqrt(max(p * (1.0 - p), 0.0) / n), 1.0 / n)


def _se(x) -> float:
    return 0.0 if x is None or not np.isfinite(float(x)) else float(x)


def compare(a: float, se_a: float | None, b: float, se_b: float | None, z: float = Z95) -> tuple[str, float, float]:
    """Is ``a`` above ``b`` beyond the noise?

    Returns
    -------
    outcome : {"above", "below", "undetermined"}
    difference, half_width : float
        ``a - b`` and ``z sqrt(se_a^2 + se_b^2)`` (missing errors count as 0).
    """
    d = float(a) - float(b)
    half = z * math.hypot(_se(se_a), _se(se_b))
    if d - half > 0:
        return ABOVE, d, half
    if d + half < 0:
        return BELOW, d, half
    return UNDETERMINED, d, half


def against(value: float, se: float | None, threshold: float, z: float = Z95) -> tuple[str, float]:
    """``value`` against a fixed ``threshold``: (:func:`compare`'s outcome, half width)."""
    outcome, _, half = compare(value, se, threshold, 0.0, z)
    return outcome, half


def trend(values: Sequence[float], ses: Sequence[float] | None = None, x: Sequence[float] | None = None,
          z: float = Z95) -> tuple[str, float, float]:
    """Least-squares slope of ``values`` against ``x`` (default 1, 2, ...) with its error.

    The slope is ``sum_k c_k v_k`` with ``c_k = (x_k - mean x) / sum (x - mean x)^2``;
    its standard error ``sqrt(sum c_k^2 se_k^2)`` (the values' own errors, taken as
    independent).

    Returns
    -------
    outcome : {"above", "below", "undetermined"}
        "above" (rising) if the slope clears zero by ``z`` errors, "below" (falling)
        if it falls short by as much.
    slope, half_width : float
    """
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        raise ValueError("a trend needs at least two values")
    xs = np.arange(1.0, v.size + 1.0) if x is None else np.asarray(x, dtype=float)
    c = (xs - xs.mean()) / np.sum((xs - xs.mean()) ** 2)
    e = np.zeros_like(v) if ses is None else np.array([_se(s) for s in ses])
    slope = float(c @ v)
    half = z * float(np.sqrt(np.sum(c**2 * e**2)))
    if slope - half > 0:
        return ABOVE, slope, half
    if slope + half < 0:
        return BELOW, slope, half
    return UNDETERMINED, slope, half


def slope_fit(x: Sequence[float], y: Sequence[float], z: float = Z95) -> tuple[str, float, float]:
    """Ordinary least-squares slope of ``y`` on ``x`` with the half width of its 95 %
    interval from the residuals (t-free normal approximation; at least 3 points), and
    :func:`compare`'s outcome of the slope against zero."""
    xs, ys = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if xs.size < 3:
        raise ValueError("a fitted slope needs at least three points")
    dx = xs - xs.mean()
    sxx = float(np.sum(dx**2))
    if sxx == 0:
        raise ValueError("the points share one x: no slope")
    slope = float(np.sum(dx * (ys - ys.mean())) / sxx)
    resid = ys - ys.mean() - slope * dx
    se = math.sqrt(float(np.sum(resid**2)) / (xs.size - 2) / sxx)
    outcome, half = against(slope, se, 0.0, z)
    return outcome, slope, half


__all__ = [
    "ABOVE",
    "BELOW",
    "BOOTSTRAP_SAMPLES",
    "BOOTSTRAP_SEED",
    "UNDETERMINED",
    "Z95",
    "against",
    "bootstrap",
    "compare",
    "fraction_error",
    "mean_std_intervals",
    "slope_fit",
    "trend",
]
