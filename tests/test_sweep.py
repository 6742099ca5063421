"""granmech sweep: ensembles on dask.distributed, their bookkeeping and their statistics.

Small cases (36 two-size disks, Hertz-Mindlin, a third of a second each).  Facts:
the rows of a sweep on a 2-worker LocalCluster are those of the cases run one by one
in this process, number for number; a resumed sweep computes only the cases without a
result (counted), and refuses one whose sweep file changed a finished case; the 95 %
interval of a known sample is the hand value; a failing case is recorded, left out of
the summary, and not fatal; bad sweep files end in one line; dask stays out of every
other command's start-up.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import cli_result
from granmech.ensembles import sweep as sweep_module
from granmech.ensembles import tasks
from granmech.runtime import backends
from granmech.errors import GranmechError
from granmech.ensembles.tasks import lost_result
from granmech.runtime.backends import DaskBackend, SerialBackend
from granmech.ensembles.tasks import run_case
from granmech.ensembles.sweep import describe_sweep_schema, run_sweep
from granmech.ensembles.statistics import fit_power_law, mean_ci95, summarize
from granmech.ensembles.sweep_file import load_sweep

ROOT = Path(__file__).resolve().parents[1]

BASE = """
[base]
dim = 2
n = 36
diameter = 12.7e-3
size_ratio = 0.714285714
small_fraction = 0.5
shear_modulus = 2.1e9
poisson_ratio = 0.1
friction_angle = 15.0
"""


def _write(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _grid(pressures="[17.25e3, 1e5]", seeds="[0, 1]", extra_output="") -> str:
    return (BASE + f"\n[grid]\npressure = {pressures}\nseeds = {seeds}\n\n[output]\nfolder = \"out\"\n"
            + extra_output)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


class CountingBackend(SerialBackend):
    """The serial backend, counting the tasks it is given; ``stop_after`` results it
    raises KeyboardInterrupt (a Ctrl-C between two cases); ``lose`` indices come back
    as lost tasks (a worker that died)."""

    def __init__(self, stop_after=None, lose=()):
        self.tasks = 0
        self.stop_after = stop_after
        self.lose = set(lose)

    def map_unordered(self, fn, tasks, lost=None):
        self.tasks += len(tasks)
        for done, task in enumerate(tasks):
            if self.stop_after is not None and done == self.stop_after:
                raise KeyboardInterrupt
            yield done, lost(RuntimeError("worker died")) if done in self.lose else fn(task)


# ---------------------------------------------------------------- Dask = serial


def _assert_rows_are_the_serial_ones(path: Path) -> list[dict]:
    """results.csv of the sweep file ``path`` holds, number for number, what
    run_case gives for each case in this process; returns the rows."""
    rows = _rows(path.parent / "out" / "results.csv")
    sweep = load_sweep(path)
    assert [(float(r["pressure"]), int(r["seed"])) for r in rows] == [
        (c.coordinates["pressure"], c.coordinates["seed"]) for c in sweep.cases]
    for row, case in zip(rows, sweep.cases):
        serial = run_case(case.task)
        assert serial["status"] == row["status"] == "ok"
        assert json.loads(row["config"]) == case.config
        assert len(serial["values"]) > 20
        for column, value in serial["values"].items():
            cell = row[column]
            assert (cell == str(value)) if isinstance(value, bool) else float(cell) == value, column
    return rows


def test_local_cluster_rows_equal_the_cases_run_one_by_one(tmp_path, capsys):
    plot = ('plot = [["uniform-strain:K", "simulation:K"], "simulation:G/K"]\nlog_x = true\nlog_y = true\n'
            "fit = true\nreference_exponent = 0.5\n")
    path = _write(tmp_path, _grid(extra_output=plot))
    rc, out, err = cli_result(capsys, "sweep", path, "--workers", "2", "--quiet")
    assert rc == 0, err
    assert "4 cases: 4 computed" in out
    rows = _assert_rows_are_the_serial_ones(path)
    summary = _rows(tmp_path / "out" / "summary.csv")
    assert [(float(s["pressure"]), int(s["count"]), int(s["failed"])) for s in summary] == [(17250.0, 2, 0),
                                                                                            (1e5, 2, 0)]
    for name in ("uniform-strain_K__simulation_K.png", "simulation_G_over_K.png"):
        assert (tmp_path / "out" / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fits = _rows(tmp_path / "out" / "fits.csv")
    assert [f["measure"] for f in fits] == ["uniform-strain:K", "simulation:K", "simulation:G/K"]
    assert all(int(f["n"]) == 4 for f in fits)
    if (tmp_path / "out" / "results.parquet").exists():
        import pyarrow.parquet as pq

        table = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
        assert [t["simulation:G_xy"] for t in table] == [float(r["simulation:G_xy"]) for r in rows]


def test_a_scheduler_address_gives_the_same_rows(tmp_path, capsys):
    import logging

    import dask
    from dask.distributed import LocalCluster

    with dask.config.set({"distributed.worker.multiprocessing-method": "fork"}):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    try:
        path = _write(tmp_path, _grid())
        rc, _, err = cli_result(capsys, "sweep", path, "--scheduler", cluster.scheduler_address, "--quiet")
    finally:
        cluster.close()
    assert rc == 0, err
    _assert_rows_are_the_serial_ones(path)


def test_spawned_workers_give_the_same_rows(tmp_path):
    """Workers started by ``spawn`` (Dask's default, and the only start method on macOS
    and Windows) import granmech afresh and run a task from its pickle alone: same rows
    as the cases run one by one here."""
    sweep = load_sweep(_write(tmp_path, _grid(seeds="[0]")))
    outcome = run_sweep(sweep, DaskBackend(workers=2, start_method="spawn"))
    assert (outcome.computed, outcome.failed) == (2, 0)
    _assert_rows_are_the_serial_ones(tmp_path / "sweep.toml")


# ---------------------------------------------------------------- resume


def test_resume_runs_only_the_cases_without_a_result(tmp_path):
    first = load_sweep(_write(tmp_path, _grid(seeds="[0]")))
    backend = CountingBackend()
    outcome = run_sweep(first, backend)
    assert (backend.tasks, outcome.computed, outcome.failed) == (2, 2, 0)
    cases = tmp_path / "out" / "cases"
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in cases.iterdir()}
    assert len(before) == 2

    grown = load_sweep(_write(tmp_path, _grid(seeds="[0, 1]")))
    with pytest.raises(GranmechError, match="holds a sweep already .2 case files.: add --resume"):
        run_sweep(grown, CountingBackend())
    backend = CountingBackend()
    outcome = run_sweep(grown, backend, resume=True)
    assert (backend.tasks, outcome.computed, outcome.skipped, outcome.total) == (2, 2, 2, 4)
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in cases.iterdir() if p.name in before} == before
    assert len(_rows(tmp_path / "out" / "results.csv")) == 4

    backend = CountingBackend()
    assert run_sweep(grown, backend, resume=True).computed == 0 and backend.tasks == 0

    changed = load_sweep(_write(tmp_path, _grid(seeds="[0, 1]").replace("n = 36", "n = 40")))
    with pytest.raises(GranmechError, match=r"--resume: the sweep file changed the configuration of a finished "
                                            r"case \(pressure = 17250.0, seed = 0\) in packing.generate.n;"):
        run_sweep(changed, CountingBackend(), resume=True)


def test_an_interrupted_sweep_resumes_where_it_stopped(tmp_path):
    sweep = load_sweep(_write(tmp_path, _grid()))
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep, CountingBackend(stop_after=3, lose={1}))
    cases = tmp_path / "out" / "cases"
    records = [json.loads(p.read_text()) for p in cases.iterdir()]
    assert sorted(r["status"] for r in records) == ["lost", "ok", "ok"]
    assert len(_rows(tmp_path / "out" / "results.csv")) == 3  # (the tables are rebuilt on the way out)
    backend = CountingBackend()
    outcome = run_sweep(sweep, backend, resume=True)
    assert (backend.tasks, outcome.computed, outcome.skipped, outcome.failed) == (2, 2, 2, 0)  # lost: run again
    assert [r["status"] for r in _rows(tmp_path / "out" / "results.csv")] == ["ok"] * 4


# ---------------------------------------------------------------- statistics


def test_ci95_of_a_known_sample_is_the_hand_value():
    mean, std, low, high = mean_ci95([1, 2, 3, 4, 5])
    # s = sqrt(2.5) = 1.58114, t(0.975, 4) = 2.77645: half-width 2.77645 * 1.58114 / sqrt(5) = 1.96324
    assert mean == 3.0
    assert std == pytest.approx(1.5811388, abs=1e-7)
    assert (high - low) / 2 == pytest.approx(1.96324, abs=1e-5)
    assert low == pytest.approx(3 - 1.96324, abs=1e-5)
    from scipy.stats import t

    for n in (2, 3, 10, 31):  # the quantile is scipy.stats.t.ppf's
        sample = [float(k * k) for k in range(n)]
        mean, std, low, high = mean_ci95(sample)
        assert high - mean == pytest.approx(t.ppf(0.975, n - 1) * std / math.sqrt(n), rel=1e-14)
    one = mean_ci95([7.0])
    assert one[0] == 7.0 and all(math.isnan(v) for v in one[1:])


def test_summary_groups_over_seeds_and_leaves_failures_out():
    rows = [{"p": 1.0, "seed": s, "status": "ok", "x": v} for s, v in enumerate([1, 2, 3, 4, 5])]
    rows += [{"p": 1.0, "seed": 9, "status": "error", "x": None}, {"p": 2.0, "seed": 0, "status": "ok", "x": 10.0}]
    summary = summarize(rows, ["p"])
    assert [(s["p"], s["count"], s["failed"]) for s in summary] == [(1.0, 5, 1), (2.0, 1, 0)]
    assert summary[0]["x:mean"] == 3.0 and summary[0]["x:ci95_high"] == pytest.approx(4.96324, abs=1e-5)
    assert summary[1]["x:mean"] == 10.0 and math.isnan(summary[1]["x:std"])


def test_power_law_fit_recovers_an_exponent_and_its_interval():
    x = [1e4, 1e5, 1e6, 1e7]
    exact = fit_power_law(x, [2.0 * v ** 0.5 for v in x])
    assert exact["exponent"] == pytest.approx(0.5, abs=1e-12) and exact["prefactor"] == pytest.approx(2.0)
    # log10 y = 1, 2.2, 2.8, 4.6 against log10 x = 4..7: Sxx = 5, Sxy = 5.7, slope 1.14; residuals
    # 0.06, 0.12, -0.42, 0.24: SE = sqrt(0.252 / 2 / 5) = 0.158745; t(0.975, 2) = 4.302653
    noisy = fit_power_law(x, [10.0, 10 ** 2.2, 10 ** 2.8, 10 ** 4.6])
    assert noisy["exponent"] == pytest.approx(1.14, abs=1e-12)
    assert noisy["ci95_high"] - noisy["exponent"] == pytest.approx(4.302653 * 0.158745, rel=1e-5)
    assert noisy["exponent"] - noisy["ci95_low"] == pytest.approx(4.302653 * 0.158745, rel=1e-5)


# ---------------------------------------------------------------- failures


def test_a_failing_case_is_recorded_and_not_fatal(tmp_path, capsys, monkeypatch):
    text = _grid(pressures="[17.25e3]", seeds="[0]").replace("pressure = [17.25e3]", "pressure = [17.25e3]\n"
                                                             "n = [36, 3]").replace("n = 36\n", "")
    path = _write(tmp_path, text)
    monkeypatch.setattr(backends, "DaskBackend", lambda *args: SerialBackend())
    rc, out, err = cli_result(capsys, "sweep", path, "--quiet")
    assert rc == 1
    assert err.count("\n") == 1 and err.startswith("granmech: error: 1 of 2 cases failed (first: 3 particles are "
                                                   "too few for a periodic cell")
    rows = _rows(tmp_path / "out" / "results.csv")
    assert [(r["n"], r["status"]) for r in rows] == [("36", "ok"), ("3", "error")]
    assert "too few for a periodic cell" in rows[1]["error"] and rows[1]["simulation:G"] == ""
    summary = _rows(tmp_path / "out" / "summary.csv")
    assert [(s["n"], s["count"], s["failed"]) for s in summary] == [("36", "1", "0"), ("3", "0", "1")]
    # a deterministic failure is a result: a resume does not run it again
    rc, out, _ = cli_result(capsys, "sweep", path, "--quiet", "--resume")
    assert rc == 1 and "0 computed, 2 finished before, 1 failed" in out


BAD = [
    ("[base]\nnn = 36\n[output]\nfolder = 'o'\n", "sweep: base.nn: unknown key in [base]; did you mean n?"),
    (_grid(pressures="[]"), "sweep: grid.pressure: is an empty list"),
    (_grid().replace("seeds = [0, 1]", "temperature = [1, 2]"), "sweep: grid.temperature: not a key of [base]'s"),
    (_grid().replace("pressure = [17.25e3, 1e5]", "pressure = 1e5"), "sweep: grid.pressure: must be a list"),
    (_grid().replace("n = 36", "n = 36\npressure = 1e4"), "sweep: base.pressure: is swept in [grid] too"),
    (_grid().replace("n = 36", "n = 1"), "sweep: base.n: must be an integer in [2, inf) (particles), got 1"),
    (_grid().replace("seeds = [0, 1]", "seeds = [0, 0]"), "sweep: grid.seeds: gives 0 twice"),
    (_grid().replace("seeds = [0, 1]", "seeds = [-1]"), "sweep: grid.seeds: must be an integer in [0, "),
    (_grid().split("[output]")[0], "sweep: output: missing"),
    (_grid().replace("[grid]", "[grids]"), "sweep: grids: unknown section; did you mean grid?"),
    (_grid().replace("n = 36", 'n = 36\nmethods = ["simulaton"]'),
     "sweep: base.methods: must be a list of distinct names"),
    (_grid(extra_output='plot = ["simulation:Q"]\n'), 'sweep: output.plot: "simulation:Q" is not a column'),
    (_grid(extra_output='plot = ["simulation:G"]\nx = "n"\n'), "sweep: output.x: must be a swept grid key"),
    (_grid() + "x = [", "is not valid TOML"),
    (_grid().replace("n = 36", 'n = 36\npacking = "p.npz"').replace("seeds = [0, 1]\n", ""),
     "sweep: base.dim: a packing file is read, not generated"),
    (_grid(pressures="[1e5, 1e12]"), ("sweep: grid.pressure = 1000000000000.0: a pressure of 1e+12 Pa would "
                                      "overlap the particles")),
    (_grid().replace("n = 36", "n = 36\nkn = 1e6"), "sweep: base.kn: not a parameter of the hertz-mindlin law"),
    (_grid().replace("n = 36", "n = 36\nrolling = 1.0\nmethods = [\"uniform-strain\"]"),
     "sweep: base.rolling: acts in the particle, pair, simulation methods only"),
    (_grid() + "[base.run.law]\nname = 'bonded'\n", "sweep: base.run.law: is the case's law"),
    (_grid().replace("seeds = [0, 1]", "run.loading.increment = [1e3]"),
     "sweep: grid.run.loading.increment: sweeps a loading path's key, but [base.run] gives no loading path"),
    (_grid().replace("n = 36", "n = 36\nrun = 3"), "sweep: base.run: must be a table"),
    (_grid().replace("[grid]", "[base.run.loading]\nincrement = 1e3\n[grid]\nrun.loading.increment = [1e3]"),
     "sweep: base.run.loading.increment: is swept in [grid] too"),
    (_grid().replace("[grid]", "[base.run.loading]\nincrement = 1e6\n[grid]"),
     "sweep: base.run (at pressure = 17250.0): loading.increment: must be a number in (0, 17250]"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m.removeprefix("sweep: ")[:30] for _, m in BAD])
def test_bad_sweep_files_end_in_one_line(tmp_path, capsys, text, message):
    rc, out, err = cli_result(capsys, "sweep", _write(tmp_path, text), "--quiet")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("granmech: error: ") and "Traceback" not in err
    assert message in err, err
    assert not (tmp_path / "out").exists()  # nothing written


def test_bad_command_lines_end_in_one_line(tmp_path, capsys):
    path = _write(tmp_path, _grid())
    for argv, message in ((["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers sizes the local"),
                          (["--workers", "0"], "must be a whole number of at least 1"),
                          ([str(tmp_path / "none.toml")], "no such file")):
        rc, _, err = cli_result(capsys, "sweep", *([] if argv[0].endswith(".toml") else [path]), *argv)
        assert rc == 2 and err.count("\n") == 1 and message in err, err


def test_a_packing_file_case_equals_the_generated_one(tmp_path, capsys):
    rc, _, err = cli_result(capsys, "pack", "--dim", "2", "--n", "36", "--diameter", "12.7e-3", "--size-ratio",
                            "0.714285714", "--small-fraction", "0.5", "--pressure", "17250", "--shear-modulus",
                            "2.1e9", "--poisson-ratio", "0.1", "--friction-angle", "15", "--seed", "0", "--quiet",
                            "-o", tmp_path / "p.npz")
    assert rc == 0, err
    from_file = load_sweep(_write(tmp_path, '[base]\npacking = "p.npz"\n[output]\nfolder = "out"\n')).cases
    assert len(from_file) == 1 and from_file[0].coordinates == {}
    assert from_file[0].config["law"]["parameters"]["shear_modulus"] == 2.1e9  # (the file's metadata)
    generated = load_sweep(_write(tmp_path, _grid(pressures="[17.25e3]", seeds="[0]"), "g.toml")).cases[0]
    a, b = run_case(from_file[0].task), run_case(generated.task)
    assert a["status"] == b["status"] == "ok"
    assert a["values"].keys() == b["values"].keys()
    for column, value in b["values"].items():
        assert a["values"][column] == pytest.approx(value, rel=1e-9), column


def test_the_example_of_the_docs_is_a_valid_sweep(tmp_path):
    text = (ROOT / "docs" / "sweep.md").read_text(encoding="utf-8")
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    sweep = load_sweep(_write(tmp_path, block))
    assert len(sweep.cases) == 3 * 5 * 2 and sweep.grid_keys == ("pressure", "run.loading.increment")
    assert {c.config["run"]["loading"]["increment"] for c in sweep.cases} == {1e-4, 2e-4}
    example = load_sweep(ROOT / "examples" / "sweep_pressure.toml")
    assert len(example.cases) == 30 and example.x == "pressure" and example.fit


# ---------------------------------------------------------------- a loading path per case


def test_a_case_runs_its_loading_path_as_granmech_run_does(tmp_path):
    text = _grid(pressures="[17.25e3]", seeds="[0]").replace("[grid]", (
        '[base.run.loading]\ncontrol = "stress"\nincrement = 4000.0\nmax_increments = 3\n'
        '[base.run.solver]\nmethods = ["uniform-strain"]\n[grid]'))
    sweep = load_sweep(_write(tmp_path, text))
    assert sweep.cases[0].config["run"]["loading"]["confinement"] == 17250.0  # (the generation's pressure)
    result = run_case(sweep.cases[0].task)
    assert result["status"] == "ok", result["error"]
    values = result["values"]
    assert values["run:uniform-strain:increments"] == 3
    assert values["run:uniform-strain:status"] == "stopped: 3 increments"
    # three stress increments of 4 kPa on 17.25 kPa: stress ratio (17.25 + 12) / 17.25
    assert values["run:uniform-strain:peak_stress_ratio"] == pytest.approx(29.25 / 17.25, rel=1e-6)
    assert values["run:uniform-strain:peak_axial_strain"] > 0


# ---------------------------------------------------------------- start-up and docs


def test_dask_is_imported_by_the_sweep_only():
    code = ("import sys, granmech.cli, granmech.ensembles.sweep; granmech.cli.build_parser(); "
            "assert not [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')]")
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})


def test_docs_list_every_key_of_the_schema():
    assert describe_sweep_schema() in (ROOT / "docs" / "sweep.md").read_text(encoding="utf-8")


def test_the_sweep_offers_every_hypothesis_with_the_same_numbers():
    """The sweep's method table is the hypotheses' registry: the same names, and each
    call gives the moduli of :func:`granmech.hypotheses.registry.estimate_moduli`."""
    from granmech.generation.compaction import generate_packing, make_radii
    from granmech.laws import make_law
    from granmech.hypotheses.registry import METHODS, estimate_moduli
    from granmech.ensembles.sweep_file import MODULI_METHODS
    import numpy as np

    assert set(MODULI_METHODS) == set(METHODS)
    law = make_law("bonded", kn=1.75e6, ks=8.8e5)
    res = generate_packing(30, 2, make_radii(30, 2, 12.7e-3, 1 / 1.4, 0.5), law, 17.25e3, seed=0)
    options = {"rolling": 0.0, "torsional": 0.0, "geometric": False}
    for name, fn in MODULI_METHODS.items():
        got = fn(res.packing, res.contacts, res.state, law, options).voigt
        want = estimate_moduli(res.packing, res.contacts, res.state, law, name).voigt
        np.testing.assert_array_equal(got, want)


def test_an_interrupted_sweep_says_how_to_resume(tmp_path, capsys, monkeypatch):
    """Ctrl-C during ``granmech sweep``: exit 130 and one line naming the resume command."""
    path = _write(tmp_path, _grid())

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_module, "run_sweep", interrupted)
    rc, _, err = cli_result(capsys, "sweep", path, "--quiet")
    assert rc == 130
    assert err.strip() == ('granmech: interrupted; the finished cases are saved: resume with '
                           f'"granmech sweep {path} --quiet --resume"')  # (the same command, --resume)
