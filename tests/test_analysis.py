"""Analyses with known answers (paper Eqs. 17-23, Fig. 3b)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from granmech.analysis import (contact_force_ratio, fabric_tensor, linear_fit, polar_histogram,
                               stress_deviation, zeta)
from granmech.contacts import detect_contacts
from granmech.generation.compaction import generate_packing, make_radii
from granmech.laws import HertzMindlin
from granmech.mechanics.assembly import particle_stress, stress


def test_zeta_is_zero_for_a_linear_field():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (200, 2))
    grad = np.array([[1e-3, 2e-4], [-3e-4, -2e-3]])
    du = np.array([1e-4, -2e-4]) + x @ grad.T
    coef, fitted = linear_fit(x, du)
    np.testing.assert_allclose(fitted, du, atol=1e-15)
    np.testing.assert_allclose(coef[1:].T, grad, atol=1e-14)
    assert np.abs(zeta(x, du)).max() < 1e-8


def test_zeta_measures_the_nonlinear_part():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1, (500, 2))
    du = x @ np.diag([1e-3, -1e-3])
    noisy = du + 1e-5 * rng.normal(size=du.shape)
    z = zeta(x, noisy)
    assert abs(z.mean()) < 5.0  # the fit is unbiased: mean ~ 0 (Fig. 5)
    assert z.std() > 1.0


def test_particle_stresses_average_to_the_mean_stress():
    """Eq. 21: the volume-weighted particle stresses (Eq. 20) are the Eq. 13 stress,
    and Lambda (Eq. 22) then averages to zero with weights V_s (1+e)."""
    law = HertzMindlin(2.1e9, 0.1, 15.0)
    res = generate_packing(60, 2, make_radii(60, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=2)
    pk, cs = res.packing, res.contacts
    rng = np.random.default_rng(3)
    ft = 0.1 * res.state.normal_force[:, None] * rng.normal(size=(cs.n_contacts, 2))
    ft -= np.sum(ft * cs.normal, axis=1)[:, None] * cs.normal  # any tangential forces
    forces = res.state.normal_force[:, None] * cs.normal + ft
    ps = particle_stress(cs, forces, pk.particle_volumes, pk.void_ratio)
    weights = pk.particle_volumes * (1 + pk.void_ratio)
    mean = stress(cs.branch, forces, pk.volume)
    np.testing.assert_allclose(np.einsum("n,nij->ij", weights, ps) / pk.volume, mean,
                               rtol=0, atol=1e-10 * np.abs(mean).max())
    lam = stress_deviation(ps, mean)
    assert np.abs(np.einsum("n,nij->ij", weights, lam)).max() < 1e-12 * pk.volume
    # a particle with no contact has zero stress and Lambda = -sigma / sigma_mm
    assert lam.shape == (pk.n_particles, 2, 2)


def test_contact_force_ratio_is_plus_minus_one_on_sliding_contacts():
    """Frictional contacts at the Coulomb limit have |rho| = 1; the 2D sign follows Fig. 8."""
    mu = np.tan(np.radians(15.0))
    n = np.array([[1.0, 0.0], [0.0, 1.0], [np.sqrt(0.5), np.sqrt(0.5)]])
    s = np.stack([-n[:, 1], n[:, 0]], axis=1)
    fn = np.array([10.0, 5.0, 2.0])
    ft = -(mu * fn * np.array([1.0, -1.0, 0.5]))[:, None] * s  # force on i along +s
    rho = contact_force_ratio(n, fn, ft, mu)
    np.testing.assert_allclose(rho, [1.0, -1.0, 0.5])
    # bonded: f_s / f_n, can exceed 1
    np.testing.assert_allclose(contact_force_ratio(n, fn, 3 * ft, None), 3 * mu * np.array([1.0, -1.0, 0.5]))
    # lost contacts: undefined
    assert np.isnan(contact_force_ratio(n[:1], np.array([0.0]), ft[:1], mu)[0])


def test_fig8_sign_under_vertical_compression():
    """Fig. 8: a contact normal in the first quadrant under compression in Y gets a
    negative shear force.  Two disks touching at 45 deg, the upper one pushed down
    (approach with a -x tangential slip of j relative to i)."""
    law = HertzMindlin(2.1e9, 0.1, 15.0)
    from granmech.packing import Packing

    r = 0.005
    pos = np.array([[0.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5)]]) * (2 * r - 1e-7)
    pk = Packing.create(pos, r, [1.0, 1.0], periodic=False, origin=[-0.5, -0.5])
    cs = detect_contacts(pk)
    st = law.initial_state(cs, pk.radii)
    # particle j moves down (compression in Y): approach = du_i - du_j = (0, +1e-8)
    new = law.update(st, cs, pk.radii, np.array([[0.0, 1e-8]]))
    rho = contact_force_ratio(cs.normal, new.normal_force, new.tangential_force, law.friction_coefficient)
    assert rho[0] < 0


def test_fabric_and_polar_histogram_of_known_normals():
    theta = np.radians([0.0, 90.0, 45.0, 135.0])
    n = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    np.testing.assert_allclose(fabric_tensor(n), 0.5 * np.eye(2), atol=1e-15)
    only_x = np.array([[1.0, 0.0], [-1.0, 0.0]])
    np.testing.assert_allclose(fabric_tensor(only_x), np.diag([1.0, 0.0]))
    edges, frac = polar_histogram(n, bins=8)
    assert frac.sum() == pytest.approx(1.0)
    # axial directions: 0, 45, 90, 135 deg and their opposites, one each in 8 bins of 45 deg
    np.testing.assert_allclose(frac, np.full(8, 1 / 8))
    assert np.allclose(frac[:4], frac[4:])  # central symmetry


def test_analyze_run_tables_and_stages(tmp_path):
    """granmech analyze on a small bonded run by both methods: the uniform strain field
    is exactly linear (zeta = 0), the simulation's is not; fabric tensors have unit
    trace; the stress-strain table has one row per increment with a rising ratio."""
    import csv
    import json

    from granmech.cli import main
    from granmech.io import write_packing
    from granmech.laws import LinearBonded
    from granmech.runs.config import config_from_dict
    from granmech.runs.runner import run

    law = LinearBonded(1.75e6, 8.8e5)
    res = generate_packing(80, 2, make_radii(80, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=4)
    write_packing(str(tmp_path / "p.npz"), res.packing, res.contacts, res.state)
    raw = {"packing": {"file": "p.npz"}, "law": {"name": "bonded", "kn": 1.75e6, "ks": 8.8e5},
           "loading": {"confinement": 17250.0, "increment": 3000.0, "max_increments": 6},
           "solver": {"methods": ["simulation", "uniform-strain"]}, "output": {"folder": "run"}}
    run(config_from_dict(raw, str(tmp_path)))
    assert main(["analyze", str(tmp_path / "run"), "--json"]) == 0
    for method in ("simulation", "uniform-strain"):
        mdir = tmp_path / "run" / method
        with open(mdir / "stress_strain.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 6
        ratios = [float(r["stress_ratio"]) for r in rows]
        assert all(b > a for a, b in zip(ratios, ratios[1:]))
        stages = json.loads((mdir / "stages.json").read_text())
        # stage 1: the isotropic state (the start: no confinement was needed), its fields
        # those of the first increment; bonded contacts never dilate: no stage 3
        assert stages["1"]["increment"] == 0 and stages["1"]["field_increment"] == 1
        assert stages["4"]["increment"] == 6 and "3" not in stages
        # bonded contacts never slide nor separate (Fig. 3a of a bonded run is flat at 0)
        assert all(float(r["sliding_fraction"]) == 0.0 == float(r["lost_fraction"]) for r in rows)
        for info in stages.values():
            assert np.trace(np.array(info["fabric"])) == pytest.approx(1.0, rel=1e-12)
    moduli = json.loads((tmp_path / "run" / "initial_moduli.json").read_text())
    for k, diff in moduli["relative_difference"].items():
        if not k.startswith("nu"):  # the simulation is never stiffer than uniform strain
            assert 0.0 <= diff == pytest.approx((moduli["uniform-strain"][k] - moduli["simulation"][k])
                                                / moduli["simulation"][k], rel=1e-12)
    us = json.loads((tmp_path / "run" / "uniform-strain" / "stages.json").read_text())
    sim = json.loads((tmp_path / "run" / "simulation" / "stages.json").read_text())
    assert us["4"]["zeta"]["std"] < 1e-6
    assert sim["4"]["zeta"]["std"] > 1.0
    # the stages once for the run: both methods at the same stress ratios, to the increment
    for stage in ("2", "4"):
        assert us[stage]["target_stress_ratio"] == sim[stage]["target_stress_ratio"]
        assert us[stage]["stress_ratio"] == pytest.approx(sim[stage]["stress_ratio"], rel=1e-6)


def _rows(ratios, ev, phases=None):
    phases = phases or ["compression"] * len(ratios)
    return [{"increment": str(k + 1), "phase": p, "stress_ratio": str(r), "volumetric_strain": str(e)}
            for k, (r, e, p) in enumerate(zip(ratios, ev, phases))]


def test_stage_ratios_are_read_off_the_curve_as_the_paper_marks_them():
    """A curve that contracts to a volumetric-strain peak at ratio 2.5, dilates after it
    and fails at 3.0: stage 3 at 2.5 (onset of dilation), stage 2 midway (1.75), stage 4
    at 0.95 of failure (2.85, on the rising branch); confinement rows are not
    deviatoric.  A curve that only contracts (bonded) has no stage 3, and an unfinished
    one no stage 4."""
    from granmech.study.run_analysis import STAGE4_FRACTION, stage_increments, stage_ratios

    assert STAGE4_FRACTION == 0.95

    rows = _rows([1.0, 1.0, 1.5, 2.0, 2.5, 2.8, 3.0], [0.0, 1e-4, 2e-4, 3e-4, 4e-4, 3e-4, 1e-4],
                 ["confinement", "confinement"] + ["compression"] * 5)
    assert stage_ratios(rows) == pytest.approx({1: 1.0, 2: 1.75, 3: 2.5, 4: 2.85})
    assert stage_ratios(rows, finished=False) == {1: 1.0, 2: 1.75, 3: 2.5}
    assert stage_increments(rows, stage_ratios(rows)) == {1: 2, 2: 4, 3: 5, 4: 7}  # 1: end of confinement
    bonded = _rows([1.2, 1.6, 2.0, 2.4, 2.8, 3.2, 3.6, 4.0], [1e-4 * k for k in range(1, 9)])
    assert 3 not in stage_ratios(bonded) and stage_ratios(bonded)[4] == pytest.approx(3.8)
    # at the frictional case's stage ratios (Fig. 10), bonded stage 3 differs from stage 4
    at = stage_increments(bonded, stage_ratios(rows))
    assert at == {1: 0, 2: 3, 3: 5, 4: 6} and at[3] != at[4]
    # a path that never reaches a stage's ratio has no such stage
    assert 4 not in stage_increments(_rows([1.2, 1.8], [1e-4, 2e-4]), stage_ratios(rows))


def test_stage_4_of_a_frictional_run_is_below_its_failure_by_both_methods(tmp_path):
    """A stress-controlled frictional run to failure: the simulation's stage 4 is its
    first increment at 0.95 of the failure ratio, not the failure increment, and the
    uniform strain model's stages lie at the same stress ratios to the increment (its
    first increment at or above each); every stage's fields are those of one probe
    increment of a quarter of the load step from the stage's state."""
    import json

    from granmech.io import write_packing
    from granmech.laws import HertzMindlin
    from granmech.study.run_analysis import analyze_run
    from granmech.runs.config import config_from_dict
    from granmech.runs.runner import run

    law = HertzMindlin(2.1e9, 0.1, 15.0)
    res = generate_packing(60, 2, make_radii(60, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=6)
    write_packing(str(tmp_path / "p.npz"), res.packing, res.contacts, res.state)
    raw = {"packing": {"file": "p.npz"}, "law": {"name": "hertz-mindlin", "shear_modulus": 2.1e9,
                                                 "poisson_ratio": 0.1, "friction_angle": 15.0},
           "loading": {"confinement": 17250.0, "increment": 1725.0, "max_stress_ratio": 10.0,
                       "max_relaxations": 0},
           "solver": {"methods": ["simulation", "uniform-strain"]}, "output": {"folder": "run"}}
    statuses = run(config_from_dict(raw, str(tmp_path)))
    assert statuses["simulation"].startswith("failure at stress ratio")
    result = analyze_run(str(tmp_path / "run"))
    sim, us = result["simulation"], result["uniform-strain"]
    with open(tmp_path / "run" / "simulation" / "history.csv") as fh:
        last = int(fh.read().strip().splitlines()[-1].split(",")[0])
    with open(tmp_path / "run" / "simulation" / "history.csv") as fh:
        peak = max(float(r["stress_ratio"]) for r in csv.DictReader(fh))
    assert sim["4"]["increment"] < last
    assert sim["4"]["target_stress_ratio"] == pytest.approx(0.95 * peak, rel=1e-12)
    for method, stages in result.items():
        for stage, info in stages.items():  # the probe: a quarter of the load step from the stage's state
            assert info["probe_fraction"] == 0.25
            with np.load(tmp_path / "run" / method / info["probe"]) as z:
                added = z["stress"] - np.array(info["stress"])
            assert added[1, 1] == pytest.approx(0.25 * 1725.0, rel=1e-3), (method, stage)
            assert abs(added[0, 0]) < 1e-3 * 1725.0  # the lateral stress held
    ratios = json.loads((tmp_path / "run" / "stages.json").read_text())["stress_ratios"]
    for stage, info in us.items():
        assert info["target_stress_ratio"] == ratios[stage] == sim[stage]["target_stress_ratio"]
        if stage != "1":
            step = 1725.0 / 17250.0  # one increment of the (stress-controlled) ratio
            assert ratios[stage] * (1 - 1e-9) <= info["stress_ratio"] < ratios[stage] + step + 1e-9
