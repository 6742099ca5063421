"""The figures the README quotes for a loading run, from its run folder.

    granmech run examples/triaxial_yade.toml --engine relaxation   # runs/yade-triaxial/
    python examples/summarize_run.py runs/yade-triaxial
    granmech run examples/biaxial_A_bonded.toml                    # runs/A-bonded/
    python examples/summarize_run.py runs/A-bonded

Prints, per method: the increments of the compression (and how many were
rearrangements of the network), the first peak of the stress ratio and its axial
strain, the ratio at 1 % and at the end, the median and the 1-99 % band of the ratio
past 1 %, the fraction of the contacts sliding at the end, the volumetric strain at
1 % and at the end, the largest residual and the drift of the lateral and shear
stresses from their targets; and, for a run by both methods, how much less axial
strain the uniform strain model takes than the simulation at the simulation's stress
ratios (smallest and largest, %).  Every number of the README's paragraphs on these
two runs comes from this script, and tests/test_readme_figures.py compares them with
the README's text.
"""
from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np


def summary(method_dir: str, confinement: float) -> dict:
    """The quoted figures of one method's ``history.csv`` (compression rows only)."""
    with open(os.path.join(method_dir, "history.csv"), newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] in ("compression", "post-peak")]
    if not rows:
        raise SystemExit(f"{method_dir}: no compression increment")
    axial = "zz" if "stress_zz" in rows[0] else "yy"
    column = {key: np.array([float(r[key]) for r in rows]) for key in rows[0]
              if key not in ("phase", "message", "converged")}
    strain, ratio = column[f"strain_{axial}"], column["stress_ratio"]
    ev = column["volumetric_strain"]
    rising = np.flatnonzero(np.diff(ratio) < 0)
    first_peak = int(rising[0]) if rising.size else len(ratio) - 1
    past = strain >= 0.01
    lateral = [k for k in column if k.startswith("stress_") and len(k) == 9 and k != f"stress_{axial}"]
    drift = max(float(np.abs(column[k] - (confinement if k[-2] == k[-1] else 0.0)).max()) for k in lateral)
    sliding = column.get("sliding_of_start", column.get("active_sliding_fraction", column["sliding_fraction"]))

    def at(x: float, values: np.ndarray) -> float:
        return float(np.interp(x, strain, values)) if strain[-1] >= x else float("nan")

    return {
        "increments": len(rows),
        "rearrangements": sum(r["message"].startswith("rearrangement") for r in rows),
        "first_peak": {"stress_ratio": float(ratio[first_peak]), "axial_strain": float(strain[first_peak])},
        "stress_ratio_at_1pct": at(0.01, ratio),
        "stress_ratio_at_end": float(ratio[-1]), "axial_strain_at_end": float(strain[-1]),
        "past_1pct": ({"median": float(np.median(ratio[past])),
                       "band_1_99": [float(v) for v in np.percentile(ratio[past], [1, 99])]}
                      if past.any() else None),
        "sliding_fraction_at_end": float(sliding[-1]),
        "volumetric_strain_at_1pct": at(0.01, ev), "volumetric_strain_at_end": float(ev[-1]),
        "largest_residual": float(column["residual"].max()),
        "largest_drift_of_held_stresses_Pa": drift,
    }


def _curve(method_dir: str) -> tuple[np.ndarray, np.ndarray]:
    """(stress ratio, axial strain) of the compression rows of ``history.csv``."""
    with open(os.path.join(method_dir, "history.csv"), newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] in ("compression", "post-peak")]
    axial = "zz" if rows and "stress_zz" in rows[0] else "yy"
    return (np.array([float(r["stress_ratio"]) for r in rows]),
            np.array([float(r[f"strain_{axial}"]) for r in rows]))


def uniform_strain_below_simulation(run_dir: str) -> list[float] | None:
    """Smallest and largest ``1 - eps_US / eps_sim`` (%) of the axial strain at the
    simulation's stress ratios (the uniform strain curve interpolated there, where it
    rises monotonically and covers them), or None without both methods."""
    dirs = [os.path.join(run_dir, m) for m in ("simulation", "uniform-strain")]
    if not all(os.path.isfile(os.path.join(d, "history.csv")) for d in dirs):
        return None
    (ratio_s, strain_s), (ratio_u, strain_u) = (_curve(d) for d in dirs)
    rising = np.concatenate([[True], np.diff(ratio_u) > 0]) if ratio_u.size else ratio_u.astype(bool)
    ratio_u, strain_u = ratio_u[rising], strain_u[rising]
    # (the two methods' ratios at one load differ by round-off: 1e-9 of slack)
    keep = ((strain_s > 0) & (ratio_s >= ratio_u.min(initial=np.inf) * (1 - 1e-9))
            & (ratio_s <= ratio_u.max(initial=-np.inf) * (1 + 1e-9)))
    if not keep.any():
        return None
    below = 100.0 * (1.0 - np.interp(ratio_s[keep], ratio_u, strain_u) / strain_s[keep])
    return [float(below.min()), float(below.max())]


def summarize(run_dir: str) -> dict:
    """Every quoted figure of a run folder: per method (:func:`summary`) and, with both
    methods, ``"uniform_strain_below_simulation_pct"``."""
    with open(os.path.join(run_dir, "config.json"), encoding="utf-8") as fh:
        config = json.load(fh)
    out = {m: summary(os.path.join(run_dir, m), float(config["loading"]["confinement"]))
           for m in config["solver"]["methods"] if os.path.isdir(os.path.join(run_dir, m))}
    both = uniform_strain_below_simulation(run_dir)
    if both is not None:
        out["uniform_strain_below_simulation_pct"] = both
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not os.path.isdir(argv[0]):
        print("usage: python examples/summarize_run.py RUN_DIR", file=sys.stderr)
        return 2
    print(json.dumps(summarize(argv[0]), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
