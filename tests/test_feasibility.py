"""Work that cannot finish is refused before it starts (issue 24, item 5).

Facts: a 10-million-sphere ``pack`` is refused at once (well under a second, nothing
generated, the estimate and the limit in its one line), ``--force`` lifts the refusal,
the paper's and the tests' sizes are not refused, a frictional compaction is estimated
as one, a sweep case or a study (``reproduce --particles``) beyond the machine is refused
before anything runs; ``--workers`` beyond the usable cores
is capped, with a note, by ``sweep`` and ``reproduce --seeds`` alike, and their help says
so; generation says what it does before its first step; a sweep on a local cluster
writes nothing on stderr but granmech's own lines, even when Dask warns (its warnings go
to the sweep folder's dask.log).
"""

from __future__ import annotations

import itertools
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import cli_result, hm_law
from granmech.generation import compaction as generation
from granmech.generation import fire
from granmech.errors import GranmechError
from granmech.generation.feasibility import (GENERATION_COST, GENERATION_TIME_LIMIT_S, check_generation_cost,
                                             generation_cost)
from granmech.generation.compaction import make_radii
from granmech.runtime.parallel import local_workers, usable_cores

ROOT = Path(__file__).resolve().parents[1]

#: the issue's command, less its size and output
GLASS_BEADS = ["--dim", "3", "--diameter", "6e-4", "--pressure", "69e3", "--law", "hertz-mindlin",
               "--shear-modulus", "29e9", "--poisson-ratio", "0.2", "--friction-angle", "15"]


# ---------------------------------------------------------------- the estimate


def test_ten_million_spheres_are_refused_at_once_with_the_estimate(tmp_path, capsys):
    out = tmp_path / "big.npz"
    t0 = time.perf_counter()
    rc, stdout, err = cli_result(capsys, "pack", *GLASS_BEADS, "--n", "10000000", "-o", out)
    elapsed = time.perf_counter() - t0
    assert elapsed < 1.0, elapsed
    assert rc == 2 and stdout == ""
    assert err.count("\n") == 1, err  # one line: no progress line, nothing generated
    assert "granmech: error: generating 10000000 spheres would need about" in err
    cost = generation_cost(10_000_000, 3)
    assert f"{cost.memory_bytes / 1e12:.3g} TB of memory" in err  # the estimate ...
    assert "beyond the limit of 1 h" in err and "CPU time" in err  # ... and the limit
    assert "--force" in err
    assert not out.exists()


def test_force_lifts_the_refusal(tmp_path, capsys, monkeypatch):
    class Started(Exception):
        pass

    calls = []

    def not_generating(n, dim, radii, law, pressure, **kwargs):
        calls.append((n, dim, len(radii)))
        raise Started

    monkeypatch.setattr(generation, "generate_packing", not_generating)
    with pytest.raises(Started):
        cli_result(capsys, "pack", *GLASS_BEADS, "--n", "10000000", "--force", "-o", tmp_path / "big.npz")
    assert calls == [(10_000_000, 3, 10_000_000)]


def test_small_packings_are_not_refused():
    for dim, n in ((2, 80), (3, 60), (2, 278), (3, 1000), (2, 8000), (3, 8000)):
        cost = check_generation_cost(n, dim)
        assert cost.cpu_seconds < GENERATION_TIME_LIMIT_S and cost.memory_bytes < 2e9, (dim, n, cost)
    # the measured sizes: within the machine's hour with a wide margin
    assert generation_cost(2000, 3).cpu_seconds < 120 and generation_cost(8000, 2).cpu_seconds < 120


def test_the_refusal_names_what_is_short():
    with pytest.raises(GranmechError, match=r"^generating 2000 spheres would need about [0-9.]+ MB of memory, and "
                                            r"this machine has 1 kB available \(estimated"):
        check_generation_cost(2000, 3, memory=1000)
    with pytest.raises(GranmechError, match=r"about [0-9.]+ (s|min) of CPU time, beyond the limit of 1 s"):
        check_generation_cost(2000, 3, time_limit=1.0)
    # the model grows with n, and compaction with friction is the dearer
    for dim in (2, 3):
        for protocol in ("frictionless", "frictional"):
            a, beta, c, alpha = GENERATION_COST[protocol][dim]
            assert a > 0 and beta >= 1 and c > 0 and alpha >= 1
        for n in (500, 2000, 8000, 10**5):
            frictionless, frictional = (generation_cost(n, dim, p) for p in ("frictionless", "frictional"))
            assert frictional.cpu_seconds > frictionless.cpu_seconds
            assert frictional.memory_bytes >= frictionless.memory_bytes


def test_a_frictional_compaction_is_estimated_as_one(tmp_path, capsys):
    """30,000 spheres: within the hour frictionless, beyond it with friction."""
    assert generation_cost(30_000, 3).cpu_seconds < GENERATION_TIME_LIMIT_S
    rc, _, err = cli_result(capsys, "pack", *GLASS_BEADS, "--n", "30000", "--protocol", "frictional", "-o",
                            tmp_path / "p.npz")
    assert rc == 2 and "generating 30000 spheres by frictional compaction would need about" in err, err
    assert "CPU time, beyond the limit of 1 h" in err


def test_a_sweep_case_the_machine_cannot_finish_is_refused_when_the_file_is_read(tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_text("[base]\ndim = 3\nn = 10000000\ndiameter = 6e-4\nshear_modulus = 29e9\npoisson_ratio = 0.2\n"
                    "friction_angle = 15.0\npressure = 69e3\n\n[grid]\nseeds = [0, 1]\n\n[output]\nfolder = \"out\"\n",
                    encoding="utf-8")
    rc, _, err = cli_result(capsys, "sweep", path, "--workers", "1", "--quiet")
    assert rc == 2 and err.count("\n") == 1, err
    assert "base.n: generating 10000000 spheres would need about" in err and "use fewer particles" in err
    assert not (tmp_path / "out").exists()


def test_a_study_with_more_particles_than_the_machine_can_generate_is_refused(tmp_path, capsys):
    rc, _, err = cli_result(capsys, "reproduce", "--quick", "--particles", "10000000", "--quiet",
                            "--out", tmp_path / "study")
    assert rc == 2 and err.count("\n") == 1, err
    assert "generating 10000000 spheres would need about" in err and "use fewer --particles" in err
    assert not (tmp_path / "study").exists()


# ---------------------------------------------------------------- --workers


def test_local_workers_are_at_most_the_usable_cores():
    cores = usable_cores()
    assert cores >= 1
    assert local_workers(None) == (cores, "")
    assert local_workers(1) == (1, "")
    workers, note = local_workers(1000)
    assert workers == cores and note.startswith(f"--workers 1000 capped to {cores}, the usable cores")


def test_sweep_caps_workers_beyond_the_cores_with_a_note(tmp_path, capsys, monkeypatch):
    from granmech.ensembles import sweep as sweep_module

    seen = []

    def fake_run(sweep, backend, resume=False, progress=None):
        seen.append(backend.workers)
        return sweep_module.SweepOutcome(0, 0, 0, 0, 0.0, ())

    monkeypatch.setattr(sweep_module, "run_sweep", fake_run)
    path = tmp_path / "sweep.toml"
    path.write_text("[base]\ndim = 2\nn = 36\ndiameter = 12.7e-3\nsize_ratio = 0.714285714\nsmall_fraction = 0.5\n"
                    "shear_modulus = 2.1e9\npoisson_ratio = 0.1\nfriction_angle = 15.0\n\n[grid]\n"
                    "pressure = [17.25e3]\nseeds = [0, 1]\n\n[output]\nfolder = \"out\"\n", encoding="utf-8")
    rc, _, err = cli_result(capsys, "sweep", path, "--workers", "1000", "--quiet")
    assert rc == 0, err
    assert seen == [usable_cores()]
    assert err == (f"granmech: note: --workers 1000 capped to {usable_cores()}, the usable cores of this machine "
                   "(one worker per core: the tasks are CPU-bound; --scheduler ADDRESS runs on a larger cluster)\n")


def test_reproduce_caps_workers_beyond_the_cores_with_a_note(tmp_path, capsys, monkeypatch):
    from granmech.ensembles import seeds as ensemble

    seen = []

    def fake_seeds(out, seeds, workers=None, **kwargs):
        seen.append(workers)
        return {"claims": [], "report": os.path.join(out, "report.html"), "seconds": 0.0}

    monkeypatch.setattr(ensemble, "reproduce_seeds", fake_seeds)
    rc, _, err = cli_result(capsys, "reproduce", "--quick", "--seeds", "0-3", "--workers", "1000", "--quiet",
                            "--out", tmp_path / "ens")
    assert rc == 0, err
    assert seen == [usable_cores()]
    assert err.startswith(f"granmech: note: --workers 1000 capped to {usable_cores()}") and err.count("\n") == 1


@pytest.mark.parametrize("command", [["sweep", "x.toml"], ["reproduce", "--out", "x"]])
def test_the_help_of_workers_states_the_rule(capsys, command):
    rc, out, _ = cli_result(capsys, command[0], "--help")
    assert rc == 0
    text = " ".join(out.split())
    assert f"at most one per usable core ({usable_cores()} here; more are capped to it, with a note)" in text


# ---------------------------------------------------------------- progress


class _Stop(Exception):
    pass


@pytest.mark.parametrize("protocol", ["frictionless", "frictional"])
def test_generation_says_what_it_does_before_any_work(protocol):
    """The first progress message comes before the particles are placed: 50,000
    spheres (a minute of placement and more of relaxation) report within 0.5 s."""
    n = 50_000
    radii = make_radii(n, 3, 6e-4)
    calls = []

    def progress(message, fraction=None):
        calls.append((time.perf_counter() - t0, message))
        raise _Stop

    t0 = time.perf_counter()
    with pytest.raises(_Stop):
        generation.generate_packing(n, 3, radii, hm_law(3), 69e3, progress=progress, protocol=protocol)
    assert len(calls) == 1
    elapsed, message = calls[0]
    assert elapsed < 0.5, elapsed
    assert message == f"placing 50000 spheres ({protocol} compaction)"


def test_the_pack_reporter_shows_its_first_message_at_once(capsys):
    from granmech.cli.options import _progress

    report = _progress(False)
    report("placing 10 disks (frictionless compaction)")
    report("structure: step 1")  # (within the reporter's interval: not shown)
    assert capsys.readouterr().err == "placing 10 disks (frictionless compaction)\n"


def test_fire_reports_every_second(monkeypatch):
    """The structure stage reports once a second of its own clock, whatever a step costs."""
    clock = itertools.count(0.0, 0.4)  # each reading 0.4 s after the one before
    monkeypatch.setattr(generation.time, "perf_counter", lambda: next(clock))
    messages = []
    radii = make_radii(40, 2, 1.0, 1.0 / 1.4, 0.5)
    fire._fire_barostat(np.random.default_rng(0).uniform(0, 6, (40, 2)), radii / 2 / radii.mean(),
                              np.eye(2) * 6.0, 1e-2, ftol=1e-3, max_steps=30, progress=messages.append)
    assert 5 <= len(messages) <= 15 and all(m.startswith("structure: step ") for m in messages)
    # each line gives the rate since the line before: its steps over its clock (0.4 s a reading)
    import re

    lines = [re.fullmatch(r"structure: step (\d+) \(([\d,]+) steps/s\), reduced pressure \S+", m) for m in messages]
    assert all(lines), messages
    steps = [int(m.group(1)) for m in lines]
    rates = [int(m.group(2).replace(",", "")) for m in lines]
    assert all(r > 0 for r in rates) and steps == sorted(steps)


# ---------------------------------------------------------------- Dask stays off stderr


def test_a_sweep_on_a_local_cluster_writes_only_granmechs_lines_on_stderr(tmp_path):
    """Dask warns of a "large graph" at every submission with a 1-byte threshold: a
    multi-line UserWarning that would reach stderr; it goes to dask.log instead."""
    path = tmp_path / "sweep.toml"
    path.write_text("[base]\ndim = 2\nn = 36\ndiameter = 12.7e-3\nsize_ratio = 0.714285714\nsmall_fraction = 0.5\n"
                    "shear_modulus = 2.1e9\npoisson_ratio = 0.1\nfriction_angle = 15.0\n\n[grid]\n"
                    "pressure = [17.25e3]\nseeds = [0, 1]\n\n[output]\nfolder = \"out\"\n", encoding="utf-8")
    env = {**os.environ, "DASK_DISTRIBUTED__ADMIN__LARGE_GRAPH_WARNING_THRESHOLD": "1B"}
    proc = subprocess.run([sys.executable, "-m", "granmech.cli", "sweep", str(path), "--workers", "2"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "2 cases: 2 computed" in proc.stdout
    for line in proc.stderr.splitlines():
        assert re.match(r"^(sweep: \d+/2 cases done|granmech: note: )", line), proc.stderr
    log = (tmp_path / "out" / "dask.log").read_text(encoding="utf-8")
    assert "UserWarning: Sending large graph" in log
