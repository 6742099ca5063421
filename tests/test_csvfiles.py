"""One convention for every CSV file granmech writes (granmech.runtime.csvfiles,
docs/conventions.md "CSV files"): a missing value is an empty cell, never ``nan``;
floats with all their digits.  Checked on the cell itself and on each writer: a
sweep's summary.csv (the interval of a single case), claims.csv and the study's
tables, ensemble.csv, a figure's CSV, and a run's history.csv and stress_strain.csv.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from granmech.runtime.csvfiles import cell, read_float, write_rows


def _rows(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _no_nan_text(path) -> None:
    with open(path, newline="", encoding="utf-8") as fh:
        cells = [c for row in csv.reader(fh) for c in row]
    assert not [c for c in cells if c.strip().lower() in ("nan", "-nan", "none")], path


def test_a_missing_value_is_an_empty_cell_and_floats_keep_their_digits(tmp_path):
    assert [cell(v) for v in (None, math.nan, np.nan, np.float32("nan"))] == ["", "", "", ""]
    assert [cell(v) for v in (0.1 + 0.2, np.float64(1e-300), math.inf, -np.inf)] == [
        "0.30000000000000004", "1e-300", "inf", "-inf"]
    assert [cell(v) for v in (3, np.int64(-4), True, np.bool_(False), "a,b")] == ["3", "-4", "True", "False", "a,b"]
    assert math.isnan(read_float("")) and read_float(cell(0.1 + 0.2)) == 0.1 + 0.2 and read_float("inf") == math.inf
    with pytest.raises(ValueError):
        read_float("abc")
    path = write_rows(str(tmp_path / "t.csv"), ["a", "b"], [[1.5, math.nan], [None, "x"]], atomic=True)
    assert _rows(path) == [{"a": "1.5", "b": ""}, {"a": "", "b": "x"}]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]  # no temporary file left


def test_sweep_summary_leaves_the_interval_of_a_single_case_empty(tmp_path):
    """docs/sweep.md: std and ci95 are "empty for a single case" (they were written nan)."""
    from granmech.ensembles import sweep
    from granmech.ensembles import statistics

    rows = [{"p": 1.0, "seed": s, "status": "ok", "x": v} for s, v in enumerate([1.0, 2.0])]
    rows += [{"p": 2.0, "seed": 0, "status": "ok", "x": 10.0}, {"p": 3.0, "seed": 0, "status": "error", "x": None}]
    summary = statistics.summarize(rows, ["p"])
    path = str(tmp_path / "summary.csv")
    sweep._write_csv(path, summary, sweep._columns(summary, tail=()))
    out = {r["p"]: r for r in _rows(path)}
    assert [out["2.0"][f"x:{s}"] for s in ("mean", "std", "ci95_low", "ci95_high")] == ["10.0", "", "", ""]
    assert read_float(out["1.0"]["x:std"]) == pytest.approx(math.sqrt(0.5))
    assert out["3.0"]["count"] == "0" and out["3.0"]["x:mean"] == ""
    _no_nan_text(path)


def test_claims_csv_and_ensemble_csv_leave_missing_figures_empty(tmp_path):
    from granmech.ensembles import seeds as ensemble
    from granmech.study import measurements, report

    claim = {f: "text" for f in measurements.CLAIM_FIELDS} | {"figure": math.nan, "threshold": 0.1}
    report._write_csv(str(tmp_path / "claims.csv"), list(measurements.CLAIM_FIELDS),
                      [[claim[f] for f in measurements.CLAIM_FIELDS]])
    row = _rows(tmp_path / "claims.csv")[0]
    assert row["figure"] == "" and row["threshold"] == "0.1"
    result = {"seeds": [0, 1], "claims": [{"key": "k", "packing": "A", "verdict": "undetermined", "reason": "r",
                                           "figure_mean": math.nan, "figure_lo": math.nan, "figure_hi": math.nan,
                                           "threshold": 0.5, "holds_above": True, "verdicts": {0: "holds"},
                                           "figures": {0: 0.25}}]}
    ensemble._write_tables(str(tmp_path), result)
    row = _rows(tmp_path / "ensemble.csv")[0]
    assert [row[k] for k in ("figure_mean", "figure_ci95_low", "figure_ci95_high")] == ["", "", ""]
    assert [row[k] for k in ("verdict_seed0", "verdict_seed1", "figure_seed0", "figure_seed1")] == [
        "holds", "", "0.25", ""]
    for name in ("claims.csv", "ensemble.csv"):
        _no_nan_text(tmp_path / name)


def test_a_figures_csv_leaves_a_missing_value_empty(tmp_path):
    from granmech.study import figures

    records = {"uniform-strain": {"relative_difference": {"E_xx": 0.1, "G_xy": 0.2}},
               "particle": {"relative_difference": {"E_xx": 0.05}}}  # no G_xy
    paths = figures.fig_hypotheses({"A": records}, str(tmp_path), methods=("uniform-strain", "particle"))
    rows = {(r["method"], r["modulus"]): r["relative_difference_percent"] for r in _rows(paths[2])}
    assert rows[("particle", "G_xy")] == "" and read_float(rows[("uniform-strain", "G_xy")]) == pytest.approx(20.0)
    _no_nan_text(paths[2])


def test_a_runs_history_and_stress_strain_have_no_missing_numbers(tmp_path):
    """history.csv and stress_strain.csv: every numeric cell a finite number (a run
    never records a non-finite state); the only empty cells are ``message`` (none)."""
    from granmech.generation.compaction import generate_packing, make_radii
    from granmech.io import write_packing
    from granmech.laws import LinearBonded
    from granmech.study.run_analysis import analyze_run
    from granmech.runs.config import config_from_dict
    from granmech.runs.runner import run

    law = LinearBonded(1.75e6, 8.8e5)
    res = generate_packing(30, 2, make_radii(30, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=4)
    write_packing(str(tmp_path / "p.npz"), res.packing, res.contacts, res.state)
    run(config_from_dict({"packing": {"file": "p.npz"}, "law": {"name": "bonded", "kn": 1.75e6, "ks": 8.8e5},
                          "loading": {"confinement": 17250.0, "increment": 3000.0, "max_increments": 3},
                          "solver": {"methods": ["uniform-strain"]}, "output": {"folder": "run"}}, str(tmp_path)))
    analyze_run(str(tmp_path / "run"))
    for name in ("history.csv", "stress_strain.csv"):
        path = tmp_path / "run" / "uniform-strain" / name
        _no_nan_text(path)
        for row in _rows(path):
            for key, text in row.items():
                if key in ("phase", "converged", "message"):
                    continue
                assert math.isfinite(float(text)), (name, key, text)
            assert row.get("message", "") == ""
