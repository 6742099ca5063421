"""The generic rules a verdict is decided by (pure functions of numbers).

Comparisons beyond the noise of their figures (:func:`above`, :func:`rising`,
:func:`small_against_spread`, on :mod:`granmech.uncertainty`), the combination of parts
(:func:`combine_measured`), and the point rules of exact figures (:func:`close_then_deviate`,
:func:`within`, :func:`combine`); :func:`monotone_increase`, :func:`near_zero`,
:func:`similar`, :func:`greater` and :func:`spreads_per_component` for callers that
compare points without errors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ...uncertainty import ABOVE, BELOW, Z95, bootstrap, compare, trend
from ...uncertainty import UNDETERMINED as UNDETERMINED_OUTCOME
from .statements import CLOSE, DEVIATE, FAILS, HOLDS, PARTLY, UNDETERMINED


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


def _first_last(values, ses, what: str, unit: str = "") -> tuple[bool | None, str]:
    v = _finite(values)
    e = _ses(ses, v.size)
    flag, text = above(v[-1], e[-1], v[0], e[0], (f"stage {v.size}", "stage 1"))
    return flag, f"{what}{unit}: {text}"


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
