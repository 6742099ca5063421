"""The Python API (granmech.api, issue 26): the same answers as the modules and commands
under it, in the shapes a notebook wants (arrays, DataFrames), and one-line refusals."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

import granmech
from conftest import cli_result, hm_law
from granmech.errors import GranmechError
from granmech.generation.compaction import generate_packing as compaction_generate
from granmech.generation.presets import get_preset
from granmech.hypotheses.uniform_strain import uniform_strain_moduli
from granmech.io import write_packing
from granmech.laws import LinearBonded
from granmech.lattices import hexagonal

HM3 = {"shear_modulus": 29e9, "poisson_ratio": 0.2, "friction_angle": 15.0}
HM2 = {"name": "hertz-mindlin", "shear_modulus": 2.1e9, "poisson_ratio": 0.1, "friction_angle": 15.0}


@pytest.fixture(scope="module")
def packing_c():
    """Preset C's spheres, 60 of them, through the API."""
    return granmech.generate_packing("C", n=60, seed=1)


def test_generate_packing_by_preset_is_the_generation_modules_packing(packing_c):
    pre = get_preset("C")
    direct = compaction_generate(60, 3, pre.radii(seed=1, n=60), pre.geometry_law(), pre.pressure, seed=1,
                                 initial_fraction=pre.initial_fraction, protocol=pre.protocol)
    assert np.array_equal(packing_c.packing.positions, direct.packing.positions)
    assert np.array_equal(packing_c.packing.cell, direct.packing.cell)
    # at the preset's isotropic pressure (Eq. 13)
    np.testing.assert_allclose(packing_c.stress, pre.pressure * np.eye(3), rtol=0, atol=1e-8 * pre.pressure)


def test_moduli_are_the_hypothesis_modules_and_the_engineering_moduli_invert_the_compliance(packing_c):
    m = granmech.moduli(packing_c, "hertz-mindlin", **HM3)
    law = granmech.api._law("hertz-mindlin", HM3)
    ref = uniform_strain_moduli(packing_c.packing, packing_c.contacts,
                                law.initial_state(packing_c.contacts, packing_c.packing.radii), law)
    np.testing.assert_array_equal(m.voigt, ref.voigt)
    s = np.linalg.inv(m.voigt)
    np.testing.assert_allclose(m.E, 1.0 / np.diag(s)[:3], rtol=1e-12)
    np.testing.assert_allclose(m.G, 1.0 / np.diag(s)[3:], rtol=1e-12)
    # Maxwell-Betti: nu_ab / E_a = nu_ba / E_b (a symmetric compliance)
    nu = m.nu
    for a in range(3):
        assert np.isnan(nu[a, a])
        for b in range(3):
            if a != b:
                assert nu[a, b] / m.E[a] == pytest.approx(nu[b, a] / m.E[b], rel=1e-10)
    assert m.tensor.shape == (3, 3, 3, 3)


def test_uniform_strain_is_exact_on_a_hexagonal_lattice():
    """Every disk of a hexagonal lattice is a centre of symmetry: the fluctuations vanish
    and the simulation's moduli are the uniform strain's (Eq. 8); the lattice is
    isotropic, E_xx = E_yy."""
    pk = hexagonal(0.5e-3, 4, 4)
    law = LinearBonded(1e6, 5e5)
    us = granmech.moduli(pk, law, "uniform-strain")
    sim = granmech.moduli(pk, law, "simulation")
    np.testing.assert_allclose(sim.voigt, us.voigt, rtol=1e-9, atol=1e-9 * np.abs(us.voigt).max())
    assert us.E[0] == pytest.approx(us.E[1], rel=1e-12)


def test_the_moduli_command_gives_the_apis_numbers(tmp_path, capsys, packing_c):
    path = tmp_path / "c.npz"
    write_packing(str(path), packing_c.packing, packing_c.contacts, packing_c.state)
    code, out, _ = cli_result(capsys, "moduli", str(path), "--law", "hertz-mindlin", "--shear-modulus", "29e9",
                              "--poisson-ratio", "0.2", "--friction-angle", "15", "--method", "simulation", "--json")
    assert code == 0
    m = granmech.moduli(granmech.read_packing(path), "hertz-mindlin", "simulation", **HM3)
    np.testing.assert_array_equal(np.array(json.loads(out)["voigt_stiffness"]), m.voigt)


def test_bad_inputs_are_one_line_refusals(packing_c):
    with pytest.raises(GranmechError, match="missing: n, dim, diameter, pressure, law"):
        granmech.generate_packing()
    with pytest.raises(GranmechError, match="expected a Packing"):
        granmech.moduli(np.zeros((3, 3)), "hertz-mindlin", **HM3)
    with pytest.raises(GranmechError, match="go with a law's name"):
        granmech.moduli(packing_c, hm_law(3), shear_modulus=1e9)
    with pytest.raises(GranmechError, match="unknown method"):
        granmech.moduli(packing_c, "hertz-mindlin", "affine", **HM3)
    with pytest.raises(GranmechError, match="no such run folder"):
        granmech.open_run("/nonexistent/run")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """80 Hertz-Mindlin disks, biaxial to a stress ratio of 1.3, both methods."""
    from conftest import generate

    folder = tmp_path_factory.mktemp("api_run")
    res = generate(2, 80, hm_law(2), seed=1)
    write_packing(str(folder / "p.npz"), res.packing, res.contacts, res.state)
    config = {"packing": {"file": "p.npz"}, "law": dict(HM2),
              "loading": {"confinement": 17250.0, "increment": 500.0, "max_stress_ratio": 1.3,
                          "max_increments": 60},
              "solver": {"methods": ["simulation", "uniform-strain"]},
              "output": {"folder": "out", "checkpoint_every": 3}}
    return granmech.run(config, base=str(folder)), folder


def test_a_runs_history_is_its_csv_files_and_its_states_are_the_recorded_ones(finished_run):
    run, folder = finished_run
    assert set(run.methods) == {"simulation", "uniform-strain"}
    history = run.history
    for method in run.methods:
        with open(folder / "out" / method / "history.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        mine = history[history["method"] == method]
        assert len(mine) == len(rows)
        np.testing.assert_array_equal(mine["stress_yy"].to_numpy(), [float(r["stress_yy"]) for r in rows])
    sim = history[history["method"] == "simulation"]
    assert sim["stress_ratio"].iloc[-1] == pytest.approx(1.3, rel=1e-6)  # landed on the stop criterion
    # an increment the run did not keep (checkpoints every 3) is recomputed: its stress is the row's
    k = int(sim["increment"].iloc[-2])
    ss = run.state(k, "simulation")
    row = sim[sim["increment"] == k].iloc[0]
    assert ss.stress[1, 1] == row["stress_yy"] and ss.stress[0, 0] == row["stress_xx"]
    with pytest.raises(GranmechError, match="say which"):
        run.state(k)


def test_the_stages_are_on_the_curve_in_order(finished_run):
    run, _ = finished_run
    stages = run.stages
    for method in run.methods:
        mine = stages[stages["method"] == method].sort_values("stage")
        assert list(mine["stage"]) == sorted(mine["stage"])
        assert (np.diff(mine["increment"].to_numpy()) >= 0).all()
        assert (np.diff(mine["stress_ratio"].to_numpy()) >= -1e-12).all()
        # stage 1 is the isotropic state; a later stage reaches its target
        first = mine.iloc[0]
        assert first["stage"] == 1 and first["stress_ratio"] == pytest.approx(1.0, abs=1e-6)
        later = mine.iloc[1:]
        assert (later["stress_ratio"] >= later["target_stress_ratio"] * (1 - 1e-9)).all()
    # both methods have their stages at the same targets
    targets = stages.groupby("stage")["target_stress_ratio"].nunique()
    assert (targets == 1).all()
    assert open_again_equal(run)


def open_again_equal(run) -> bool:
    again = granmech.open_run(run.folder)
    # how each method ended: what the run returned, and its status.json
    for method, status in run.statuses.items():
        with open(os.path.join(run.folder, method, "status.json"), encoding="utf-8") as fh:
            assert json.load(fh)["status"] == status
    return again.methods == run.methods and again.config == run.config and again.statuses == run.statuses
