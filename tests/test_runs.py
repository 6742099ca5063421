"""Run folders that cannot be corrupted (issue 11, part 3).

Kills at random moments, resume, refusals of changed configurations and of runs over
runs, stop criteria landed on exactly, guards that stop an untrustworthy run, and the
disk a run keeps.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from conftest import generate, hm_law
from granmech.errors import GranmechError, RunError
from granmech.io import write_packing
from granmech.runs.config import config_from_dict
from granmech.runs.folder import increment_files, load_state
from granmech.runs.runner import run

HM = {"name": "hertz-mindlin", "shear_modulus": 2.1e9, "poisson_ratio": 0.1, "friction_angle": 15.0}


def _toml(config: dict) -> str:
    lines = []
    for section, table in config.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {json.dumps(value)}")
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def packing_file(tmp_path_factory) -> Path:
    """80 Hertz-Mindlin disks at 17.25 kPa (the conftest packing), as a file."""
    folder = tmp_path_factory.mktemp("packing")
    res = generate(2, 80, hm_law(2), seed=1)
    path = folder / "p.npz"
    write_packing(str(path), res.packing, res.contacts, res.state)
    return path


def _raw(packing_file: Path, folder: str, **loading) -> dict:
    return {"packing": {"file": str(packing_file)}, "law": dict(HM),
            "loading": {"confinement": 17250.0, "increment": 250.0, "max_stress_ratio": 1.9,
                        "max_increments": 200, **loading},
            "solver": {"methods": ["simulation", "uniform-strain"]},
            "output": {"folder": folder, "vtk": True, "checkpoint_every": 4}}


def _rows(folder: Path, method: str) -> list[dict]:
    with open(folder / method / "history.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _arrays(path: Path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


# ---------------------------------------------------------------- kills
def _cli(config: Path, *extra: str) -> subprocess.Popen:
    from conftest import interruptible

    return interruptible([sys.executable, "-m", "granmech.cli", "run", str(config), "--quiet", *extra],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=config.parent)


def _vtk_frames(mdir: Path) -> dict[str, list[int]]:
    out = {}
    for kind in ("particles", "contacts"):
        series = ET.parse(mdir / "vtk" / f"{kind}.pvd").getroot()
        files = [d.attrib["file"] for d in series.iter("DataSet")]
        assert all((mdir / "vtk" / f).exists() for f in files), "the series points at a missing frame"
        on_disk = sorted(f for f in os.listdir(mdir / "vtk") if f.startswith(kind + "_"))
        assert files == on_disk
        out[kind] = [int(f[len(kind) + 1:-4]) for f in files]
    return out


def _written(folder: Path) -> int:
    """Increments written so far, over both methods (history rows)."""
    total = 0
    for method in ("simulation", "uniform-strain"):
        hist = folder / method / "history.csv"
        if hist.exists():
            total += max(hist.read_bytes().count(b"\n") - 1, 0)
    return total


@pytest.mark.slow
def test_sigkill_at_random_moments_then_resume_is_bit_identical(tmp_path, packing_file):
    """SIGKILLs at random moments of a run of both methods (VTK on) -- two while it
    starts, twelve at random increments each a random 0-40 ms into the next one --
    each followed by --resume: the history, the final state, the status and every VTK
    frame are the uninterrupted run's, byte for byte; the series lists every increment."""
    for name in ("full", "killed"):
        (tmp_path / f"{name}.toml").write_text(_toml(_raw(packing_file, name)))
    done = _cli(tmp_path / "full.toml")
    assert done.wait(timeout=300) == 0, done.stderr.read().decode()
    n_total = _written(tmp_path / "full")
    rng = np.random.default_rng(11)
    moments = [("start", float(rng.uniform(0.05, 0.8))) for _ in range(2)]
    moments += [("increment", int(k)) for k in np.sort(rng.choice(np.arange(2, n_total - 1), 12, replace=False))]
    kills = 0
    for cycle, (kind, when) in enumerate(moments):
        proc = _cli(tmp_path / "killed.toml", *(("--resume",) if cycle else ()))
        if kind == "start":
            time.sleep(when)
        else:
            while _written(tmp_path / "killed") < when and proc.poll() is None:
                time.sleep(0.002)
            time.sleep(float(rng.uniform(0.0, 0.04)))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
    assert kills >= 12, kills
    assert _written(tmp_path / "killed") < n_total  # the last kill left it unfinished
    last = _cli(tmp_path / "killed.toml", "--resume")
    assert last.wait(timeout=300) == 0, last.stderr.read().decode()
    # one more resume of the finished run changes nothing
    again = _cli(tmp_path / "killed.toml", "--resume")
    assert again.wait(timeout=300) == 0
    for method in ("simulation", "uniform-strain"):
        full, killed = tmp_path / "full" / method, tmp_path / "killed" / method
        assert (full / "history.csv").read_bytes() == (killed / "history.csv").read_bytes()
        assert json.loads((full / "status.json").read_text()) == json.loads((killed / "status.json").read_text())
        last = increment_files(str(full))[-1]
        assert increment_files(str(killed))[-1] == last
        a, b = _arrays(full / "increments" / f"{last:05d}.npz"), _arrays(killed / "increments" / f"{last:05d}.npz")
        assert sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a)
        frames = _vtk_frames(killed)
        rows = [int(r["increment"]) for r in _rows(tmp_path / "killed", method)]
        assert frames["particles"] == frames["contacts"] == rows == list(range(1, last + 1))
        for name in os.listdir(full / "vtk"):
            assert (full / "vtk" / name).read_bytes() == (killed / "vtk" / name).read_bytes(), name


# ---------------------------------------------------------------- repairs
def _short(packing_file: Path, folder: str, **loading) -> dict:
    raw = _raw(packing_file, folder, **loading)
    raw["solver"]["methods"] = ["simulation"]
    return raw


@pytest.fixture(scope="module")
def reference(tmp_path_factory, packing_file):
    """An uninterrupted 10-increment simulation run (VTK on, a checkpoint every 4)."""
    base = tmp_path_factory.mktemp("reference")
    run(config_from_dict(_short(packing_file, "ref", max_increments=10), str(base)))
    return base / "ref" / "simulation"


def _write_pvd_without(vdir: Path, index: int) -> None:
    from granmech.io import vtk

    for kind in ("particles", "contacts"):
        frames = sorted(int(f[len(kind) + 1:-4]) for f in os.listdir(vdir) if f.startswith(kind + "_"))
        vtk.write_series(str(vdir / f"{kind}.pvd"), [(f"{kind}_{k:05d}.vtp", k) for k in frames if k != index])


@pytest.mark.parametrize("moment", ["frame-before-state", "state-before-row", "torn-row", "row-before-series"])
def test_resume_repairs_an_interruption_at_every_point_of_an_increment(tmp_path, packing_file, reference, moment):
    """A run stopped at increment 6 as a kill at each point of writing increment 6 or 7
    would leave it (a VTK frame of 7 without its state; the state of 6 without its
    history row; a torn row; the series not yet listing 6), then resumed to 10: the
    history, the VTK files and the final state are the uninterrupted run's."""
    raw = _short(packing_file, "run", max_increments=6)
    run(config_from_dict(raw, str(tmp_path)))
    mdir = tmp_path / "run" / "simulation"
    (mdir / "status.json").unlink()  # killed before the end
    hist = mdir / "history.csv"
    lines = hist.read_bytes().splitlines(keepends=True)
    if moment == "frame-before-state":
        for kind in ("particles", "contacts"):
            (mdir / "vtk" / f"{kind}_00007.vtp").write_text("<half a frame")
    elif moment == "state-before-row":
        hist.write_bytes(b"".join(lines[:-1]))
        _write_pvd_without(mdir / "vtk", 6)
    elif moment == "torn-row":
        hist.write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
        _write_pvd_without(mdir / "vtk", 6)
    else:
        _write_pvd_without(mdir / "vtk", 6)
    run(config_from_dict(_short(packing_file, "run", max_increments=10), str(tmp_path)), resume=True)
    assert hist.read_bytes() == (reference / "history.csv").read_bytes()
    assert sorted(os.listdir(mdir / "vtk")) == sorted(os.listdir(reference / "vtk"))
    for name in os.listdir(reference / "vtk"):
        assert (mdir / "vtk" / name).read_bytes() == (reference / "vtk" / name).read_bytes(), name
    a, b = _arrays(mdir / "increments" / "00010.npz"), _arrays(reference / "increments" / "00010.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_a_finished_path_resumed_after_a_kill_before_its_status_adds_no_increment(tmp_path, packing_file):
    """Killed between its last increment and status.json, a path that reached its stop
    criterion resumes to the same last increment and status, however often."""
    raw = _short(packing_file, "run")
    raw["output"]["vtk"] = False
    statuses = run(config_from_dict(raw, str(tmp_path)))
    mdir = tmp_path / "run" / "simulation"
    last = increment_files(str(mdir))[-1]
    status = json.loads((mdir / "status.json").read_text())
    for _ in range(3):
        (mdir / "status.json").unlink()
        assert run(config_from_dict(raw, str(tmp_path)), resume=True) == statuses
        assert increment_files(str(mdir))[-1] == last
        assert json.loads((mdir / "status.json").read_text()) == status
    assert len(_rows(tmp_path / "run", "simulation")) == last


def test_resume_of_a_history_with_other_columns_is_refused_and_keeps_it(tmp_path, packing_file):
    """A history.csv of other columns (a run of an earlier version, before the contact-state
    columns, or a file edited by hand) is neither appended to nor rewritten by --resume: a
    one-line refusal that says to --overwrite, the file byte for byte as it was."""
    raw = _short(packing_file, "run", max_increments=3)
    raw["output"]["vtk"] = False
    run(config_from_dict(raw, str(tmp_path)))
    hist = tmp_path / "run" / "simulation" / "history.csv"
    with open(hist, newline="") as fh:
        table = list(csv.reader(fh))
    drop = table[0].index("new_fraction")  # as an earlier version wrote it
    hist.write_text("".join(",".join(r[:drop] + r[drop + 1:]) + "\n" for r in table))
    before = hist.read_bytes()
    raw["loading"]["max_increments"] = 5
    with pytest.raises(RunError, match="other columns than this version writes.*--overwrite"):
        run(config_from_dict(raw, str(tmp_path)), resume=True)
    assert hist.read_bytes() == before


# ---------------------------------------------------------------- refusals
def test_a_run_over_a_run_is_refused_unless_overwrite(tmp_path, packing_file):
    raw = _short(packing_file, "run", max_increments=3)
    raw["output"]["vtk"] = False
    run(config_from_dict(raw, str(tmp_path)))
    before = (tmp_path / "run" / "simulation" / "history.csv").read_bytes()
    with pytest.raises(GranmechError, match="holds a run already: add --resume to continue it, or --overwrite"):
        run(config_from_dict(raw, str(tmp_path)))
    assert (tmp_path / "run" / "simulation" / "history.csv").read_bytes() == before
    (tmp_path / "run" / "notes.txt").write_text("mine")
    raw2 = _short(packing_file, "run", max_increments=2)
    raw2["output"]["vtk"] = False
    run(config_from_dict(raw2, str(tmp_path)), overwrite=True)
    assert len(_rows(tmp_path / "run", "simulation")) == 2
    assert (tmp_path / "run" / "notes.txt").read_text() == "mine"  # only the run's own files go
    with pytest.raises(GranmechError, match="give one"):
        run(config_from_dict(raw2, str(tmp_path)), resume=True, overwrite=True)


@pytest.mark.parametrize("change, keys", [
    ({"law": {**HM, "friction_angle": 20.0}}, "law.friction_angle"),
    ({"solver": {"methods": ["simulation", "uniform-strain"]}}, "solver.methods"),
    ({"loading": {"confinement": 17250.0, "increment": 500.0, "max_increments": 4}}, "loading.increment"),
    ({"output": {"folder": "run", "vtk": True, "checkpoint_every": 4}}, "output.vtk"),
])
def test_resume_with_a_changed_configuration_is_refused_naming_the_keys(tmp_path, packing_file, change, keys):
    raw = _short(packing_file, "run", max_increments=3)
    raw["output"]["vtk"] = False
    run(config_from_dict(raw, str(tmp_path)))
    stored = (tmp_path / "run" / "config.json").read_bytes()
    changed = {**raw, **change}
    with pytest.raises(GranmechError, match=f"differs from the run in .* in {keys}; only loading.max_stress_ratio"):
        run(config_from_dict(changed, str(tmp_path)), resume=True)
    assert (tmp_path / "run" / "config.json").read_bytes() == stored  # not overwritten


def test_resume_may_extend_the_stop_criteria_and_records_them(tmp_path, packing_file):
    """max_increments 3 -> 5: the path carries on from 3 to 5, segments.json says from
    which increment each criterion held, and the result is the uninterrupted one."""
    for folder, steps in (("a", [5]), ("b", [3, 5])):
        for k, n in enumerate(steps):
            raw = _short(packing_file, folder, max_increments=n)
            raw["output"]["vtk"] = False
            run(config_from_dict(raw, str(tmp_path)), resume=k > 0)
    assert (tmp_path / "a" / "simulation" / "history.csv").read_bytes() == \
        (tmp_path / "b" / "simulation" / "history.csv").read_bytes()
    segments = json.loads((tmp_path / "b" / "simulation" / "segments.json").read_text())
    assert [(s["start"], s["stop"]["max_increments"]) for s in segments] == [(0, 3), (3, 5)]
    assert json.loads((tmp_path / "b" / "config.json").read_text())["loading"]["max_increments"] == 5


# ---------------------------------------------------------------- stop criteria
@pytest.mark.parametrize("loading, key, limit", [
    ({"control": "stress", "increment": 700.0, "max_stress_ratio": 1.5}, "stress_ratio", 1.5),
    ({"control": "strain", "increment": 4e-5, "max_stress_ratio": 1.5, "max_axial_strain": 1.0}, "stress_ratio", 1.5),
    ({"control": "strain", "increment": 4e-5, "max_axial_strain": 3e-4}, "strain_yy", 3e-4),
    ({"control": "stress", "increment": 700.0, "max_axial_strain": 4e-5}, "strain_yy", 4e-5),
])
def test_stop_criteria_land_exactly_and_both_methods_end_at_the_same_load(tmp_path, packing_file, loading, key,
                                                                          limit):
    """The last increment is sized to end on the criterion (to 1e-6 of it), by both
    methods, which then end at the same value; no increment before it passes it."""
    raw = _raw(packing_file, "run", **loading)
    raw["loading"].pop("max_stress_ratio") if "max_stress_ratio" not in loading else None
    raw["output"]["vtk"] = False
    statuses = run(config_from_dict(raw, str(tmp_path)))
    for method in ("simulation", "uniform-strain"):
        values = np.array([float(r[key]) for r in _rows(tmp_path / "run", method)])
        assert abs(values[-1] - limit) <= 1e-6 * limit, (method, values[-1])
        assert np.all(values[:-1] < limit)
        assert statuses[method].startswith("reached")


PATHS_TO_A_LIMIT = [
    ({"control": "stress", "increment": 1725.0, "max_stress_ratio": 1.5}, "stress_ratio", 1.5),
    ({"control": "strain", "increment": 1e-4, "max_stress_ratio": 1.5, "max_axial_strain": 0.01}, "stress_ratio", 1.5),
    ({"control": "strain", "increment": 1e-4, "max_axial_strain": 3.33e-4}, "axial_strain", 3.33e-4),
    ({"control": "stress", "increment": 1725.0, "max_axial_strain": 4e-5}, "axial_strain", 4e-5),
]


@pytest.mark.parametrize("engine, law", [("relaxation", "hertz-mindlin"), ("relaxation", "bonded"),
                                         ("newton", "bonded")])
def test_both_engines_land_on_either_stop_criterion_within_1e_6(engine, law, gen2d_hm, gen2d_bonded):
    """The README's guarantee: a path to a stress ratio or an axial strain ends within
    1e-6 (relative) of it, under stress or strain control, on either engine, and no
    increment before passes it.  The relaxation engine's increments meet their stress
    targets to 1e-5 of the confinement only (the stress ratio of one ended at 1.49998,
    and within 1e-3 the path counted as landed: the YADE test stopped at 0.0499511 for
    0.05); its landing increments are relaxed to 1e-7 (``for_landing``).  (Newton on
    Hertz-Mindlin disks: the run-level test above.)"""
    from conftest import bonded_law
    from granmech.runs.loading import CompressionPath, run_path
    from granmech.engines.relaxation import RelaxationSolver
    from granmech.engines.newton import IncrementSolver
    from granmech.mechanics.system import start_state

    gen, contact_law = (gen2d_hm, hm_law(2)) if law == "hertz-mindlin" else (gen2d_bonded, bonded_law())
    solver = RelaxationSolver(contact_law) if engine == "relaxation" else IncrementSolver(contact_law, "simulation")
    for loading, key, limit in PATHS_TO_A_LIMIT:
        _, ds, recs = run_path(solver, start_state(gen.packing, gen.contacts, gen.state),
                               CompressionPath(17250.0, **loading))
        values = np.array([r.stress_ratio if key == "stress_ratio" else r.strain[1, 1] for r in recs])
        assert ds.status.startswith(f"reached {key.replace('_', ' ')}"), (loading, ds.status)
        assert abs(values[-1] - limit) <= 1e-6 * limit, (loading, values[-1])
        assert np.all(values[:-1] < limit), loading


# ---------------------------------------------------------------- guards
def test_an_untrustworthy_increment_stops_the_run_with_exit_1(tmp_path, packing_file, capsys, monkeypatch):
    """A non-finite stress from the solver at increment 3 ends the run: the increments
    before it are kept, status.json says why, and the command exits 1 with one line."""
    from dataclasses import replace

    from granmech import cli
    from granmech.engines.newton import IncrementSolver

    step = IncrementSolver.step
    calls = []

    def corrupting(self, ss, control, partial=False):
        nxt, rec = step(self, ss, control, partial)
        calls.append(1)
        if len(calls) == 3 and rec.converged:
            nxt = replace(nxt, stress=np.full_like(nxt.stress, np.nan))
        return nxt, rec

    monkeypatch.setattr(IncrementSolver, "step", corrupting)
    raw = _short(packing_file, "run", max_increments=6)
    raw["output"]["vtk"] = False
    (tmp_path / "c.toml").write_text(_toml(raw))
    assert cli.main(["run", str(tmp_path / "c.toml"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "increment 3: non-finite stress" in err[0] and "Traceback" not in err[0]
    mdir = tmp_path / "run" / "simulation"
    assert increment_files(str(mdir))[-1] == 2
    status = json.loads((mdir / "status.json").read_text())
    assert status["phase"] == "error" and "non-finite stress" in status["status"]


def test_untrusted_names_each_reason(packing_file):
    from dataclasses import replace

    from granmech.contacts import detect_contacts
    from granmech.io import read_packing
    from granmech.laws import HertzMindlin
    from granmech.runs.loading import untrusted
    from granmech.mechanics.system import Increment, start_state

    pf = read_packing(str(packing_file))
    cs = detect_contacts(pf.packing)
    ss = start_state(pf.packing, cs, HertzMindlin(2.1e9, 0.1, 15.0).initial_state(cs, pf.packing.radii))
    rec = Increment(ss.stress, ss.strain, 0.0, 1.0, 0.0, 0.0, 3, 5e-7, True)
    assert untrusted(ss, rec, 1e-6, True) is None
    assert "residual of 2e-06" in untrusted(ss, replace(rec, residual=2e-6), 1e-6, True)
    forces = ss.contact_state.normal_force.copy()
    forces[0] = np.inf
    bad = replace(ss, contact_state=replace(ss.contact_state, normal_force=forces))
    assert untrusted(bad, rec, 1e-6, True) == "non-finite contact forces"
    tension = replace(ss, stress=np.diag([17250.0, -10.0]))
    assert "stress ratio" in untrusted(tension, rec, 1e-6, False)
    sheared = replace(ss, stress=np.array([[17250.0, 20000.0], [20000.0, 17250.0]]))
    assert "tensile principal stress" in untrusted(sheared, rec, 1e-6, True)
    assert untrusted(sheared, rec, 1e-6, False) is None  # bonded contacts may carry tension
    forces = ss.contact_state.normal_force.copy()
    forces[0] = -0.5 * forces.max()
    pulled = replace(ss, contact_state=replace(ss.contact_state, normal_force=forces))
    assert "tensile contact force" in untrusted(pulled, rec, 1e-6, True)


# ---------------------------------------------------------------- disk, analyses
def test_checkpoints_are_kept_and_any_other_increment_is_recomputed_exactly(tmp_path, packing_file, reference):
    """With a checkpoint every 4, the files kept are 0, 1, 4, 8 and the last (10); every
    other increment recomputed from them equals the run that kept every file."""
    from granmech.runs.replay import materialize

    assert increment_files(str(reference)) == [0, 1, 4, 8, 10]
    raw = _short(packing_file, "all", max_increments=10)
    raw["output"].update(vtk=False, checkpoint_every=1)
    run(config_from_dict(raw, str(tmp_path)))
    every = tmp_path / "all" / "simulation"
    assert increment_files(str(every)) == list(range(11))
    copy = tmp_path / "copy"
    shutil.copytree(reference.parent, copy)
    for index in (2, 3, 5, 6, 7, 9):
        path = materialize(str(copy / "simulation"), index)
        a, b = _arrays(Path(path)), _arrays(every / "increments" / f"{index:05d}.npz")
        assert sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a), index


def test_analyze_of_an_unfinished_run_says_so_and_has_no_stage_4(tmp_path, packing_file, reference, capsys):
    from granmech import cli
    from granmech.study.run_analysis import analyze_run, unfinished

    copy = tmp_path / "copy"
    shutil.copytree(reference.parent, copy)
    assert unfinished(str(copy)) == {}
    assert "4" in analyze_run(str(copy))["simulation"]
    (copy / "simulation" / "status.json").unlink()
    stages = analyze_run(str(copy))["simulation"]
    assert "4" not in stages and "1" in stages  # (no dilation in 10 increments: no stage 3, nor 2)
    assert "stopped at increment 10" in unfinished(str(copy))["simulation"]
    assert cli.main(["analyze", str(copy)]) == 0
    out = capsys.readouterr().out
    assert "simulation: unfinished (stopped at increment 10" in out and "stage 4" not in out.split("unfinished")[0]


# ---------------------------------------------------------------- user data, odd folders
def test_overwrite_removes_only_what_the_run_wrote(tmp_path, packing_file):
    raw = _short(packing_file, "run", max_increments=2)
    run(config_from_dict(raw, str(tmp_path)))
    mine = [tmp_path / "run" / "simulation" / "plot.png", tmp_path / "run" / "simulation" / "vtk" / "view.pvsm",
            tmp_path / "run" / "figures" / "sketch.svg", tmp_path / "run" / "notes.txt"]
    for path in mine:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("mine")
    run(config_from_dict(raw, str(tmp_path)), overwrite=True)
    assert all(path.read_text() == "mine" for path in mine)
    assert increment_files(str(tmp_path / "run" / "simulation")) == [0, 1, 2]


def test_a_method_folder_that_is_not_a_run_is_refused(tmp_path, packing_file):
    """A method folder with someone else's history.csv, or a run whose increment files
    were deleted, is never appended to: one line, the files untouched."""
    raw = _short(packing_file, "run", max_increments=2)
    foreign = tmp_path / "run" / "simulation" / "history.csv"
    foreign.parent.mkdir(parents=True)
    foreign.write_text("a,b\n1,2\n")
    with pytest.raises(GranmechError, match="has a history but no increment files"):
        run(config_from_dict(raw, str(tmp_path)), resume=True)
    assert foreign.read_text() == "a,b\n1,2\n"
    foreign.unlink()
    (foreign.parent / "status.json").write_text("{}")
    with pytest.raises(GranmechError, match=r"holds status.json of a run that is gone"):
        run(config_from_dict(raw, str(tmp_path)))
    (foreign.parent / "status.json").unlink()
    (foreign.parent / "thesis.tex").write_text("mine")  # the user's files may stay beside a run
    run(config_from_dict(raw, str(tmp_path)))
    assert (foreign.parent / "thesis.tex").read_text() == "mine"
    shutil.rmtree(tmp_path / "run" / "simulation" / "increments")
    with pytest.raises(GranmechError, match="has a history but no increment files"):
        run(config_from_dict(raw, str(tmp_path)), resume=True)


def test_resume_compares_the_packing_by_content_not_by_its_path(tmp_path, packing_file):
    """The same run folder and packing named by other paths (a configuration in another
    folder, ./ prefixes) resumes; a packing whose content changed is refused."""
    raw = _short(packing_file, "run", max_increments=2)
    raw["output"]["vtk"] = False
    run(config_from_dict(raw, str(tmp_path)))
    (tmp_path / "sub").mkdir()
    shutil.copy(packing_file, tmp_path / "p.npz")
    other = {**raw, "packing": {"file": "../p.npz"}, "output": {**raw["output"], "folder": "./../run"}}
    other["loading"] = {**raw["loading"], "max_increments": 3}
    run(config_from_dict(other, str(tmp_path / "sub")), resume=True)
    assert increment_files(str(tmp_path / "run" / "simulation"))[-1] == 3
    with open(tmp_path / "p.npz", "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(GranmechError, match="the packing is not the one the run .* started from"):
        run(config_from_dict(other, str(tmp_path / "sub")), resume=True)


def test_a_damaged_increment_file_is_one_line_without_numpy_advice(tmp_path, packing_file, capsys):
    from granmech import cli

    raw = _short(packing_file, "run", max_increments=3)
    raw["output"]["vtk"] = False
    (tmp_path / "c.toml").write_text(_toml(raw))
    assert cli.main(["run", str(tmp_path / "c.toml"), "--quiet"]) == 0
    (tmp_path / "run" / "simulation" / "increments" / "00003.npz").write_text("junk")
    (tmp_path / "run" / "simulation" / "status.json").unlink()
    capsys.readouterr()
    assert cli.main(["run", str(tmp_path / "c.toml"), "--quiet", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "00003.npz is damaged" in err and "pickle" not in err
    (tmp_path / "run" / "simulation" / "increments" / "00003.npz").unlink()  # as the message says
    assert cli.main(["run", str(tmp_path / "c.toml"), "--quiet", "--resume"]) == 0
    assert increment_files(str(tmp_path / "run" / "simulation"))[-1] == 3


@pytest.mark.parametrize("law, match", [
    ({"name": "bonded", "kn": 1.75e3, "ks": 8.8e2}, "one increment strained the packing by"),
    ({"name": "bonded", "kn": 5e-324, "ks": 5e-324}, "carries no compressive stress"),
])
def test_a_law_that_does_not_belong_to_the_packing_stops_the_run(tmp_path, packing_file, capsys, law, match):
    """A law 1000x softer than the packing's stress asks for (confinement increments of
    100 % strain), or one whose forces underflow to zero: exit 1, one line."""
    from granmech import cli

    raw = _short(packing_file, "run", max_increments=5)
    raw["law"] = law
    (tmp_path / "c.toml").write_text(_toml(raw))
    assert cli.main(["run", str(tmp_path / "c.toml"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err


def test_run_refuses_a_file_as_folder_and_torsion_of_disks(tmp_path, packing_file):
    raw = _short(packing_file, "run", max_increments=2)
    (tmp_path / "run").write_text("a file")
    with pytest.raises(GranmechError, match="output.folder .*run is a file, not a folder"):
        run(config_from_dict(raw, str(tmp_path)))
    raw = _short(packing_file, "run2", max_increments=2)
    raw["rotational"] = {"torsional": 1e-3}
    with pytest.raises(GranmechError, match="rotational.torsional has no meaning on a 2D packing"):
        run(config_from_dict(raw, str(tmp_path)))


@pytest.mark.parametrize("damage, match", [
    (lambda h: h.write_text(h.read_text() + "garbage\n"), "damaged at line 12"),
    (lambda h: h.write_text(h.read_text()[:-20]), "damaged at line 11"),
    (lambda h: h.write_text(h.read_text().splitlines()[0] + "\n"), "has no increment yet"),
    (lambda h: h.write_text("a,b\n1,2\n"), "not a granmech history"),
])
def test_analyze_of_a_damaged_history_is_one_line(tmp_path, reference, damage, match):
    from granmech.study.run_analysis import analyze_run

    copy = tmp_path / "copy"
    shutil.copytree(reference.parent, copy)
    damage(copy / "simulation" / "history.csv")
    with pytest.raises(GranmechError, match=match):
        analyze_run(str(copy))


def test_analyze_names_methods_that_are_missing(tmp_path, reference):
    from granmech.study.run_analysis import unfinished

    copy = tmp_path / "copy"
    shutil.copytree(reference.parent, copy)
    stored = json.loads((copy / "config.json").read_text())
    stored["solver"]["methods"] = ["simulation", "uniform-strain"]
    (copy / "config.json").write_text(json.dumps(stored))
    assert "not started" in unfinished(str(copy))["uniform-strain"]
    (copy / "config.json").write_text("{{{")
    with pytest.raises(GranmechError, match="config.json is damaged"):
        unfinished(str(copy))


def test_a_strain_limit_that_the_held_stresses_alone_pass_is_landed_on(gen2d_bonded):
    """Bonded disks under stress control: the increment of size 0 after three of
    1725 Pa, which only takes back the drift of the held lateral stress, strains the
    packing axially too.  A max_axial_strain between the third increment's strain and
    that one's is passed even by a zero axial increment: the landing goes below 0 (an
    axial unloading of a few Pa) and ends on the limit to 1e-6, by both methods."""
    from dataclasses import replace

    from granmech.laws import LinearBonded
    from granmech.runs.loading import CompressionPath, _control, run_path
    from granmech.engines.newton import IncrementSolver
    from granmech.mechanics.system import start_state

    pk, cs, st = gen2d_bonded.packing, gen2d_bonded.contacts, gen2d_bonded.state
    law = LinearBonded(1.75e6, 8.8e5)
    for method in ("simulation", "uniform-strain"):
        solver = IncrementSolver(law, method)
        path = CompressionPath(17250.0, increment=1725.0, max_axial_strain=1.0, max_increments=3)
        ss3, ds3, _ = run_path(solver, start_state(pk, cs, st), path)
        zero, _ = solver.step(ss3, _control(path, replace(ds3, step_fraction=0.0), ss3, solver.tolerance))
        drift = zero.strain[1, 1] - ss3.strain[1, 1]
        assert drift > 1e-7 * ss3.strain[1, 1]  # the held stress's correction strains the packing
        limit = ss3.strain[1, 1] + 0.5 * drift
        _, ds, recs = run_path(solver, start_state(pk, cs, st), replace(path, max_axial_strain=limit,
                                                                          max_increments=10))
        assert ds.status.startswith("reached axial strain")
        assert abs(recs[-1].strain[1, 1] - limit) <= 1e-6 * limit, (method, recs[-1].strain[1, 1], limit)
        assert recs[-1].stress[1, 1] < recs[-2].stress[1, 1]  # landed by a small unloading


def test_the_readme_figures_of_a_triaxial_run_come_from_its_folder(reference):
    """examples/summarize_run.py (the README's figures of the YADE test) reads them
    off a run folder: here the 10-increment reference run."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "examples" / "summarize_run.py"
    spec = importlib.util.spec_from_file_location("summarize_run", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.summary(str(reference), 17250.0)
    rows = _rows(reference.parent, "simulation")
    assert out["increments"] == len(rows) == 10
    assert out["axial_strain_at_end"] == float(rows[-1]["strain_yy"])
    assert out["stress_ratio_at_end"] == float(rows[-1]["stress_ratio"])
    assert out["largest_residual"] <= 1e-6
    assert out["largest_drift_of_held_stresses_Pa"] <= 1e-6 * 17250.0 * out["stress_ratio_at_end"]


def test_the_progress_line_gives_the_rate_and_the_time_left():
    """A relaxation run's line: steps per second since the last line, the time elapsed and,
    from the fraction of the path done, the time left (elapsed x (1 - done) / done)."""
    from granmech.runs.loading import pace_text

    assert pace_text("steps", 30_000, 1.5, 0.25, 100.0) == "20,000 steps/s, 1m40s elapsed, ~5m00s left"
    assert pace_text("steps", 10, 1.0, 0.5, 4000.0) == "10 steps/s, 66m40s elapsed, ~66m40s left"
    # Newton counts iterations (no rate); a path done, or not begun, has no time left
    assert pace_text("iterations", 12, 3.0, 0.5, 61.0) == "1m01s elapsed, ~1m01s left"
    assert pace_text("steps", 100, 1.0, 1.0, 59.6) == "100 steps/s, 1m00s elapsed"
    assert pace_text("steps", 0, 0.0, 0.0, 0.0) == "0s elapsed"
