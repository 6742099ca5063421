"""The figures the README quotes for a triaxial run, from its run folder.

    granmech run examples/triaxial_yade.toml          # writes runs/yade-triaxial/
    python examples/summarize_triaxial.py runs/yade-triaxial

Prints, per method: the increments of the compression (and how many were
rearrangements of the network), the first peak of the stress ratio and its axial
strain, the ratio at 1 % and at the end, the median and the 1-99 % band of the ratio
past 1 %, the fraction of the contacts sliding at the end, the volumetric strain at
1 % and at the end, the largest residual and the drift of the lateral and shear
stresses from their targets.  Every number of the README's paragraph on the YADE
triaxial test comes from this script.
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


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not os.path.isdir(argv[0]):
        print("usage: python examples/summarize_triaxial.py RUN_DIR", file=sys.stderr)
        return 2
    run_dir = argv[0]
    with open(os.path.join(run_dir, "config.json"), encoding="utf-8") as fh:
        config = json.load(fh)
    out = {m: summary(os.path.join(run_dir, m), float(config["loading"]["confinement"]))
           for m in config["solver"]["methods"] if os.path.isdir(os.path.join(run_dir, m))}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
