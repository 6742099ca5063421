"""Loading paths with the kinematic hypotheses ``particle`` and ``pair`` (issue 14).

Each increment takes uniform strain plus the hypothesis' fluctuation field Phi of the
tangent at its start, held fixed through its iterations (``IncrementSolver`` with
``method="particle"|"pair"``; ``docs/hypotheses.md``, "Loading paths with the kinematic
hypotheses").  Facts checked:

(a) on the hexagonal lattice every disk is a centre of symmetry: Phi = 0 (its rotation
    column is the uniform rotation, which the skew strain already is), and both paths
    are the uniform strain path;
(b) bonded random disks: the first increment of a stress-controlled biaxial path is the
    Ritz moduli of ``granmech moduli --method particle|pair``, and at every increment
    the axial strain lies between uniform strain's and the simulation's (the bounds of
    the estimates, increment by increment, on a nearly linear path);
(c) Hertz-Mindlin disks: the path runs to its stress ratio cap with sliding contacts,
    between uniform strain and the simulation up to a stress ratio 1.5;
(d) ``[solver] methods`` takes the new names (and a run writes their folders), refuses
    unknown ones in one line; ``engine = "relaxation"`` (the simulation method's engine)
    leaves their paths as they are, bit for bit.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import P2D, bonded_law, generate, hm_law
from granmech.contacts import detect_contacts
from granmech.errors import GranmechError
from granmech.io import write_packing
from granmech.lattices import hexagonal
from granmech.runs.loading import CompressionPath, run_path
from granmech.hypotheses.registry import pair_moduli, particle_moduli
from granmech.mechanics.local_fluctuations import loading_fields
from granmech.engines.newton import IncrementSolver
from granmech.mechanics.system import start_state
from granmech.packing import Packing
from granmech.runs.config import config_from_dict
from granmech.runs.runner import run

LOCAL = ("particle", "pair")
ESTIMATES = {"particle": particle_moduli, "pair": pair_moduli}


def _path(confinement: float, increment: float, ratio: float) -> CompressionPath:
    return CompressionPath(confinement, increment=increment, max_stress_ratio=ratio, max_increments=200)


def _records(law, ss, path, method):
    _, ds, recs = run_path(IncrementSolver(law, method), ss, path)
    return ds, recs


def _voigt_strain(eps):
    return np.array([eps[0, 0], eps[1, 1], 2.0 * eps[0, 1]])


def _voigt_stress(sig):
    return np.array([sig[0, 0], sig[1, 1], sig[0, 1]])


@pytest.fixture(scope="module")
def bonded():
    """80 bonded disks at 17.25 kPa (the conftest packing)."""
    return generate(2, 80, bonded_law(), seed=1)


@pytest.fixture(scope="module")
def frictional():
    """80 Hertz-Mindlin disks at 17.25 kPa, friction angle 15 degrees."""
    return generate(2, 80, hm_law(2), seed=1)


# ----------------------------------------------------------------------------- (a) lattice
def test_on_the_hexagonal_lattice_both_paths_are_uniform_strain():
    """Compressed hexagonal disks (Hertz-Mindlin, overlap 1e-3 R), biaxial to ratio 2.5."""
    base = hexagonal(0.005, 4, 4)
    pk = Packing.create(base.positions, 0.005 * 1.0005, base.cell)
    law = hm_law(2)
    cs = detect_contacts(pk)
    st = law.initial_state(cs, pk.radii)
    for method in LOCAL:  # the raw rotation column is the uniform rotation; relative to it, zero
        assert loading_fields(method, pk, cs, st, law).shape == (3 * pk.n_particles, 0)
    ss = start_state(pk, cs, st)
    path = _path(ss.stress[0, 0], 0.05 * ss.stress[0, 0], 2.5)
    _, ref = _records(law, ss, path, "uniform-strain")
    assert len(ref) > 20 and ref[-1].stress_ratio == pytest.approx(2.5, rel=1e-5)
    for method in LOCAL:
        _, recs = _records(law, ss, path, method)
        assert len(recs) == len(ref)
        for a, b in zip(recs, ref):
            strain = np.abs(b.strain).max()  # (rotations are round-off: on the strain's scale)
            scales = {"stress": np.abs(b.stress).max(), "strain": strain, "displacement": 0.005 * strain,
                      "rotation": strain}
            for field, scale in scales.items():
                assert np.abs(getattr(a, field) - getattr(b, field)).max() <= 1e-9 * scale, (method, field)


# ----------------------------------------------------------------------------- (b) bonded
@pytest.mark.parametrize("method", LOCAL)
def test_first_increment_is_the_ritz_estimate(bonded, method):
    law = bonded_law()
    ss = start_state(bonded.packing, bonded.contacts, bonded.state)
    _, recs = _records(law, ss, _path(P2D, 0.01 * P2D, 1.02), method)
    first = recs[0]
    d_sigma = _voigt_stress(first.stress - ss.stress)
    assert d_sigma[1] > 0 and abs(d_sigma[0]) < 1e-6 * d_sigma[1]
    voigt = ESTIMATES[method](bonded.packing, bonded.contacts, bonded.state, law).voigt
    expected = np.linalg.solve(voigt, d_sigma)
    got = _voigt_strain(first.strain)
    assert np.abs(got - expected).max() <= 1e-6 * np.abs(expected).max()


def test_bonded_curves_lie_between_the_bounds_at_every_increment(bonded):
    law = bonded_law()
    ss = start_state(bonded.packing, bonded.contacts, bonded.state)
    path = _path(P2D, 0.1 * P2D, 3.0)
    curves = {}
    for method in ("uniform-strain", *LOCAL, "simulation"):
        ds, recs = _records(law, ss, path, method)
        assert ds.status.startswith("reached stress ratio"), (method, ds.status)
        assert all(r.sliding_fraction == 0 and r.lost_fraction == 0 for r in recs)
        curves[method] = recs
    ref = curves["uniform-strain"]
    assert len(ref) > 10
    for method, recs in curves.items():  # the same stresses, increment by increment
        assert len(recs) == len(ref)
        for a, b in zip(recs, ref):
            assert np.abs(a.stress - b.stress).max() <= 1e-9 * np.abs(b.stress).max(), method
    axial = {m: np.array([r.strain[1, 1] for r in recs]) for m, recs in curves.items()}
    for method in LOCAL:
        assert np.all(axial["uniform-strain"] < axial[method]), method
        assert np.all(axial[method] < axial["simulation"]), method


# ----------------------------------------------------------------------------- (c) frictional
def test_frictional_particle_path_runs_to_its_cap_with_sliding_between_the_bounds(frictional):
    law = hm_law(2)
    ss = start_state(frictional.packing, frictional.contacts, frictional.state)
    ds, recs = _records(law, ss, _path(P2D, 0.05 * P2D, 2.5), "particle")
    assert ds.status.startswith("reached stress ratio 2.5"), ds.status
    sliding = np.array([r.sliding_fraction for r in recs])
    assert np.all((sliding >= 0) & (sliding <= 1)) and sliding.max() > 0.1
    assert all(r.converged and r.residual <= 1e-6 for r in recs)
    # the bounds, on the axial strain at the same stress ratio, up to 1.5 (the
    # simulation's path is the expensive one: it stops at 1.6)
    low = _path(P2D, 0.05 * P2D, 1.6)
    curves = {"particle": recs, "pair": _records(law, ss, low, "pair")[1],
              "uniform-strain": _records(law, ss, low, "uniform-strain")[1],
              "simulation": _records(law, ss, low, "simulation")[1]}
    ratios = np.linspace(1.05, 1.5, 10)
    axial = {m: np.interp(ratios, [1.0] + [r.stress_ratio for r in c], [0.0] + [r.strain[1, 1] for r in c])
             for m, c in curves.items()}
    for method in LOCAL:
        assert np.all(axial["uniform-strain"] < axial[method]), method
        assert np.all(axial[method] < axial["simulation"]), method
    assert max(r.sliding_fraction for r in curves["particle"] if r.stress_ratio <= 1.5) > 0


def test_no_fields_without_a_carrying_contact_is_a_failed_increment(frictional):
    """An increment whose start state has no carrying contact fails as data."""
    from dataclasses import replace

    from granmech.mechanics.system import Control

    st = frictional.state
    ss = start_state(frictional.packing, frictional.contacts, replace(st, lost=np.ones_like(st.lost)))
    nxt, rec = IncrementSolver(hm_law(2), "particle").step(ss, Control.stress_path(2, {"yy": 100.0}))
    assert nxt is ss and not rec.converged and "no contact carries load" in rec.message


# ----------------------------------------------------------------------------- (d) config, run
HM = {"name": "hertz-mindlin", "shear_modulus": 2.1e9, "poisson_ratio": 0.1, "friction_angle": 15.0}


def _raw(packing_file, folder, **solver) -> dict:
    return {"packing": {"file": str(packing_file)}, "law": dict(HM),
            "loading": {"confinement": P2D, "increment": 0.05 * P2D, "max_stress_ratio": 1.3, "max_increments": 50},
            "solver": {"methods": ["uniform-strain", "particle", "pair"], **solver},
            "output": {"folder": str(folder), "vtk": False}}


@pytest.fixture(scope="module")
def packing_file(tmp_path_factory, frictional) -> Path:
    path = tmp_path_factory.mktemp("packing") / "p.npz"
    write_packing(str(path), frictional.packing, frictional.contacts, frictional.state)
    return path


def test_config_takes_the_hypotheses_and_a_run_writes_their_folders(tmp_path, packing_file, frictional):
    config = config_from_dict(_raw(packing_file, tmp_path / "run"))
    assert config.methods == ("uniform-strain", "particle", "pair")
    statuses = run(config)
    assert all(s.startswith("reached stress ratio 1.3") for s in statuses.values()), statuses
    ss = start_state(frictional.packing, frictional.contacts, frictional.state)
    for method in config.methods:
        with open(tmp_path / "run" / method / "history.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        _, recs = _records(hm_law(2), ss, config.path, method)  # the run is the path
        assert len(rows) == len(recs)
        assert [float(row["strain_yy"]) for row in rows] == pytest.approx([r.strain[1, 1] for r in recs],
                                                                          rel=1e-12)
        status = json.loads((tmp_path / "run" / method / "status.json").read_text())
        assert status["status"] == statuses[method]
    run(config, overwrite=True)  # the hypotheses' folders are the run's own
    # the engine is the simulation method's: the hypotheses' paths do not change with it
    relaxed = config_from_dict(_raw(packing_file, tmp_path / "relaxed", engine="relaxation"))
    assert run(relaxed) == statuses
    for method in config.methods:
        assert ((tmp_path / "relaxed" / method / "history.csv").read_bytes()
                == (tmp_path / "run" / method / "history.csv").read_bytes())


@pytest.mark.parametrize("solver,words", [
    ({"methods": ["particle", "dem"]}, ["solver.methods", '"simulation"', '"uniform-strain"', '"particle"',
                                        '"pair"', '"dem"']),
])
def test_config_refusals_are_one_line_naming_the_choices(tmp_path, packing_file, solver, words):
    raw = _raw(packing_file, tmp_path / "run")
    raw["solver"] = solver
    with pytest.raises(GranmechError) as info:
        config_from_dict(raw)
    message = str(info.value)
    assert len(message.splitlines()) == 1
    for word in words:
        assert word in message, (word, message)


def test_the_geometric_stiffness_is_refused_with_the_hypotheses():
    with pytest.raises(GranmechError, match="geometric stiffness"):
        IncrementSolver(bonded_law(), "pair", geometric=True)
    with pytest.raises(GranmechError, match="particle, pair"):
        IncrementSolver(bonded_law(), "cluster")
