"""The statistics of an ensemble: :func:`mean_ci95` (mean, sample standard deviation
and the Student-t 95 % interval over the seeds), :func:`summarize` (per grid point) and
:func:`fit_power_law`.
"""

from __future__ import annotations

import json
import math
import numbers


def mean_ci95(values) -> tuple[float, float, float, float]:
    """Mean, sample standard deviation (ddof = 1) and Student-t 95 % interval of the mean.

    ``mean -+ t_{0.975, n-1} s / sqrt(n)``, with the Student-t quantile of
    ``scipy.stats.t.ppf(0.975, n - 1)`` (computed by ``scipy.special.stdtrit``, the
    function it calls, without scipy.stats' second of import); the standard deviation
    and the interval are NaN for fewer than two values.

    Returns
    -------
    mean, std, low, high : float
    """
    import numpy as np
    from scipy.special import stdtrit

    x = np.asarray(values, dtype=float)
    n = len(x)
    if n == 0:
        return (math.nan,) * 4
    mean = float(x.mean())
    if n < 2:
        return mean, math.nan, math.nan, math.nan
    std = float(x.std(ddof=1))
    half = float(stdtrit(n - 1, 0.975)) * std / math.sqrt(n)
    return mean, std, mean - half, mean + half


def fit_power_law(x, y) -> dict:
    """Least squares of ``log y = log a + b log x``: the exponent b with its Student-t
    95 % interval (``b -+ t_{0.975, n-2} SE(b)``), and the prefactor a.

    Returns
    -------
    dict
        ``exponent``, ``ci95_low``, ``ci95_high``, ``prefactor``, ``n`` (points used:
        finite and positive); NaN where fewer than three points or one x.
    """
    import numpy as np
    from scipy.special import stdtrit

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    lx, ly = np.log(x[keep]), np.log(y[keep])
    n = int(keep.sum())
    if n < 3 or np.ptp(lx) == 0:
        return {"exponent": math.nan, "ci95_low": math.nan, "ci95_high": math.nan, "prefactor": math.nan, "n": n}
    sxx = float(((lx - lx.mean()) ** 2).sum())
    slope = float(((lx - lx.mean()) * (ly - ly.mean())).sum() / sxx)
    intercept = float(ly.mean() - slope * lx.mean())
    residual = ly - (intercept + slope * lx)
    half = float(stdtrit(n - 2, 0.975)) * math.sqrt(float((residual ** 2).sum()) / (n - 2) / sxx)
    return {"exponent": slope, "ci95_low": slope - half, "ci95_high": slope + half,
            "prefactor": math.exp(intercept), "n": n}


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def summarize(rows: list[dict], group_keys) -> list[dict]:
    """One row per grid point: ``<column>:mean``, ``:std``, ``:ci95_low``, ``:ci95_high``
    of every numeric column over the grid point's finished cases (status "ok"; NaN
    values left out), ``count`` (those cases) and ``failed`` (the others).

    Parameters
    ----------
    rows : list of dict
        results.csv's rows (:func:`result_rows`).
    group_keys : sequence of str
        The grid keys (not the seed): one summary row per combination present.
    """
    groups: dict = {}
    for row in rows:
        groups.setdefault(tuple(json.dumps(row[k]) for k in group_keys), []).append(row)
    skip = set(group_keys) | {"seed", "wall_s"}
    out = []
    for members in groups.values():
        ok = [r for r in members if r["status"] == "ok"]
        summary = {k: members[0][k] for k in group_keys}
        summary.update(count=len(ok), failed=len(members) - len(ok))
        columns = [c for c in (ok[0] if ok else {}) if c not in skip and all(_is_number(r.get(c)) for r in ok)]
        for column in columns:
            values = [float(r[column]) for r in ok if math.isfinite(float(r[column]))]
            mean, std, low, high = mean_ci95(values)
            summary.update({f"{column}:mean": mean, f"{column}:std": std, f"{column}:ci95_low": low,
                            f"{column}:ci95_high": high})
        out.append(summary)
    return out
