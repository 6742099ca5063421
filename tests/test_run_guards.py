"""Around a run: one writer per folder, a history cut or edited by hand, stray files.

Before these guards (measured on the landed code): a run and a ``--resume`` of it two
seconds later both exited 0 and wrote one increment twice; a history cut short was
"repaired" by a resume that left increments 116-299 missing, and ``analyze`` exited 0
on it; a row edited to ``nan`` was silently dropped (stage 4 disappeared).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from granmech.errors import GranmechError
from granmech.runtime.locking import folder_lock
from granmech.runs.config import config_from_dict
from granmech.runs.folder import increment_files
from granmech.runs.runner import run
from test_runs import _arrays, _cli, _raw, _rows, _short, _toml, packing_file, reference  # noqa: F401


def _holding(folder: Path) -> subprocess.Popen:
    """A second process that holds the lock on ``folder`` until it is killed."""
    code = ("import sys, time; from granmech.runtime.locking import folder_lock\n"
            "with folder_lock(sys.argv[1]):\n    print('locked', flush=True); time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


# ---------------------------------------------------------------- one writer
def test_a_folder_another_process_writes_is_refused_naming_it_and_a_kill_releases_it(tmp_path, packing_file):
    config = config_from_dict(_short(packing_file, "run", max_increments=3), str(tmp_path))
    holder = _holding(tmp_path / "run")
    try:
        for call in (lambda: run(config), lambda: run(config, resume=True), lambda: run(config, overwrite=True)):
            with pytest.raises(GranmechError, match=rf"in use by another granmech process \(pid {holder.pid}"):
                call()
        assert os.listdir(tmp_path / "run") == []  # nothing written
        from granmech.study.run_analysis import analyze_run

        with pytest.raises(GranmechError, match="in use by another granmech process"):
            analyze_run(str(tmp_path / "run"))
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    run(config)  # (the kernel released the killed process's lock)
    assert [int(r["increment"]) for r in _rows(tmp_path / "run", "simulation")] == [1, 2, 3]


def test_the_lock_is_reentrant_within_a_process_and_a_refused_run_leaves_no_folder(tmp_path, packing_file,
                                                                                   monkeypatch):
    with folder_lock(str(tmp_path / "x")):
        with folder_lock(str(tmp_path / "x")):
            pass
        proc = subprocess.run([sys.executable, "-c", "import sys; from granmech.runtime.locking import folder_lock\n"
                               "with folder_lock(sys.argv[1]): pass", str(tmp_path / "x")],
                              capture_output=True, text=True)
        assert proc.returncode == 1 and "in use by another granmech process" in proc.stderr
    # (released by the outermost block: another process may take it now)
    proc = subprocess.run([sys.executable, "-c", "import sys; from granmech.runtime.locking import folder_lock\n"
                           "with folder_lock(sys.argv[1]): print('ok')", str(tmp_path / "x")],
                          capture_output=True, text=True)
    assert proc.stdout.strip() == "ok"
    import granmech.runs.runner as runs

    def refuse(*args, **kwargs):
        raise GranmechError("refused inside the locked run")

    monkeypatch.setattr(runs, "write_json_atomic", refuse)  # (the first write of a new run)
    with pytest.raises(GranmechError, match="refused inside"):
        run(config_from_dict(_short(packing_file, "fresh", max_increments=3), str(tmp_path)))
    assert not (tmp_path / "fresh").exists()  # (the folder the lock made is gone again)


def test_a_resume_started_while_the_run_works_is_refused_and_the_run_ends_intact(tmp_path, packing_file):
    """The issue's case: ``granmech run`` and, while it works, ``--resume`` and
    ``--overwrite`` of the same folder: both refused (exit 2, one line naming the
    first) while the first goes on; interrupted, it leaves one row per increment, and
    its resume ends the run."""
    config = tmp_path / "r.toml"
    # (strain steps of 1e-7: the run cannot end, not even at a peak, while the test works)
    config.write_text(_toml(_raw(packing_file, "r", control="strain", increment=1e-7, max_axial_strain=0.5,
                                 max_stress_ratio=50.0, max_increments=10**7)))
    first = _cli(config)
    hist = tmp_path / "r" / "simulation" / "history.csv"
    deadline = time.time() + 600  # (a loaded machine: the interpreter, numba's cache)
    while (not hist.exists() or hist.read_text().count("\n") < 3) and time.time() < deadline:
        time.sleep(0.02)
    assert first.poll() is None, first.stderr.read().decode()
    for extra in ("--resume", "--overwrite"):
        second = subprocess.run([sys.executable, "-m", "granmech.cli", "run", str(config), "--quiet", extra],
                                cwd=tmp_path, capture_output=True, text=True)
        assert second.returncode == 2, second.stderr
        assert second.stderr.count("\n") == 1 and f"pid {first.pid}" in second.stderr, second.stderr
    assert first.poll() is None  # (refused by the lock, not by a finished run)
    first.send_signal(signal.SIGINT)
    assert first.wait(timeout=120) == 130
    for method in ("simulation", "uniform-strain"):
        if (tmp_path / "r" / method / "history.csv").exists():
            rows = [int(r["increment"]) for r in _rows(tmp_path / "r", method)]
            assert rows == list(range(1, len(rows) + 1))


# ---------------------------------------------------------------- histories
def _history_lines(mdir: Path) -> list[str]:
    return (mdir / "history.csv").read_text().splitlines(keepends=True)


@pytest.mark.parametrize("damage", ["cut", "nan", "inf", "duplicate", "edited"])
def test_a_resume_rebuilds_every_missing_or_damaged_row_bit_for_bit(tmp_path, reference, damage):
    """The reference run (10 increments, files 0, 1, 4, 8, 10) with its history cut
    after increment 2, a row set to nan or inf, a row repeated, or a number edited in
    a row whose increment has a file: ``analyze`` refuses it in one line, and a resume
    gives back the uninterrupted history byte for byte (rows without a file computed
    again from the checkpoint before them)."""
    from granmech import cli

    copy = tmp_path / "copy"
    shutil.copytree(reference.parent, copy)
    mdir = copy / "simulation"
    lines = _history_lines(mdir)
    original = "".join(lines)
    if damage == "cut":
        lines = lines[:3]
    elif damage in ("nan", "inf"):
        cells = lines[6].split(",")
        cells[2] = damage  # stress_xx of increment 6 (no file: recomputed)
        lines[6] = ",".join(cells)
    elif damage == "duplicate":
        lines.insert(5, lines[4])
    else:
        cells = lines[4].split(",")
        cells[2] = repr(float(cells[2]) * 1.001)  # increment 4, which has a file
        lines[4] = ",".join(cells)
    (mdir / "history.csv").write_text("".join(lines))
    if damage != "edited":  # (finite and in order: only a resume can check it against its file)
        assert cli.main(["analyze", str(copy)]) == 2
    raw = json.loads((copy / "config.json").read_text())
    config = config_from_dict({**raw, "output": {**raw["output"], "folder": str(copy)}}, str(tmp_path))
    run(config, resume=True)
    assert (mdir / "history.csv").read_text() == original
    assert increment_files(str(mdir)) == [0, 1, 4, 8, 10]


@pytest.mark.parametrize("damage, match", [
    ("cut", r"lacks increments 3-9 \(line 4 is increment 10\)"),
    ("nan", r"non-finite stress_xx \(nan\) at line 7, increment 6"),
    ("inf", r"non-finite stress_xx \(inf\) at line 7, increment 6"),
])
def test_analyze_refuses_a_history_with_a_gap_or_a_non_finite_number(tmp_path, reference, damage, match):
    copy = tmp_path / "copy"
    shutil.copytree(reference.parent, copy)
    mdir = copy / "simulation"
    lines = _history_lines(mdir)
    if damage == "cut":
        lines = lines[:3] + lines[-1:]  # increments 1, 2 and 10
    else:
        cells = lines[6].split(",")
        cells[2] = damage
        lines[6] = ",".join(cells)
    (mdir / "history.csv").write_text("".join(lines))
    from granmech.study.run_analysis import analyze_run

    with pytest.raises(GranmechError, match=match):
        analyze_run(str(copy))


def test_a_kill_and_resume_leave_only_the_files_the_run_keeps(tmp_path, reference):
    """A killed session's last file, and one the kill left between writing the next
    file and removing it, are removed by the resume: the files are those of an
    uninterrupted run (0, 1, the checkpoints, the last)."""
    copy = tmp_path / "copy"
    shutil.copytree(reference.parent, copy)
    mdir = copy / "simulation"
    from granmech.runs.replay import materialize

    for index in (6, 7):  # as if the session was killed at 7, after writing 7 and before removing 6
        materialize(str(mdir), index)
    for index in (8, 10):
        os.remove(mdir / "increments" / f"{index:05d}.npz")
    lines = _history_lines(mdir)[:8]  # rows 1-7
    (mdir / "history.csv").write_text("".join(lines))
    (mdir / "status.json").unlink()
    raw = json.loads((copy / "config.json").read_text())
    config = config_from_dict({**raw, "output": {**raw["output"], "folder": str(copy)}}, str(tmp_path))
    run(config, resume=True)
    assert increment_files(str(mdir)) == [0, 1, 4, 8, 10]
    assert (mdir / "history.csv").read_bytes() == (reference / "history.csv").read_bytes()
    a, b = _arrays(mdir / "increments" / "00010.npz"), _arrays(reference / "increments" / "00010.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_a_sweep_folder_another_process_works_in_is_refused_and_nothing_written(tmp_path):
    from test_sweep import _grid, _write

    from granmech.ensembles.sweep_file import load_sweep
    from granmech.ensembles.sweep import run_sweep

    sweep = load_sweep(str(_write(tmp_path, _grid(pressures="[17.25e3]", seeds="[0]"))))
    holder = _holding(Path(sweep.folder))
    try:
        for resume in (False, True):
            with pytest.raises(GranmechError, match=rf"in use by another granmech process \(pid {holder.pid}"):
                run_sweep(sweep, resume=resume)
        assert os.listdir(sweep.folder) == []
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
