"""The computer simulation method (issue: quasi-static equilibrium of every particle)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from granmech.contacts import detect_contacts
from granmech.generation.compaction import generate_packing, make_radii
from granmech.io import read_packing
from granmech.laws import HertzMindlin, LinearBonded, contact_stiffness_matrices
from granmech.lattices import face_centred_cubic, hexagonal
from granmech.mechanics.assembly import assemble, internal_forces
from granmech.mechanics.kinematics import particle_operators, macro_operator, rotation_dofs
from granmech.hypotheses.simulation import simulation_moduli
from granmech.engines.newton import IncrementSolver
from granmech.mechanics.system import Control, start_state
from granmech.hypotheses.uniform_strain import uniform_strain_moduli

DATA = Path(__file__).resolve().parents[1] / "data" / "yade"
BONDED = LinearBonded(1.75e6, 8.8e5)


def _setup(packing, law):
    contacts = detect_contacts(packing)
    return packing, contacts, law.initial_state(contacts, packing.radii)


@pytest.fixture(scope="module")
def bonded_2d():
    res = generate_packing(90, 2, make_radii(90, 2, 0.0127, 1 / 1.4, 0.5), BONDED, 17.25e3, seed=3)
    return res.packing, res.contacts, res.state


@pytest.fixture(scope="module")
def bonded_3d():
    res = generate_packing(70, 3, make_radii(70, 3, 6e-4), BONDED, 69e3, seed=4)
    return res.packing, res.contacts, res.state


# ---------------------------------------------------------------- moduli
@pytest.mark.parametrize("packing", [hexagonal(0.005, 4, 4), face_centred_cubic(0.0003, 2)], ids=["hex", "fcc"])
def test_lattice_simulation_equals_uniform_strain(packing):
    """On hexagonal and FCC lattices the affine field is exact: the methods agree to 1e-9."""
    pk, cs, st = _setup(packing, BONDED)
    us = uniform_strain_moduli(pk, cs, st, BONDED)
    sim = simulation_moduli(pk, cs, st, BONDED)
    assert np.abs(us.voigt - sim.voigt).max() <= 1e-9 * np.abs(us.voigt).max()


@pytest.mark.parametrize("which", ["bonded_2d", "bonded_3d"])
def test_relaxed_stiffness_never_above_uniform_strain(which, request):
    """Linear contacts: C_uniform - C_relaxed is positive semi-definite, and not zero."""
    pk, cs, st = request.getfixturevalue(which)
    us = uniform_strain_moduli(pk, cs, st, BONDED)
    sim = simulation_moduli(pk, cs, st, BONDED)
    eig = np.linalg.eigvalsh(us.voigt - sim.voigt)
    assert eig.min() >= -1e-9 * np.abs(us.voigt).max()
    assert eig.max() > 1e-3 * np.abs(us.voigt).max()
    assert np.all(np.linalg.eigvalsh(sim.voigt) > 0)


# ---------------------------------------------------------------- assembly
def _assembled(packing, contacts, law, state):
    kn, kt = law.stiffness(state, contacts, packing.radii)
    return assemble(contacts, contact_stiffness_matrices(kn, kt, contacts.normal), packing.volume)


def _full_matrix(asm):
    top = np.hstack([asm.particle.toarray(), asm.coupling])
    bottom = np.hstack([asm.coupling.T, asm.macro])
    return np.vstack([top, bottom])


@pytest.mark.parametrize("which", ["bonded_2d", "bonded_3d"])
def test_stiffness_symmetric_with_rigid_body_null_space(which, request):
    """K is symmetric; its null space is exactly the rigid-body modes (rattler-free packing:
    d translations and the rigid rotations: uniform particle rotation with the opposite
    skew cell strain, whose approaches cancel: (w/2 + omega) x l = 0)."""
    pk, cs, st = request.getfixturevalue(which)
    counts = cs.contact_counts()
    k = _full_matrix(_assembled(pk, cs, BONDED, st))
    assert np.abs(k - k.T).max() <= 1e-12 * np.abs(k).max()
    d, n = pk.dim, pk.n_particles
    nd = d + rotation_dofs(d)
    # settled rattlers have no contact at all: their dofs are empty rows, leave them out;
    # every other particle must be held (>= d+1 bonded contacts)
    assert set(np.unique(counts[counts < d + 1])) <= {0}
    keep = np.concatenate([np.repeat(counts > 0, nd), np.ones(d * d, dtype=bool)])
    k = k[np.ix_(keep, keep)]
    null = scipy.linalg.null_space(k, rcond=1e-10)
    n_rot = 1 if d == 2 else 3
    assert null.shape[1] == d + n_rot
    # the rigid modes themselves
    modes = []
    for a in range(d):
        v = np.zeros(n * nd + d * d)
        v[np.arange(n) * nd + a] = 1.0
        modes.append(v[keep])
    for r in range(n_rot):
        v = np.zeros(n * nd + d * d)
        v[np.arange(n) * nd + d + r] = 1.0  # every particle rotates by 1 ...
        v[n * nd + d * (d + 1) // 2 + r] = -2.0  # ... with the cell: skew strain w = -2 omega
        modes.append(v[keep])
    for v in modes:
        assert np.abs(k @ v).max() <= 1e-9 * np.abs(k).max() * np.abs(v).max()


@pytest.mark.parametrize("which", ["bonded_2d", "bonded_3d"])
def test_stiffness_is_derivative_of_internal_forces(which, request):
    """K = d(B^T f)/dq: central finite differences of the internal force vector."""
    pk, cs, st = request.getfixturevalue(which)
    law = HertzMindlin(2.1e9, 0.1, 30.0) if pk.dim == 2 else HertzMindlin(29e9, 0.2, 30.0)
    st = law.initial_state(cs, pk.radii)
    d, n = pk.dim, pk.n_particles
    nd = d + rotation_dofs(d)
    asm = _assembled(pk, cs, law, st)
    k = _full_matrix(asm)
    b_i, b_j = particle_operators(cs.contact_vector_i, cs.contact_vector_j)
    b_e = macro_operator(cs.branch)
    rng = np.random.default_rng(0)
    cols = list(rng.choice(n * nd, 8, replace=False)) + [n * nd, n * nd + 1]

    def forces(x):
        q = x[:n * nd].reshape(n, nd)
        approach = (np.einsum("cda,ca->cd", b_i, q[cs.i]) + np.einsum("cda,ca->cd", b_j, q[cs.j])
                    + b_e @ x[n * nd:])
        new = law.update(st, cs, pk.radii, approach)
        g_q, g_e = internal_forces(cs, new.forces(cs.normal), pk.volume)
        return np.concatenate([g_q, g_e])

    for c in cols:
        x = np.zeros(n * nd + d * d)
        h = 1e-13 if c < n * nd else 1e-10
        if c < n * nd and c % nd >= d:
            h /= pk.radii.mean()
        x[c] = h
        fd = (forces(x) - forces(-x)) / (2 * h)
        assert np.abs(fd - k[:, c]).max() <= 1e-5 * np.abs(k[:, c]).max()


# ---------------------------------------------------------------- increments
def test_every_increment_in_equilibrium_and_stress_path_held():
    law = HertzMindlin(2.1e9, 0.1, 15.0)
    res = generate_packing(80, 2, make_radii(80, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=5)
    pk, cs, st = res.packing, res.contacts, res.state
    solver = IncrementSolver(law, "simulation", tolerance=1e-6)
    ss = start_state(pk, cs, st)
    sxx = ss.stress[0, 0]
    ctl = Control.stress_path(2, {"yy": 1000.0})
    ratios = []
    for _ in range(6):
        ss, rec = solver.step(ss, ctl)
        assert rec.converged, rec.message
        assert rec.residual <= 1e-6
        assert abs(rec.stress[0, 0] - sxx) <= 1e-6 * sxx
        assert abs(rec.stress[0, 1]) <= 1e-6 * sxx
        ratios.append(rec.stress_ratio)
    assert np.all(np.diff(ratios) > 0)
    assert rec.sliding_fraction > 0  # friction is mobilised


def test_frictional_biaxial_path_stays_in_equilibrium_and_mobilises_friction():
    """Hertz-Mindlin disks, stress-controlled biaxial compression to a stress ratio of
    1.8 in 1 kPa steps: every increment converges (largest unbalanced force below 1e-6
    of the mean contact force), the lateral stress is held, friction is mobilised, and
    the uniform strain model is stiffer than the simulation at every stress level."""
    from granmech.runs.loading import CompressionPath, run_path

    law = HertzMindlin(2.1e9, 0.1, 15.0)
    res = generate_packing(80, 2, make_radii(80, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=6)
    path = CompressionPath(17.25e3, control="stress", increment=1000.0, max_stress_ratio=1.8,
                           max_increments=200)
    out = {}
    for method in ("simulation", "uniform-strain"):
        ss = start_state(res.packing, res.contacts, res.state)
        _, ds, recs = run_path(IncrementSolver(law, method), ss, path)
        assert ds.status.startswith("reached stress ratio"), ds.status
        assert all(r.converged and r.residual <= 1e-6 for r in recs)
        sig = np.array([r.stress for r in recs])
        largest = np.abs(sig).max(axis=(1, 2))  # the tolerance is relative to the largest stress
        assert np.all(np.abs(sig[:, 0, 0] - 17.25e3) <= 1e-6 * largest)
        assert np.all(np.abs(sig[:, 0, 1]) <= 1e-6 * largest)
        ratio = np.array([r.stress_ratio for r in recs])
        assert np.all(np.diff(ratio) > 0) and abs(ratio[-1] - 1.8) <= 1e-6 * 1.8  # landed on the limit
        out[method] = (ratio, np.array([r.strain[1, 1] for r in recs]), recs)
    ratio, strain, recs = out["simulation"]
    # friction is mobilised: the sliding fraction of the first increment is small, that
    # of the second half of the path large (its state-to-state value, about 0.08-0.2
    # there, depends on which of the equilibria the iterations reach)
    sliding = np.array([r.sliding_fraction for r in recs])
    assert sliding[0] < 0.05 and np.median(sliding[len(sliding) // 2:]) > 0.10
    us_ratio, us_strain, _ = out["uniform-strain"]
    levels = np.linspace(1.1, 1.8, 8)
    assert np.all(np.interp(levels, us_ratio, us_strain) < np.interp(levels, ratio, strain))


@pytest.mark.slow
def test_frictional_biaxial_failure_is_a_property_of_the_packing():
    """Stress-controlled to failure: the path ends with 'failure at stress ratio X',
    X being the peak of the recorded curve, every recorded state in equilibrium; and the
    peak does not depend on the increment size (1/10 and 1/20 of the confinement give
    peaks within 5 % of each other)."""
    from granmech.runs.loading import CompressionPath, run_path

    law = HertzMindlin(2.1e9, 0.1, 15.0)
    res = generate_packing(40, 2, make_radii(40, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=1)
    peaks = []
    for increment in (1725.0, 862.5):
        ss = start_state(res.packing, res.contacts, res.state)
        _, ds, recs = run_path(IncrementSolver(law, "simulation"), ss,
                               CompressionPath(17.25e3, control="stress", increment=increment, max_increments=300))
        assert ds.status.startswith("failure at stress ratio"), ds.status
        peak = max(r.stress_ratio for r in recs)
        assert float(ds.status.split()[4].rstrip(":")) == pytest.approx(peak, rel=1e-3)
        assert all(r.converged and r.residual <= 1e-6 for r in recs)
        assert 1.5 < peak < 4.0
        peaks.append(peak)
    assert abs(peaks[0] - peaks[1]) <= 0.05 * peaks[1]


@pytest.mark.parametrize("method", ["simulation", "uniform-strain"])
def test_bonded_load_unload_returns_to_start(bonded_2d, method):
    """Linear bonded contacts, small increments: unloading retraces loading."""
    pk, cs, st = bonded_2d
    solver = IncrementSolver(BONDED, method, tolerance=1e-10)
    ss0 = start_state(pk, cs, st)
    ss = ss0
    peak_strain, peak_move = 0.0, 0.0
    for sign in (+1, -1):
        for _ in range(5):
            ss, rec = solver.step(ss, Control.stress_path(2, {"yy": sign * 50.0}))
            assert rec.converged, rec.message
            peak_strain = max(peak_strain, np.abs(ss.strain).max())
            peak_move = max(peak_move, np.abs(ss.packing.positions - ss0.packing.positions).max())
    # one increment at constant load re-establishes equilibrium on the updated geometry
    # (the geometric effect of the initial contact forces lags one increment behind)
    ss, rec = solver.step(ss, Control.stress_path(2, {}))
    assert rec.converged
    scale = np.abs(ss0.stress).max()
    assert peak_strain > 1e-5
    assert np.abs(ss.stress - ss0.stress).max() <= 1e-8 * scale
    assert np.abs(ss.strain).max() <= 1e-3 * peak_strain
    assert np.abs(ss.packing.positions - ss0.packing.positions).max() <= 1e-3 * peak_move


@pytest.mark.parametrize("springs", [False, True], ids=["plain", "rotational-springs"])
def test_resume_gives_the_same_result(tmp_path, bonded_2d, springs):
    from granmech.io import write_packing
    from granmech.runs.config import config_from_dict
    from granmech.runs.runner import run

    pk, cs, st = bonded_2d
    write_packing(str(tmp_path / "p.npz"), pk, cs, st)
    raw = {"packing": {"file": "p.npz"}, "law": {"name": "bonded", "kn": 1.75e6, "ks": 8.8e5},
           "loading": {"confinement": 17250.0, "increment": 3000.0, "max_stress_ratio": 10.0, "max_increments": 8},
           "solver": {"methods": ["simulation"]}, "output": {"folder": "full"}}
    if springs:  # the couples are part of the state a resume must restore
        raw["rotational"] = {"rolling": 0.1 * 1.75e6 * float(np.mean(pk.radii)) ** 2}
    run(config_from_dict(raw, str(tmp_path)))
    # interrupted run: Ctrl-C while the 4th increment is being written
    import granmech.runs.writer as runs_module

    original = runs_module.Writer.__call__

    def interrupting(self, ss, rec, ds):
        if ds.index == 4:
            raise KeyboardInterrupt
        original(self, ss, rec, ds)

    raw_b = dict(raw, output={"folder": "part"})
    runs_module.Writer.__call__ = interrupting
    try:
        with pytest.raises(KeyboardInterrupt):
            run(config_from_dict(raw_b, str(tmp_path)))
    finally:
        runs_module.Writer.__call__ = original
    assert sorted(os.listdir(tmp_path / "part" / "simulation" / "increments"))[-1] == "00003.npz"
    run(config_from_dict(raw_b, str(tmp_path)), resume=True)

    def rows(folder):
        with open(tmp_path / folder / "simulation" / "history.csv", newline="") as fh:
            return list(csv.DictReader(fh))

    full, part = rows("full"), rows("part")
    assert len(full) == len(part) == 8
    for a, b in zip(full, part):
        assert a == b
    # resuming a finished run changes nothing
    statuses = run(config_from_dict(raw, str(tmp_path)), resume=True)
    assert rows("full") == full
    assert statuses["simulation"].startswith("stopped") or "reached" in statuses["simulation"]
    za = np.load(tmp_path / "full" / "simulation" / "increments" / "00008.npz")
    zb = np.load(tmp_path / "part" / "simulation" / "increments" / "00008.npz")
    assert np.array_equal(za["positions"], zb["positions"])
    assert np.array_equal(za["tangential_force"], zb["tangential_force"])
    if springs:
        assert np.abs(za["moment"]).max() > 0 and np.array_equal(za["moment"], zb["moment"])
    else:
        assert "moment" not in za.files


# ---------------------------------------------------------------- validation
def test_yade_moduli_within_two_percent():
    """Simulation-method moduli of the YADE packing vs YADE's own strain probes."""
    pf = read_packing(str(DATA / "yade_N100_13digits.spheres"))
    law = HertzMindlin(29e9, 0.2, 15.0)
    pk, cs, st = _setup(pf.packing, law)
    sim = simulation_moduli(pk, cs, st, law)
    with open(DATA / "yade_N100_probes.csv", newline="") as fh:
        probes = {r["probe"]: float(r["modulus_Pa"]) for r in csv.DictReader(fh)}
    for key, ref in probes.items():
        assert abs(sim.moduli[key] / ref - 1) <= 0.02, (key, sim.moduli[key], ref)
    # the uniform strain moduli are upper bounds, well above
    us = uniform_strain_moduli(pk, cs, st, law)
    assert all(us.moduli[k] > 1.1 * probes[k] for k in probes)


@pytest.mark.slow
def test_yade_triaxial_passes_its_peak_in_equilibrium():
    """The YADE packing's triaxial test (lateral 69 kPa held, axial strain control)
    through its first peak: the confinement removes YADE's shear stresses (4 % of the
    pressure: its controller holds the normal stresses only), every increment is in
    equilibrium with the lateral and shear stresses held, and the stress ratio peaks
    near 2.07 and softens after it (the README's run continues to 5 %)."""
    from granmech.runs.loading import CompressionPath, run_path

    pf = read_packing(str(DATA / "yade_N100_13digits.spheres"))
    law = HertzMindlin(29e9, 0.2, 15.0)
    pk, cs, st = _setup(pf.packing, law)
    ss = start_state(pk, cs, st)
    p = 69e3
    assert np.abs(ss.stress - np.diag(np.diag(ss.stress))).max() > 0.02 * p  # YADE's shear stress
    path = CompressionPath(p, control="strain", increment=5e-4, max_axial_strain=0.0014, initial_fraction=0.01,
                           min_fraction=1e-3)
    phases, states = [], []
    _, ds, recs = run_path(IncrementSolver(law, "simulation", tolerance=1e-6), ss, path,
                           on_increment=lambda s, r, d: (phases.append(d.phase), states.append(s)))
    assert ds.status.startswith("reached axial strain"), ds.status
    n_conf = phases.count("confinement")
    assert np.abs(states[n_conf - 1].stress - p * np.eye(3)).max() <= 1e-6 * p
    comp = recs[n_conf:]
    for rec in comp:
        assert rec.converged and rec.residual <= 1e-6
        held = rec.stress - np.diag([p, p, rec.stress[2, 2]])
        assert np.abs(held).max() <= 1e-6 * rec.stress[2, 2]
    assert np.all(np.diff([r.strain[2, 2] for r in comp]) > 0)
    ratio = np.array([r.stress_ratio for r in comp])
    k = int(ratio.argmax())
    assert 1.9 <= ratio[k] <= 2.3 and k < len(ratio) - 1
    assert ratio[-1] < ratio[k] - 0.005


@pytest.mark.parametrize("method", ["simulation", "uniform-strain"])
def test_compression_holds_the_other_stresses_at_their_absolute_targets(method):
    """During compression the lateral and shear stresses are held at the confinement and
    at zero, not at whatever the last increment left (its end configuration's stress
    differs from the target it balanced by O(strain increment x stress), which would
    add up along a path): one increment from the raw YADE state (shear stresses of
    2.8 kPa, normal ones 0.4 % off) lands on the targets."""
    from granmech.runs.loading import CompressionPath, DriverState, run_path

    pf = read_packing(str(DATA / "yade_N100_13digits.spheres"))
    law = HertzMindlin(29e9, 0.2, 15.0)
    ss = start_state(*_setup(pf.packing, law))
    p = 69e3
    assert np.abs(ss.stress - p * np.eye(3)).max() > 2000.0
    path = CompressionPath(p, control="strain", increment=2e-6, max_increments=1)
    _, ds, recs = run_path(IncrementSolver(law, method), ss, path, DriverState(phase="compression"))
    (rec,) = recs
    assert rec.converged and ds.status.startswith("stopped")
    assert rec.strain[2, 2] == pytest.approx(2e-6, rel=1e-9)
    held = rec.stress - np.diag([p, p, rec.stress[2, 2]])
    assert np.abs(held).max() <= 1e-6 * rec.stress[2, 2]


def _finite_specimen(seed=2):
    """A disk specimen cut from a periodic bonded packing, trimmed of particles with
    fewer than 3 contacts (which could not be held by their contacts)."""
    from granmech.packing import Packing

    res = generate_packing(300, 2, make_radii(300, 2, 0.0127, 1 / 1.4, 0.5), BONDED, 17.25e3, seed=seed)
    pk = res.packing
    centre = pk.cell.sum(axis=1) / 2
    keep = np.linalg.norm(pk.positions - centre, axis=1) < 0.4 * np.abs(np.diag(pk.cell)).min()
    while True:
        pos, rad = pk.positions[keep], pk.radii[keep]
        lo, hi = (pos - rad[:, None]).min(0), (pos + rad[:, None]).max(0)
        fin = Packing.create(pos, rad, np.diag(hi - lo) * 1.001, periodic=False, origin=lo - 5e-4 * (hi - lo))
        cs = detect_contacts(fin)
        counts = cs.contact_counts()
        if counts.min() >= 3:
            return fin, cs, BONDED.initial_state(cs, fin.radii)
        idx = np.flatnonzero(keep)
        keep[idx[counts < 3]] = False


def test_finite_specimen_boundary_forces_carry_the_applied_stress():
    """Non-periodic specimen (Eqs. 32-33): external forces on the hull particles, none on
    the others; at equilibrium the Eq. 13 stress over the hull volume is the applied
    stress, every particle is balanced, and compression shortens the loaded axis."""
    from granmech.mechanics.assembly import particle_loads
    from granmech.mechanics.system import boundary_areas

    fin, cs, st = _finite_specimen()
    solver = IncrementSolver(BONDED, "simulation", tolerance=1e-9)
    ss = start_state(fin, cs, st)
    target = 17.25e3
    ctl = Control.stress_path(2, {"xx": target - ss.stress[0, 0], "yy": target - ss.stress[1, 1],
                                  "xy": -0.5 * (ss.stress[0, 1] + ss.stress[1, 0])})
    ss, rec = solver.step(ss, ctl)
    assert rec.converged, rec.message
    assert np.abs(rec.stress - target * np.eye(2)).max() <= 1e-8 * target
    strains = []
    for _ in range(2):
        ss, rec = solver.step(ss, Control.stress_path(2, {"yy": 1000.0}))
        assert rec.converged, rec.message
        strains.append(rec.strain.copy())
    assert rec.stress[1, 1] == pytest.approx(target + 2000.0, rel=1e-8)
    assert strains[1][1, 1] - strains[0][1, 1] > 0  # axial shortening (compression positive)
    assert strains[1][0, 0] - strains[0][0, 0] < 0  # lateral extension
    # equilibrium of every particle with the external forces (on the start geometry
    # of the last increment the solver balanced; re-evaluated here on the new one)
    areas, _ = boundary_areas(ss.packing.positions)
    force, moment = particle_loads(ss.contacts, ss.contact_state.forces(ss.contacts.normal))
    external = -areas @ rec.stress
    fmean = np.abs(ss.contact_state.normal_force).mean()
    assert np.abs(force + external).max() <= 1e-2 * fmean  # O(strain increment) geometric lag
    assert np.count_nonzero(np.abs(areas).sum(axis=1)) < fin.n_particles  # interior particles unloaded


@pytest.mark.parametrize("patch, key", [
    ({"loading": {"confinement": 1.0, "increment": -5.0}}, "loading.increment"),
    ({"loading": {"confinement": 1.0, "increment": 5.0, "max_strain": 3}}, "loading.max_strain"),
    ({"law": {"name": "elastic"}}, "law.name"),
    ({"solver": {"methods": ["dem"]}}, "solver.methods"),
    ({"output": {}}, "output.folder"),
    ({"packing": {"file": "missing.npz"}}, "packing.file"),
    ({"rotational": {"rolling": -1.0}}, "rotational.rolling"),
    ({"rotational": {"spin": 1.0}}, "rotational.spin"),
])
def test_bad_configs_name_the_key(tmp_path, capsys, patch, key):
    """A bad config gets one line naming the key and exit status 2, before any work."""
    from granmech.cli import main

    base = {"packing": {"preset": "A"}, "law": {"name": "bonded", "kn": 1.75e6, "ks": 8.8e5},
            "loading": {"confinement": 17250.0, "increment": 1000.0}, "output": {"folder": "out"}}
    for section, value in patch.items():
        base[section] = value

    def toml(d):
        lines = []
        for section, values in d.items():
            lines.append(f"[{section}]")
            for k, v in values.items():
                lines.append(f"{k} = {v!r}".replace("'", '"') if not isinstance(v, bool) else f"{k} = {str(v).lower()}")
        return "\n".join(lines) + "\n"

    path = tmp_path / "c.toml"
    path.write_text(toml(base))
    rc = main(["run", str(path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("granmech: error: config:") and key in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_rotational_springs_stiffen_the_relaxed_moduli_towards_uniform_strain(bonded_2d):
    """Eqs. 5-6: rolling springs resist the particle rotations the simulation relaxes, so
    C_relaxed grows monotonically with G_r and stays below the uniform-strain C (which
    they do not change: Eq. 2 gives no relative rotation under uniform rotation)."""
    from granmech.laws import RotationalSprings

    pk, cs, st = bonded_2d
    us = uniform_strain_moduli(pk, cs, st, BONDED).voigt
    r2 = float(np.mean(pk.radii)) ** 2
    previous = simulation_moduli(pk, cs, st, BONDED).voigt
    for g in (0.01, 0.1, 1.0):
        springs = RotationalSprings(rolling=g * BONDED.kn * r2)
        now = simulation_moduli(pk, cs, st, BONDED, rotational=springs).voigt
        scale = np.abs(us).max()
        assert np.linalg.eigvalsh(now - previous).min() >= -1e-9 * scale
        assert np.linalg.eigvalsh(us - now).min() >= -1e-9 * scale
        assert np.abs(now - previous).max() > 1e-6 * scale
        previous = now


@pytest.mark.parametrize("which", ["bonded_2d", "bonded_3d"])
def test_rotational_springs_in_loading_follow_their_moduli(which, request):
    """Incremental loading with rotational springs (Eqs. 5-6): the strain of a small
    stress increment is that of the relaxed moduli with the same springs (not of those
    without), every couple is G times the accumulated relative rotation (Eq. 2), and
    unloading returns the couples to zero."""
    from granmech.laws import RotationalSprings

    pk, cs, st = request.getfixturevalue(which)
    d = pk.dim
    r2 = float(np.mean(pk.radii)) ** 2
    springs = RotationalSprings(torsional=0.2 * BONDED.kn * r2, rolling=0.5 * BONDED.kn * r2)
    solver = IncrementSolver(BONDED, "simulation", tolerance=1e-10, rotational=springs)
    ss0 = start_state(pk, cs, st)
    label = "yy" if d == 2 else "zz"
    dsig = 1e-4 * np.abs(ss0.stress).max()
    # first balance the generated packing at its own stress (its residual imbalance is
    # removed with the springs on), then load and unload from there
    hold = Control.stress_path(d, {})
    ss_a, rec = solver.step(ss0, hold)
    assert rec.converged, rec.message
    ss1, rec = solver.step(ss_a, Control.stress_path(d, {label: dsig}))
    assert rec.converged, rec.message
    with_springs = simulation_moduli(pk, cs, st, BONDED, rotational=springs).voigt
    without = simulation_moduli(pk, cs, st, BONDED).voigt
    load = np.zeros(len(with_springs))
    load[d - 1] = dsig
    # compression-positive strain of Eq. 13's sign convention: d eps = C^-1 d sigma
    expected = np.linalg.solve(with_springs, load)[d - 1]
    other = np.linalg.solve(without, load)[d - 1]
    got = ss1.strain[d - 1, d - 1] - ss_a.strain[d - 1, d - 1]
    assert abs(got - expected) <= 1e-6 * abs(expected)
    assert abs(other - expected) > 1e-3 * abs(expected)  # the springs matter here
    # couples: G (w_i - w_j) of the accumulated rotations
    g = springs.matrices(ss1.contacts.normal)
    rel = ss1.rotation[cs.i] - ss1.rotation[cs.j]
    couples = ss1.contact_state.moment
    assert np.abs(couples).max() > 0
    assert np.abs(couples - np.einsum("crs,cs->cr", g, rel)).max() <= 1e-6 * np.abs(couples).max()
    ss2, rec = solver.step(ss1, Control.stress_path(d, {label: -dsig}))
    assert rec.converged
    ss2, rec = solver.step(ss2, hold)  # the geometric lag of one increment (see load-unload)
    assert rec.converged
    moved = np.abs(couples - ss_a.contact_state.moment).max()
    assert moved > 0
    assert np.abs(ss2.contact_state.moment - ss_a.contact_state.moment).max() <= 1e-3 * moved


@pytest.mark.slow
def test_rolling_springs_raise_the_frictional_peak():
    """Rolling resistance (Eq. 5-6 springs on frictional contacts) blocks the particle
    rolling by which a frictional disk assembly fails, so the peak stress ratio of
    the stress-controlled biaxial test rises (2.58 -> 4.92 on this packing), every
    increment still in equilibrium with the couples in the moment balance."""
    from granmech.laws import RotationalSprings
    from granmech.runs.loading import CompressionPath, run_path

    law = HertzMindlin(2.1e9, 0.1, 15.0)
    res = generate_packing(40, 2, make_radii(40, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=1)
    kn = float(np.median(law.stiffness(res.state, res.contacts, res.packing.radii)[0]))
    r2 = float(np.mean(res.packing.radii)) ** 2
    peaks = []
    for springs in (None, RotationalSprings(rolling=0.05 * kn * r2)):
        ss = start_state(res.packing, res.contacts, res.state)
        _, ds, recs = run_path(IncrementSolver(law, "simulation", rotational=springs), ss,
                               CompressionPath(17.25e3, control="stress", increment=862.5, max_increments=300))
        assert ds.status.startswith("failure at stress ratio"), ds.status
        assert all(r.converged and r.residual <= 1e-6 for r in recs)
        peaks.append(max(r.stress_ratio for r in recs))
    assert peaks[1] > 1.3 * peaks[0]


def test_vtk_series_holds_the_particles_contacts_and_stresses(tmp_path, bonded_2d):
    """The ParaView files parse, hold every particle and contact, and their particle
    stresses (Eq. 20) average to the run's stress (Eq. 21)."""
    import xml.etree.ElementTree as ET

    from granmech.io import write_packing
    from granmech.runs.config import config_from_dict
    from granmech.runs.runner import run

    pk, cs, st = bonded_2d
    write_packing(str(tmp_path / "p.npz"), pk, cs, st)
    raw = {"packing": {"file": "p.npz"}, "law": {"name": "bonded", "kn": 1.75e6, "ks": 8.8e5},
           "loading": {"confinement": 17250.0, "increment": 2000.0, "max_increments": 2},
           "solver": {"methods": ["simulation"]}, "output": {"folder": "out", "vtk": True}}
    run(config_from_dict(raw, str(tmp_path)))
    vdir = tmp_path / "out" / "simulation" / "vtk"
    series = ET.parse(vdir / "particles.pvd").getroot()
    files = [d.attrib["file"] for d in series.iter("DataSet")]
    assert files == ["particles_00001.vtp", "particles_00002.vtp"]
    piece = ET.parse(vdir / files[-1]).getroot().find("PolyData/Piece")
    assert int(piece.attrib["NumberOfPoints"]) == pk.n_particles
    arrays = {a.attrib["Name"]: np.array(a.text.split(), dtype=float) for a in piece.iter("DataArray")}
    radius = arrays["radius"]
    np.testing.assert_allclose(np.sort(radius), np.sort(pk.radii), rtol=1e-8)
    sig = arrays["stress"].reshape(-1, 3, 3)[:, :2, :2]
    last = np.load(tmp_path / "out" / "simulation" / "increments" / "00002.npz")
    volume = abs(np.linalg.det(last["cell"]))
    void = volume / np.sum(np.pi * last["radii"] ** 2) - 1
    mean = np.einsum("n,nij->ij", np.pi * radius**2 * (1 + void), sig) / volume
    stress_now = last["stress"]
    # the files show the updated configuration; the recorded stress is the increment's
    # small-strain one: they differ by O(sigma/E x strain increment), here ~1.5e-3
    assert np.abs(mean - stress_now).max() <= 5e-3 * np.abs(stress_now).max()
    contacts = ET.parse(vdir / "contacts_00002.vtp").getroot().find("PolyData/Piece")
    assert int(contacts.attrib["NumberOfLines"]) == len(last["contact_i"])


def test_conjugate_gradient_backend_matches_the_direct_solver(bonded_2d):
    """The factorization-free backend (for systems too large for a direct fill) gives the
    same increment as the Cholesky one."""
    pk, cs, st = bonded_2d
    ss = start_state(pk, cs, st)
    ctl = Control.stress_path(2, {"yy": 500.0})
    direct, rec_d = IncrementSolver(BONDED, "simulation", tolerance=1e-9).step(ss, ctl)
    iterative, rec_i = IncrementSolver(BONDED, "simulation", tolerance=1e-9, backend="cg").step(ss, ctl)
    assert rec_d.converged and rec_i.converged
    scale = np.abs(direct.packing.positions - pk.positions).max()
    assert np.abs(iterative.packing.positions - direct.packing.positions).max() <= 1e-6 * scale
    assert np.abs(iterative.strain - direct.strain).max() <= 1e-6 * np.abs(direct.strain).max()


def test_line_search_finds_the_minimum_behind_a_closing_gap(monkeypatch):
    """A gap that closes along the step: the energy's derivative is -1 up to t = 0.3,
    then rises with a slope of 1e6 (a stiff contact regained).  The line search must
    return a point where |phi'| <= 1/4 |phi'(0)| (the root lies within 1e-6 of the
    kink), and it does within its 40 evaluations; with the interpolated points not
    kept off the ends of the bracket (the guard set to 0) regula falsi crowds one end
    and ends at a point short of the kink instead."""
    import types

    import granmech.engines.newton as newton

    kink, slope = 0.3, 1e6

    def derivative(t):
        return -1.0 + slope * max(t - kink, 0.0)

    def search():
        calls = []

        def evaluate(q_t, e_t, free_q, cap=None):
            calls.append(q_t[0])
            return types.SimpleNamespace(r_q=np.array([-derivative(q_t[0])]), r_e=np.zeros(0))

        cur = types.SimpleNamespace(r_q=np.array([1.0]), r_e=np.zeros(0))
        found = IncrementSolver._line_search(evaluate, np.zeros(1), np.zeros(0), np.array([0]), np.zeros(0, bool),
                                             np.array([1.0]), np.zeros(0), cur, None, np.inf, np.inf,
                                             np.array([True]))
        return found[0], len(calls)

    t, evaluations = search()
    assert abs(derivative(t)) <= 0.25 and evaluations < 40
    assert kink < t < kink + 1.25 / slope
    monkeypatch.setattr(newton, "LS_GUARD", 0.0)
    t_plain, evaluations_plain = search()
    assert evaluations_plain == 40 and abs(derivative(t_plain)) > 0.25
