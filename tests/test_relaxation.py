"""The relaxation engine beside Newton (issue 13): same laws, same paths, relaxed states."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numba import njit

from granmech.contacts import ContactSet, detect_contacts
from granmech.generation.compaction import generate_packing, make_radii
from granmech.io import read_packing
from granmech.laws import HertzMindlin, LinearBonded, kernels
from granmech.laws.base import ContactState
from granmech.runs.loading import CompressionPath, run_path
from granmech.engines import relaxation_forces
from granmech.engines.relaxation import RelaxationSolver
from granmech.engines.newton import IncrementSolver
from granmech.mechanics.system import Control, start_state

from test_simulation import DATA, bonded_2d  # noqa: F401  (a fixture)

BONDED = LinearBonded(1.75e6, 8.8e5)
GLASS = HertzMindlin(29e9, 0.2, 15.0)


@pytest.fixture(scope="module")
def bonded_disks(bonded_2d):  # noqa: F811  (test_simulation's fixture, imported)
    """90 bonded two-size disks at 17.25 kPa (test_simulation's packing)."""
    return bonded_2d


@pytest.fixture(scope="module")
def yade_state():
    pf = read_packing(str(DATA / "yade_N100_13digits.spheres"))
    cs = detect_contacts(pf.packing)
    return start_state(pf.packing, cs, GLASS.initial_state(cs, pf.packing.radii))


@pytest.fixture(scope="module")
def yade_confined(yade_state):
    """The YADE packing relaxed to the isotropic 69 kPa, then 2e-4 of axial strain (tangential forces)."""
    eng = RelaxationSolver(GLASS)
    ss, ds, _ = run_path(eng, yade_state, CompressionPath(69e3, control="strain", increment=1e-4,
                                                          max_axial_strain=2e-4))
    assert ds.status.startswith("reached axial strain")
    return ss


# ----------------------------------------------------------------------------- the law
@njit
def _one_by_one(kind, p, overlap0, fs0, sliding0, r, dn, dt, ft0, pieces=False):
    """The kernel's update, contact by contact; with ``pieces`` as the relaxation loop
    composes it: the span's k_t from its start, the trial carried, Coulomb's return."""
    c, d = dt.shape
    fn, ft = np.empty(c), np.empty((c, d))
    sliding, lost = np.zeros(c, dtype=np.bool_), np.zeros(c, dtype=np.bool_)
    for k in range(c):
        fn0 = kernels.normal_force(kind, p, overlap0[k], r[k]) if kind != kernels.BONDED else 0.0
        if not pieces:
            fn[k], sliding[k], lost[k] = relaxation_forces.update_contact(kind, p, overlap0[k], fn0, fs0[k], sliding0[k],
                                                                   r[k], overlap0[k] + dn[k], dt[k], ft0[k], np.nan,
                                                                   ft[k])
            continue
        kt = kernels.increment_shear_stiffness(kind, p, overlap0[k], fn0, fs0[k], sliding0[k], r[k])
        for a in range(d):
            ft[k, a] = ft0[k, a] + kt * dt[k, a]
        f = kernels.normal_force(kind, p, overlap0[k] + dn[k], r[k])
        fn[k], sliding[k], lost[k] = kernels.coulomb_return(kind, p, f, ft[k], np.nan)
    return fn, ft, sliding, lost


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("law", [GLASS, HertzMindlin(2.1e9, 0.1, 15.0, tangential="no-slip"), BONDED],
                         ids=["mindlin", "no-slip", "bonded"])
def test_both_engines_get_bit_identical_forces_from_one_state_and_approach(dim, law):
    """Newton's law update (the laws' array method) and the relaxation engine's step
    loop call one compiled kernel: from the same contact state and approach increment
    the forces agree bit for bit -- sticking, sliding and separating contacts alike."""
    assert relaxation_forces.update_contact is kernels.update_contact
    rng = np.random.default_rng(dim)
    c = 400
    radii = rng.uniform(2e-4, 4e-4, 2 * c)
    i, j = np.arange(c), np.arange(c, 2 * c)
    normal = rng.normal(size=(c, dim))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    overlap = rng.uniform(0, 2e-6, c)
    dist = radii[i] + radii[j] - overlap
    cs = ContactSet(i, j, np.zeros((c, dim), dtype=np.int64), normal * dist[:, None], normal, overlap,
                    radii[i] - overlap / 2, radii[j] - overlap / 2, 2 * c)
    st0 = law.initial_state(cs, radii)
    ft = rng.normal(size=(c, dim))
    ft -= np.sum(ft * normal, axis=1)[:, None] * normal
    ft *= (0.2 * st0.normal_force / np.linalg.norm(ft, axis=1))[:, None]
    state = ContactState(st0.normal_force, ft, rng.random(c) < 0.2, np.zeros(c, dtype=bool))
    approach = rng.normal(scale=1e-6, size=(c, dim))
    newton = law.update(state, cs, radii, approach)
    kind, p = law.kernel_parameters(dim)
    dn = np.sum(approach * normal, axis=1)
    dt = approach - dn[:, None] * normal
    r = 2 * radii[i] * radii[j] / (radii[i] + radii[j])
    fn, ft1, sliding, lost = _one_by_one(kind, p, overlap, np.linalg.norm(ft, axis=1), state.sliding, r, dn, dt, ft)
    assert np.array_equal(newton.normal_force, fn) and np.array_equal(newton.tangential_force, ft1)
    assert np.array_equal(newton.sliding, sliding) and np.array_equal(newton.lost, lost)
    # the relaxation loop composes the same pieces (k_t of the span, trial, return): same bits
    pieces = _one_by_one(kind, p, overlap, np.linalg.norm(ft, axis=1), state.sliding, r, dn, dt, ft, True)
    for got, want in zip(pieces, (fn, ft1, sliding, lost)):
        assert np.array_equal(got, want)
    if law is not BONDED:  # the draw covers every branch of the law
        assert newton.sliding.any() and (~newton.sliding & ~newton.lost).any() and newton.lost.any()


@njit
def _cube_roots(x):
    out = np.empty_like(x)
    for k in range(x.shape[0]):
        out[k] = kernels.cbrt(x[k])
    return out


def test_the_kernels_cube_root_is_within_3_ulp_and_exact_on_cubes():
    """kernels.cbrt (the Mindlin reduction's cube root, Eq. 29) against NumPy's: within
    3 units in the last place over 400 decades, exact on the cubes of 1..9999, and
    NumPy's own value at 0, outside [1e-200, 1e200], inf and nan."""
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.random(200_000), 10.0 ** rng.uniform(-200, 200, 200_000), [1.0, 0.125, 1e-17]])
    got, ref = _cube_roots(x), np.cbrt(x)
    assert (np.abs(got - ref) / np.spacing(ref)).max() <= 3.0
    assert np.mean(got == ref) > 0.3  # most are the correctly rounded root
    cubes = np.arange(1.0, 10000.0)
    assert np.array_equal(_cube_roots(cubes**3), cubes)
    edge = np.array([0.0, 1e-250, 1e250, np.inf, np.nan])
    assert np.array_equal(_cube_roots(edge), np.cbrt(edge), equal_nan=True)


@njit
def _start_stiffness(kind, p, overlap, r):
    out = np.empty_like(overlap)
    for k in range(overlap.shape[0]):
        out[k] = kernels.start_normal_stiffness(kind, p, overlap[k], kernels.normal_force(kind, p, overlap[k], r[k]),
                                                r[k])
    return out


def test_start_stiffness_in_the_overlap_is_eq_28():
    """The kernels' start stiffness of a sphere contact, E* sqrt(2 r delta), is Eq. 28's
    C1 f_n^(1/3) of the same contact (to round-off), and zero for no overlap."""
    rng = np.random.default_rng(4)
    r = rng.uniform(1e-4, 1e-3, 1000)
    overlap = np.concatenate([rng.uniform(0, 1e-5, 998), [0.0, -1e-7]])
    kind, p = GLASS.kernel_parameters(3)
    fn = GLASS.normal_force(np.maximum(overlap, 0), r, 3)
    np.testing.assert_allclose(_start_stiffness(kind, p, overlap, r), GLASS.normal_stiffness(fn, r, 3),
                               rtol=1e-14, atol=0)
    assert np.all(_start_stiffness(kind, p, overlap, r)[-2:] == 0.0)


def test_no_slip_variant_keeps_the_mindlin_stiffness_up_to_the_coulomb_limit():
    """``tangential = "no-slip"``: k_t = C2 k_n whatever f_s/f_n (explicit DEM codes);
    the paper's Eq. 29 reduces it, to zero at the Coulomb limit."""
    no_slip = HertzMindlin(29e9, 0.2, 15.0, tangential="no-slip")
    kn, fn = np.array([1e6, 1e6]), np.array([1.0, 1.0])
    fs = np.array([0.0, 0.99 * GLASS.friction_coefficient])
    assert np.allclose(no_slip.tangential_stiffness(kn, fn, fs, 3), GLASS.stiffness_ratio * kn, rtol=1e-15)
    reduced = GLASS.tangential_stiffness(kn, fn, fs, 3)
    assert reduced[0] == pytest.approx(GLASS.stiffness_ratio * 1e6) and reduced[1] < 0.25 * reduced[0]
    with pytest.raises(Exception, match="tangential"):
        HertzMindlin(29e9, 0.2, 15.0, tangential="slip")


# ----------------------------------------------------------------------------- integrator
def test_free_vibration_conserves_energy(bonded_disks):
    """Damping off, cell held: the total energy of a bonded packing set vibrating stays
    within 1e-4 of its vibration energy over 1e4 steps, and does not drift."""
    pk, cs, st = bonded_disks
    ss = start_state(pk, cs, st)
    eng = RelaxationSolver(BONDED, damping=0.0, mass_scale=1e4)
    rng = np.random.default_rng(0)
    mass, _ = eng._masses(pk, cs.i, cs.j, cs.shift, st.normal_force, st.tangential_force,
                          np.ones(cs.n_contacts, dtype=bool))
    v = rng.normal(size=pk.positions.shape) * (1e-4 * float(np.mean(cs.overlap)) / 1e2)
    energy = eng.free_vibration(ss, v, 10_000)
    total = energy.sum(axis=1)
    kinetic0 = energy[0, 0]
    assert kinetic0 > 0 and energy[:, 0].min() < 0.5 * kinetic0  # it vibrates: energy goes back and forth
    assert np.abs(total - total[0]).max() <= 1e-4 * kinetic0
    slope = np.polyfit(np.arange(len(total)), total, 1)[0]
    assert abs(slope) * len(total) <= 1e-5 * kinetic0


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_rotation_changes_no_contact_force(dim, bonded_disks, yade_confined):
    """Objectivity: the packing and its cell turned rigidly by 60 degrees (in 600 steps,
    each particle turning with it) keep every normal force and the magnitude of every
    tangential force, and the tangential forces turn with the packing."""
    if dim == 2:
        law = HertzMindlin(2.1e9, 0.1, 15.0)
        pk, cs, _ = bonded_disks
        eng = RelaxationSolver(law)
        ss = start_state(pk, cs, law.initial_state(cs, pk.radii))
        ss, _ = eng.step(ss, Control.mixed(2, {"xx": 0.0, "xy": 0.0}, {"yy": 2e-4}))
        axis = np.array([1.0])
    else:
        law, ss, eng = GLASS, yade_confined, RelaxationSolver(GLASS)
        axis = np.array([1.0, 2.0, 2.0]) / 3.0
    pk = ss.packing
    i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt = eng._pairs(pk, None, eng._history_of(ss),
                                                                                2.6 * pk.radii.max())
    assert np.abs(ft[active]).max() > 1e-3 * fn[active].max()
    fn0, ft0 = fn.copy(), ft.copy()
    kind, p = law.kernel_parameters(dim)
    steps, angle = 600, np.pi / 3
    step_angle = angle / steps

    def rotation(phi):
        if dim == 2:
            return np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + np.sin(phi) * k + (1 - np.cos(phi)) * k @ k

    n = pk.n_particles
    rot = 1 if dim == 2 else 3
    force, torque, sig = np.zeros((n, dim)), np.zeros((n, rot)), np.zeros((dim, dim))
    dtheta = np.tile(axis * step_angle, (n, 1))
    turn = np.zeros((n, dim, dim))
    relaxation_forces._turns(dtheta, turn)
    work = np.zeros((6, dim))
    for k in range(1, steps + 1):
        q = rotation(k * step_angle)
        x = pk.positions @ q.T
        cell = q @ pk.cell
        relaxation_forces._forces(kind, p, x, pk.radii, cell, i, j, shift, False, active, ov_old, l_old, ft, fn, sliding,
                           dtheta, turn, force, torque, sig, work, trial, kt, False)
    q = rotation(angle)
    on = active.copy()
    assert np.allclose(fn[on], fn0[on], rtol=1e-9, atol=1e-12 * fn0.max())
    mag0 = np.linalg.norm(ft0[on], axis=1)
    assert np.allclose(np.linalg.norm(ft[on], axis=1), mag0, rtol=1e-8, atol=1e-12 * fn0.max())
    assert np.abs(ft[on] - ft0[on] @ q.T).max() <= 1e-6 * mag0.max()


# ----------------------------------------------------------------------------- paths
def test_polished_state_is_in_newton_equilibrium(yade_confined):
    """A relaxed state polished by Newton is in equilibrium to 1e-6 after at most 5
    Newton iterations (the relaxed state is close to it)."""
    eng = RelaxationSolver(GLASS, polish=True)
    ctl = Control.mixed(3, {"xx": 0.0, "yy": 0.0, "yz": 0.0, "zx": 0.0, "xy": 0.0}, {"zz": 1e-4})
    ss, rec = eng.step(yade_confined, ctl)
    assert rec.converged and rec.residual <= 1e-6 and 1 <= rec.polish_iterations <= 5
    assert rec.unbalanced_ratio <= 1e-4
    held = yade_confined.stress  # the control holds the lateral and shear stresses of the start
    assert np.abs(ss.stress[:2, :2] - held[:2, :2]).max() <= 1e-6 * ss.stress[2, 2]
    assert np.abs(ss.stress[:2, 2] - held[:2, 2]).max() <= 1e-6 * ss.stress[2, 2]


def test_bonded_biaxial_curve_equals_newton(bonded_disks):
    """Bonded disks, stress-controlled biaxial compression to a ratio of 4: the relaxed
    curve equals Newton's within 0.5 % of the axial strain at every stress level, with
    the lateral stress held to 1e-4 and every state relaxed to 1e-4.

    Newton with ``geometric=True``: the relaxation engine balances the forces on the
    deformed configuration (it has no small-strain switch), so its reference is the
    Newton increment that does too.  The paper's small-strain increments leave out the
    geometric stiffness of the contact forces (overlap/length ~ 1 % for these bonds):
    1.3 % less axial strain in the first increment."""
    pk, cs, st = bonded_disks
    path = CompressionPath(17.25e3, control="stress", increment=1725.0, max_stress_ratio=4.0)
    curves = []
    for solver in (IncrementSolver(BONDED, "simulation", geometric=True), RelaxationSolver(BONDED)):
        _, ds, recs = run_path(solver, start_state(pk, cs, st), path)
        assert ds.status.startswith("reached stress ratio")
        assert recs[-1].stress_ratio == pytest.approx(4.0, rel=1e-3)
        curves.append(np.array([[r.stress[1, 1], r.strain[1, 1]] for r in recs]))
        if isinstance(solver, RelaxationSolver):
            assert all(r.unbalanced_ratio <= 1e-4 for r in recs)
            assert all(abs(r.stress[0, 0] - 17.25e3) <= 1e-4 * 17.25e3 for r in recs)
    newton, relaxed = curves
    assert len(newton) == len(relaxed)
    assert np.allclose(relaxed[:, 0], newton[:, 0], rtol=1e-4)
    loaded = newton[:, 1] > 0
    assert np.all(np.abs(relaxed[loaded, 1] - newton[loaded, 1]) <= 5e-3 * newton[loaded, 1])


def test_an_increment_on_a_morton_renumbered_copy_is_the_same_increment(bonded_disks, yade_confined):
    """Large packings run each increment on a copy renumbered along a Morton curve
    (``spatial_order_from``): the renumbering is undone exactly.  Bonded disks (a linear
    system: round-off stays round-off) give the same state to 1e-9, in the packing's
    numbering, with the same contacts; the YADE packing (frictional) a state within the
    relaxation tolerance (its stick-slip amplifies the round-off of another summation
    order) with the same load-carrying contacts (those of round-off overlap come and go)."""
    from granmech.engines.relaxation import _morton_order

    pk, cs, st = bonded_disks
    for law, ss, control, tol in (
            (BONDED, start_state(pk, cs, st), Control.mixed(2, {"xx": 0.0, "xy": 0.0}, {"yy": 5e-4}), 1e-9),
            (GLASS, yade_confined, Control.mixed(3, {"xx": 0.0, "yy": 0.0, "yz": 0.0, "zx": 0.0, "xy": 0.0},
                                                 {"zz": 5e-4}), 3e-3)):
        perm = _morton_order(ss.packing)
        assert not np.array_equal(perm, np.arange(len(perm)))  # a renumbering indeed
        plain, rec_a = RelaxationSolver(law, spatial_order_from=10**9).step(ss, control)
        ordered, rec_b = RelaxationSolver(law, spatial_order_from=0).step(ss, control)
        assert rec_a.converged and rec_b.converged
        assert np.abs(plain.stress - ordered.stress).max() <= tol * np.abs(plain.stress).max()
        radius = float(ss.packing.radii.min())
        assert np.abs(plain.packing.positions - ordered.packing.positions).max() <= tol * radius
        assert np.abs(rec_a.displacement - rec_b.displacement).max() <= tol * radius
        a, b = plain.contacts, ordered.contacts
        if law is BONDED:
            assert np.array_equal(a.i, b.i) and np.array_equal(a.j, b.j) and np.array_equal(a.shift, b.shift)
            scale = float(np.abs(plain.contact_state.normal_force).max())
            for name in ("normal_force", "tangential_force"):
                assert (np.abs(getattr(plain.contact_state, name) - getattr(ordered.contact_state, name)).max()
                        <= tol * scale)
        else:  # the same contacts carry the load (more than 1 % of the mean normal force)
            keys = []
            for state, c in ((plain, a), (ordered, b)):
                f = state.contact_state.normal_force
                strong = f > 0.01 * f.mean()
                keys.append(set(zip(c.i[strong].tolist(), c.j[strong].tolist())))
            assert len(keys[0] ^ keys[1]) <= 0.01 * len(keys[0])


@pytest.mark.slow
def test_frictional_biaxial_follows_newton_and_fails_no_earlier():
    """Frictional disks under stress control: the relaxed curve is Newton's within 2 %
    of the axial strain up to a stress ratio of 1.9, and the path ends with 'failure at
    stress ratio X' as Newton's does.  On this 40-disk packing Newton gives up at 2.59
    ('no rearrangement found an equilibrium') where the relaxation goes on to 2.88
    through states that Newton itself can polish (a path of equilibria Newton's
    increments do not find); docs/conventions.md quotes both ("Two engines")."""
    law = HertzMindlin(2.1e9, 0.1, 15.0)
    res = generate_packing(40, 2, make_radii(40, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=1)
    path = CompressionPath(17.25e3, control="stress", increment=862.5, max_increments=300)
    out = []
    for solver in (IncrementSolver(law, "simulation"), RelaxationSolver(law)):
        _, ds, recs = run_path(solver, start_state(res.packing, res.contacts, res.state), path)
        assert ds.status.startswith("failure at stress ratio"), ds.status
        peak = float(ds.status.split()[4].rstrip(":"))
        assert peak == pytest.approx(max(r.stress_ratio for r in recs), rel=1e-3)
        out.append((peak, {round(r.stress_ratio, 2): r.strain[1, 1] for r in recs}))
    (peak_n, curve_n), (peak_r, curve_r) = out
    assert peak_r >= peak_n
    from test_readme_figures import ROOT  # docs/conventions.md quotes both (Two engines, Failure)

    docs = " ".join((ROOT / "docs" / "conventions.md").read_text(encoding="utf-8").split())
    assert f"Newton gives up earlier (at {peak_n:.2f}," in docs and f"than the relaxation (at {peak_r:.2f};" in docs
    common = [k for k in set(curve_n) & set(curve_r) if 1.0 < k <= 1.9]
    assert len(common) >= 15
    for k in common:
        assert abs(curve_r[k] - curve_n[k]) <= 0.02 * curve_n[k], k


# ----------------------------------------------------------------------------- run format
@pytest.mark.slow
def test_relaxation_run_killed_and_resumed_is_bit_identical(tmp_path):
    """``granmech run CONFIG --engine relaxation``: the history records every state's
    unbalanced ratio (<= 1e-4) and inertial number; SIGKILLs at random increments, each
    followed by --resume, give the uninterrupted run's history and final state byte for
    byte (an increment depends on its start state alone)."""
    import json
    import signal
    import time

    from conftest import generate, hm_law
    from granmech.io import write_packing
    from granmech.engines.registry import INERTIAL_NUMBER
    from granmech.runs.folder import increment_files
    from test_runs import _arrays, _cli, _raw, _rows, _toml, _written

    res = generate(2, 80, hm_law(2), seed=1)
    packing_file = tmp_path / "p.npz"
    write_packing(str(packing_file), res.packing, res.contacts, res.state)
    for name in ("full", "killed"):
        raw = _raw(packing_file, name)
        raw["solver"] = {"methods": ["simulation"]}
        raw["output"]["vtk"] = False
        (tmp_path / f"{name}.toml").write_text(_toml(raw))
    done = _cli(tmp_path / "full.toml", "--engine", "relaxation")
    assert done.wait(timeout=300) == 0, done.stderr.read().decode()
    stored = json.loads((tmp_path / "full" / "config.json").read_text())
    assert stored["solver"]["engine"] == "relaxation"
    rows = _rows(tmp_path / "full", "simulation")
    assert rows and all(float(r["unbalanced_ratio"]) <= 1e-4 for r in rows)
    bound = stored["solver"]["inertial_number"]  # the default, written out
    assert bound == INERTIAL_NUMBER
    assert all(0 < float(r["inertial_number"]) <= bound * (1 + 1e-9) for r in rows)
    n_total = _written(tmp_path / "full")
    rng = np.random.default_rng(3)
    for cycle, when in enumerate(np.sort(rng.choice(np.arange(2, n_total - 1), 4, replace=False))):
        proc = _cli(tmp_path / "killed.toml", "--engine", "relaxation", *(("--resume",) if cycle else ()))
        while _written(tmp_path / "killed") < when and proc.poll() is None:
            time.sleep(0.002)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait()
    last = _cli(tmp_path / "killed.toml", "--engine", "relaxation", "--resume")
    assert last.wait(timeout=300) == 0, last.stderr.read().decode()
    full, killed = tmp_path / "full" / "simulation", tmp_path / "killed" / "simulation"
    assert (full / "history.csv").read_bytes() == (killed / "history.csv").read_bytes()
    k = increment_files(str(full))[-1]
    a, b = _arrays(full / "increments" / f"{k:05d}.npz"), _arrays(killed / "increments" / f"{k:05d}.npz")
    assert sorted(a) == sorted(b) and all(np.array_equal(a[key], b[key]) for key in a)
    # the analyses read a relaxation run as they read Newton's: stages at increments of
    # the history, their stress ratios on the recorded curve
    from granmech.study.run_analysis import analyze_run

    stages = analyze_run(str(tmp_path / "full"))["simulation"]
    by_increment = {int(r["increment"]): float(r["stress_ratio"]) for r in rows}
    assert len(stages) >= 3
    for stage in stages.values():
        sig = np.array(stage["stress"])
        if stage["increment"] == 0:
            assert np.allclose(sig, 17250.0 * np.eye(2), rtol=1e-4)
        else:
            assert sig[1, 1] / sig[0, 0] == pytest.approx(by_increment[stage["increment"]], rel=1e-12)
    # a resume on the other engine is a changed configuration: refused
    other = _cli(tmp_path / "killed.toml", "--resume")
    assert other.wait(timeout=60) != 0 and b"engine" in other.stderr.read()


@pytest.mark.parametrize("section, key, value, match", [
    ("solver", "engine", "explicit", "solver.engine"),
    ("solver", "tolerance_relaxation", 0.5, "solver.tolerance_relaxation"),
    ("solver", "inertial_number", 0.0, "solver.inertial_number"),
    ("law", "tangential", "slip", "law.tangential"),
])
def test_bad_engine_settings_name_their_key(tmp_path, section, key, value, match):
    from granmech.errors import GranmechError
    from granmech.runs.config import config_from_dict

    raw = {"packing": {"preset": "A"},
           "law": {"name": "hertz-mindlin", "shear_modulus": 2.1e9, "poisson_ratio": 0.1, "friction_angle": 15.0},
           "loading": {"confinement": 17250.0, "increment": 862.5}, "solver": {}, "output": {"folder": "out"}}
    raw[section][key] = value
    with pytest.raises(GranmechError, match=match.replace(".", r"\.")):
        config_from_dict(raw, str(tmp_path))
    raw[section].pop(key)
    config = config_from_dict(raw, str(tmp_path))
    assert config.engine == "newton" and config.law_parameters.get("tangential", "mindlin-deresiewicz") == \
        "mindlin-deresiewicz"


def test_yade_triaxial_follows_newton_to_one_percent(yade_state):
    """The shared YADE packing, strain-controlled triaxial to 1 % (lateral 69 kPa): the
    relaxed stress ratio is within 5 % of Newton's (means over +-0.05 % windows: single
    points hit stick-slip dips) at 0.1 and 1 %, and the volumetric strain within 0.05 %
    absolute; every state relaxed to 1e-4 with the lateral stress held to 1e-4.
    Newton's curve is tests/data/yade_triaxial_newton.csv (its header says how to
    regenerate it: about 2 minutes)."""
    import csv
    from pathlib import Path

    with open(Path(__file__).parent / "data" / "yade_triaxial_newton.csv", newline="") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    newton = np.array([[float(r[k]) for k in ("strain_zz", "stress_ratio", "volumetric_strain")] for r in rows])
    path = CompressionPath(69e3, control="strain", increment=2.5e-4, max_axial_strain=0.0105)
    _, ds, recs = run_path(RelaxationSolver(GLASS), yade_state, path)
    assert ds.status.startswith("reached axial strain")
    relaxed = np.array([[r.strain[2, 2], r.stress_ratio, r.volumetric_strain] for r in recs])
    for rec in recs[4:]:  # (after the confinement)
        assert rec.unbalanced_ratio <= 1e-4
        assert np.abs(rec.stress[:2, :2] - 69e3 * np.eye(2)).max() <= 1e-4 * 69e3
    for strain in (1e-3, 1e-2):
        means = []
        for curve in (newton, relaxed):
            near = np.abs(curve[:, 0] - strain) <= 5e-4
            assert near.sum() >= 3
            means.append(curve[near, 1:].mean(axis=0))
        (ratio_n, ev_n), (ratio_r, ev_r) = means
        assert abs(ratio_r - ratio_n) <= 0.05 * ratio_n, (strain, ratio_r, ratio_n)
        assert abs(ev_r - ev_n) <= 5e-4, (strain, ev_r, ev_n)


@pytest.mark.slow
def test_reproduce_on_the_relaxation_engine_says_so(tmp_path):
    """``reproduce --engine relaxation`` (bonded A and its K_s = K_n twin, 24 disks): every
    simulation run is the relaxation engine's, every recorded state relaxed to 1e-4, the
    bonded loading lands on its stress ratio of 4 (to 1e-3), and the report names the
    engine."""
    import csv

    from granmech.study.reproduce import Case, reproduce

    out = tmp_path / "study"
    summary = reproduce(str(out), quick=True, particles=24, cases=(Case("A", "bonded"),), engine="relaxation")
    assert summary["engine"] == "relaxation"
    for name in ("A-bonded", "A-bonded-ks1"):
        stored = json.loads((out / "runs" / name / "config.json").read_text())
        assert stored["solver"]["engine"] == "relaxation"
        with open(out / "runs" / name / "simulation" / "history.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all(float(r["unbalanced_ratio"]) <= 1e-4 for r in rows)
        assert float(rows[-1]["stress_ratio"]) == pytest.approx(4.0, rel=1e-3)
    report = (out / "report.html").read_text(encoding="utf-8")
    assert "Engine of the simulation curves</b>: A-bonded, A-bonded-ks1: the relaxation engine" in report
    assert summary["engines"] == {"A-bonded": "relaxation", "A-bonded-ks1": "relaxation"}


def test_a_hexagonal_lattice_slides_where_statics_says_in_both_engines():
    """A hand-checkable case that must slip: a compressed hexagonal lattice of equal disks
    (32 disks, 96 contacts), axial strain control with the lateral stress held.  By
    symmetry every particle is a centre of inversion, the field is affine, and the
    contacts along the lateral axis (0 deg) carry no tangential force: they never slide.
    The inclined contacts (60, 120 deg) load alike until Coulomb's limit, then all of
    them slide at once: both engines mark exactly those, from the same increment on,
    with mobilisation 1 (to 1e-9), and the stress ratio of a sliding state is the
    statics of the lattice, (3/2 N1 + (sqrt 3/2) mu N1) / (N0 + N1/2 - (sqrt 3/2) mu N1)
    from the normal forces N0 (0 deg) and N1 (inclined)."""
    from granmech.lattices import hexagonal
    from granmech.packing import Packing

    law = HertzMindlin(2.1e9, 0.1, 15.0, tangential="no-slip")
    mu = np.tan(np.radians(15.0))
    lattice = hexagonal(0.005, 4, 4)
    pk = Packing.create(lattice.positions * (1 - 1e-4), lattice.radii, lattice.cell * (1 - 1e-4))
    cs = detect_contacts(pk)
    ss = start_state(pk, cs, law.initial_state(cs, pk.radii))
    p0 = float(np.trace(ss.stress)) / 2
    path = CompressionPath(p0, control="strain", increment=2e-5, max_axial_strain=2e-4, confinement_steps=1)
    onsets = []
    for solver in (IncrementSolver(law, "simulation"), RelaxationSolver(law)):
        states = []
        _, ds, _ = run_path(solver, ss, path, on_increment=lambda s, rec, d: states.append((s, rec)))
        assert ds.status.startswith("reached axial strain"), ds.status
        onset = None
        for k, (s, rec) in enumerate(states):
            c, st = s.contacts, s.contact_state
            assert not st.lost.any() and c.n_contacts == 96
            flat = np.abs(c.normal[:, 1]) < 0.1
            assert flat.sum() == 32
            assert not st.sliding[flat].any()
            assert np.abs(st.tangential_force[flat]).max() <= 1e-9 * st.normal_force.max()
            m = np.linalg.norm(st.tangential_force, axis=1) / (mu * st.normal_force)
            if st.sliding.any():
                assert st.sliding[~flat].all()  # all the inclined ones at once
                np.testing.assert_allclose(m[~flat], 1.0, rtol=1e-9)
                onset = k if onset is None else onset
                n0, n1 = st.normal_force[flat].mean(), st.normal_force[~flat].mean()
                statics = (1.5 * n1 + 0.5 * np.sqrt(3) * mu * n1) / (n0 + 0.5 * n1 - 0.5 * np.sqrt(3) * mu * n1)
                assert rec.stress_ratio == pytest.approx(statics, rel=1e-3)
            else:
                assert onset is None and m[~flat].max() < 1.0
        assert onset is not None and onset < len(states) - 3  # several sliding states
        onsets.append(onset)
    assert onsets[0] == onsets[1]
