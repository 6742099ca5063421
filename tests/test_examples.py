"""The example scripts of examples/ (the Python API in use) run, and what they show is
so: the hypotheses' bounds, and the uniform strain model stiffer than the simulation
along a biaxial path (issue 26, item 4: examples that cannot go stale)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_moduli_example_shows_the_bounds(capsys):
    results = _example("moduli_by_hypothesis").main()
    out = capsys.readouterr().out
    assert "uniform-strain" in out.splitlines()[0] and "E_xx" in out
    us, sim = results["uniform-strain"], results["simulation"]
    for estimate in ("particle", "pair"):
        mid = results[estimate]
        # an energy minimum over fewer fluctuations: between the bounds, for every modulus
        assert np.all(sim.E <= mid.E * (1 + 1e-12)) and np.all(mid.E <= us.E * (1 + 1e-12))
        assert np.all(sim.G <= mid.G * (1 + 1e-12)) and np.all(mid.G <= us.G * (1 + 1e-12))
        # (the quadratic forms, not only the moduli: us - mid and mid - sim positive semi-definite)
        for upper, lower in ((us, mid), (mid, sim)):
            assert np.linalg.eigvalsh(upper.voigt - lower.voigt).min() >= -1e-9 * np.abs(us.voigt).max()
    assert np.all(results["static"].E <= us.E * (1 + 1e-12))  # (i) of docs/hypotheses.md


def test_the_biaxial_example_runs_both_methods_and_uniform_strain_is_stiffer(tmp_path, capsys):
    run = _example("biaxial_analyses").main(str(tmp_path))
    out = capsys.readouterr().out
    assert "stage 1: sliding 0.0%" in out  # the isotropic state of a frictionless compaction
    history, stages = run.history, run.stages
    for stage in sorted(set(stages["stage"]) - {1}):
        at = stages[stages["stage"] == stage].set_index("method")["increment"]
        strain = {m: float(history[(history["method"] == m) & (history["increment"] == at[m])]["strain_yy"].iloc[0])
                  for m in at.index}
        assert 0 < strain["uniform-strain"] < strain["simulation"], (stage, strain)
    assert history[history["method"] == "simulation"]["stress_ratio"].max() == pytest.approx(1.5, rel=1e-6)
