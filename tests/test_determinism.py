"""Results that do not depend on the BLAS thread count (issue 23, item 4).

Measured here (OpenBLAS 0.3.30/0.3.31 of the SciPy and numpy wheels, 2 cores): with two
BLAS threads the banded Cholesky and LU of the Newton tangents (``dpbtrf``,
``dgbtrf``) differ in their last bits from one thread's; on the 80 Hertz-Mindlin disks
of these tests, 8 stress increments (the tests make 5), every row differs (stress_xy
by up to 7e-5 relative, the strains by 1e-14), and on preset A over 15 increments
stress_yy by 4 % and strain_xx by 28 % (friction amplifies round-off).  The library
computes with one BLAS thread whatever ``OPENBLAS_NUM_THREADS`` says
(:mod:`granmech.runtime.threads`), and a run folder records the environment a replay must
match.

The same run is made four times: by the command line (which sets
``OPENBLAS_NUM_THREADS=1`` before numpy loads), from Python in a process with
``OPENBLAS_NUM_THREADS=2``, from Python in this process, and from Python with two
threads and the pin's count (:data:`granmech.runtime.threads.BLAS_THREADS`) at 2 -- the
library without the pin.  Without the pin the first two differ (checked by disabling
it: the first test fails).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import granmech
from conftest import generate, hm_law
from granmech.runtime import threads
from granmech.errors import RunError
from granmech.io import write_packing
from granmech.runs.config import config_from_dict
from granmech.runs.folder import increment_files
from granmech.runs.replay import materialize
from granmech.runs.runner import run

HM = {"name": "hertz-mindlin", "shear_modulus": 2.1e9, "poisson_ratio": 0.1, "friction_angle": 15.0}
#: kept increment files: 0, 1 and the last (5); 2..4 are replayed from 1
CHECKPOINT_EVERY = 100
REPLAYED = 4

#: a run in a fresh process: argv = config (JSON), base folder, the pin's thread count;
#: prints the BLAS threads the process had outside the pin
SCRIPT = """
import json, sys
import granmech.runtime.threads as threads
threads.BLAS_THREADS = int(sys.argv[3])
from granmech.runs.config import config_from_dict
from granmech.runs.runner import run
print(json.dumps({"outside": threads.blas_threads(), "blas": threads.environment()["blas"]}))
run(config_from_dict(json.loads(sys.argv[1]), sys.argv[2]))
"""


def _raw(packing: Path, folder: str) -> dict:
    return {"packing": {"file": str(packing)}, "law": dict(HM),
            "loading": {"confinement": 17250.0, "increment": 1725.0, "max_stress_ratio": 3.0, "max_increments": 5},
            "solver": {"methods": ["simulation"]},
            "output": {"folder": folder, "vtk": False, "checkpoint_every": CHECKPOINT_EVERY}}


def _env(**blas) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    # (this checkout's granmech, the one the tests import, before an installed one)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(granmech.__file__).parents[1]), env.get("PYTHONPATH", "")])
    return {**env, **blas}


def _start(raw: dict, base: Path, pin: int) -> subprocess.Popen:
    """``granmech.runs.runner.run`` in a process with two BLAS threads, the pin at ``pin``."""
    return subprocess.Popen([sys.executable, "-c", SCRIPT, json.dumps(raw), str(base), str(pin)],
                            env=_env(OPENBLAS_NUM_THREADS="2"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _start_cli(raw: dict, base: Path) -> subprocess.Popen:
    """``granmech run`` (no OPENBLAS_NUM_THREADS: the command line sets its own)."""
    config = base / f"{raw['output']['folder']}.toml"
    config.write_text("".join(f"[{section}]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in table.items())
                              for section, table in raw.items()))
    return subprocess.Popen([sys.executable, "-m", "granmech.cli", "run", str(config), "--quiet"], cwd=base,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> str:
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """The same run four times (see the module docstring)."""
    base = tmp_path_factory.mktemp("determinism")
    res = generate(2, 80, hm_law(2), seed=1)
    packing = base / "p.npz"
    write_packing(str(packing), res.packing, res.contacts, res.state)
    cli, pinned = _start_cli(_raw(packing, "cli"), base), _start(_raw(packing, "pinned"), base, 1)
    run(config_from_dict(_raw(packing, "here"), str(base)))
    _finish(cli)
    info = {"pinned": json.loads(_finish(pinned).splitlines()[0])}
    # (alone: two BLAS threads beside busy cores are slow)
    info["unpinned"] = json.loads(_finish(_start(_raw(packing, "unpinned"), base, 2)).splitlines()[0])
    return {"base": base, "packing": packing, **info}


def _history(folder: Path) -> bytes:
    return (folder / "simulation" / "history.csv").read_bytes()


def _two_threads(runs: dict) -> None:
    """Skip where the subprocesses could not run two BLAS threads (one core)."""
    if runs["pinned"]["outside"] < 2:
        pytest.skip("the BLAS runs one thread here: nothing to compare")


def test_the_python_api_with_two_threads_gives_the_history_of_the_command_line(runs):
    """The command line's one thread, OPENBLAS_NUM_THREADS=2 in a fresh process, and
    this process's BLAS (two threads on a 2-core machine, unless another test set
    fewer): the same bytes, and every run records one thread."""
    _two_threads(runs)
    base = runs["base"]
    assert _history(base / "pinned") == _history(base / "cli")
    assert _history(base / "here") == _history(base / "cli")
    for name in ("cli", "pinned", "here"):
        segments = json.loads((base / name / "simulation" / "segments.json").read_text())
        assert [s["environment"]["blas_threads"] for s in segments] == [1]


def test_without_the_pin_two_threads_change_the_run(runs):
    """The run above is one that two BLAS threads change (else the test above would
    prove nothing): the pin at two threads gives another history, and records 2."""
    _two_threads(runs)
    if not all(lib.startswith("openblas") for lib in runs["unpinned"]["blas"]):
        pytest.skip(f"measured with OpenBLAS; this BLAS is {runs['unpinned']['blas']}")
    base = runs["base"]
    assert _history(base / "unpinned") != _history(base / "here")
    segments = json.loads((base / "unpinned" / "simulation" / "segments.json").read_text())
    assert segments[0]["environment"]["blas_threads"] == 2


def test_a_replay_of_a_two_thread_run_names_the_thread_count(runs):
    """Increment 7 of the run made with two threads, replayed here (one thread) from
    increment 1: it differs, and the error says that the run had two threads."""
    _two_threads(runs)
    mdir = runs["base"] / "unpinned" / "simulation"
    assert REPLAYED not in increment_files(str(mdir))
    with pytest.raises(RunError) as err:
        materialize(str(mdir), REPLAYED)
    message = str(err.value)
    assert "2 BLAS threads (now 1)" in message and "\n" not in message
    assert "was changed" not in message and "numpy" not in message


@pytest.fixture
def copy(runs, tmp_path) -> Path:
    """A copy of this process's run folder, to edit."""
    folder = tmp_path / "here"
    shutil.copytree(runs["base"] / "here", folder)
    return folder


def _edit_row(mdir: Path, index: int) -> None:
    """Change the stress_xx of increment ``index`` in the history (as if the folder had
    been edited, or computed elsewhere)."""
    with open(mdir / "history.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    col = rows[0].index("stress_xx")
    row = next(r for r in rows[1:] if r[0] == str(index))
    row[col] = repr(float(row[col]) * (1 + 1e-12))
    with open(mdir / "history.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def _edit_segments(mdir: Path, edit) -> None:
    path = mdir / "segments.json"
    segments = json.loads(path.read_text())
    for s in segments:
        edit(s)
    path.write_text(json.dumps(segments))


def test_a_replay_matches_its_row(copy):
    """The replay of the folder as written is its history row, bit for bit."""
    mdir = copy / "simulation"
    path = materialize(str(mdir), REPLAYED)
    assert os.path.exists(path) and REPLAYED in increment_files(str(mdir))


def test_a_mismatch_names_the_version_the_record_differs_in(copy):
    mdir = copy / "simulation"
    _edit_row(mdir, REPLAYED)
    _edit_segments(mdir, lambda s: s["environment"]["versions"].update(numpy="1.0.0"))
    with pytest.raises(RunError) as err:
        materialize(str(mdir), REPLAYED)
    message = str(err.value)
    numpy = threads.environment()["versions"]["numpy"]
    assert f"numpy 1.0.0 (now {numpy})" in message and "stress_xx" in message
    assert "BLAS threads" not in message and "was changed" not in message and "\n" not in message


def test_a_mismatch_in_the_recorded_environment_says_the_folder_changed(copy):
    mdir = copy / "simulation"
    _edit_row(mdir, REPLAYED)
    with pytest.raises(RunError, match="in the environment the run records .*the run folder was changed") as err:
        materialize(str(mdir), REPLAYED)
    assert "(now " not in str(err.value)


def test_a_folder_without_a_record_still_replays_and_resumes(runs, copy):
    """A run folder of an earlier version (segments without ``environment``): the
    replay works, a mismatch says the folder changed or comes from another version,
    and a resume records its environment from where it continues."""
    mdir = copy / "simulation"
    _edit_segments(mdir, lambda s: s.pop("environment"))
    assert os.path.exists(materialize(str(mdir), REPLAYED))
    history = (mdir / "history.csv").read_bytes()
    _edit_row(mdir, REPLAYED - 1)
    with pytest.raises(RunError, match="comes from another version .*records no environment"):
        materialize(str(mdir), REPLAYED - 1)
    (mdir / "history.csv").write_bytes(history)  # (back to a history a resume appends to)
    raw = _raw(runs["packing"], str(copy))
    raw["loading"]["max_increments"] = 6
    run(config_from_dict(raw, "."), resume=True)
    segments = json.loads((mdir / "segments.json").read_text())
    assert [s["start"] for s in segments] == [0, 5]
    with threads.one_blas_thread():
        here = threads.environment()
    assert "environment" not in segments[0] and segments[1]["environment"] == here


def test_a_resume_in_the_same_environment_starts_no_segment(runs, copy):
    raw = _raw(runs["packing"], str(copy))
    raw["loading"]["max_increments"] = 6
    run(config_from_dict(raw, "."), resume=True)
    raw["loading"]["max_increments"] = 7
    run(config_from_dict(raw, "."), resume=True)
    segments = json.loads((copy / "simulation" / "segments.json").read_text())
    # (a new segment for each new stop criterion, none for the environment)
    assert [(s["start"], s["stop"]["max_increments"]) for s in segments] == [(0, 5), (5, 6), (6, 7)]
    assert all(s["environment"] == segments[0]["environment"] for s in segments)


def test_the_pin_nests_and_gives_the_threads_back():
    from threadpoolctl import threadpool_limits

    with threadpool_limits(2, user_api="blas"):
        outside = threads.blas_threads()
        if outside < 2:
            pytest.skip("the BLAS runs one thread here")

        @threads.one_blas_thread()
        def inner():
            return threads.blas_threads()

        with threads.one_blas_thread():
            assert threads.blas_threads() == 1
            assert inner() == 1
            assert threads.blas_threads() == 1  # (the inner end does not give them back)
        assert threads.blas_threads() == outside
        assert inner() == 1 and threads.blas_threads() == outside
