"""Generated packings: isotropic stress of Eq. 13, static equilibrium, rattlers, seeds;
the presets of Tables 1-2."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from conftest import D2D, D3D, KN, KS, P2D, P3D, bonded_law, generate, hm_law
from granmech.contacts import detect_contacts
from granmech.errors import GranmechError
from granmech.generation.confinement import find_rattlers
from granmech.generation.compaction import generate_packing, make_radii
from granmech.laws import make_law
from granmech.mechanics.assembly import particle_loads, stress
from granmech.generation.presets import PRESETS, get_preset
from test_readme_figures import assert_preset_rows  # (docs/conventions.md's preset tables)

KEYS = [(2, "bonded"), (3, "bonded"), (2, "hertz-mindlin"), (3, "hertz-mindlin")]


@pytest.mark.parametrize("key", KEYS)
def test_stress_is_the_target_isotropic_pressure(generated, key):
    res, law = generated[key]
    d = res.packing.dim
    p = P2D if d == 2 else P3D
    cs, st = res.contacts, res.state
    sig = stress(cs.branch, st.forces(cs.normal), res.packing.volume)  # Eq. 13 of the returned state
    np.testing.assert_allclose(sig, p * np.eye(d), rtol=0, atol=1e-8 * p)
    np.testing.assert_allclose(res.stress, p * np.eye(d), rtol=0, atol=1e-8 * p)
    # the contact set of the result is the one detected in the returned packing
    again = detect_contacts(res.packing)
    np.testing.assert_array_equal(again.keys(), cs.keys())
    # compaction is frictionless: no tangential force, no sliding
    assert not np.any(st.tangential_force) and not st.sliding.any()


@pytest.mark.parametrize("key", KEYS)
def test_every_particle_is_in_force_equilibrium(generated, key):
    res, law = generated[key]
    cs, st = res.contacts, res.state
    force, moment = particle_loads(cs, st.forces(cs.normal))
    carrying = st.normal_force > 0
    mean_force = float(st.normal_force[carrying].mean())
    backbone = ~res.rattlers
    assert backbone.sum() > 0.8 * res.packing.n_particles
    assert np.abs(force[backbone]).max() <= 1e-8 * mean_force
    # central forces: no moments at all
    assert np.abs(moment).max() <= 1e-12 * mean_force * res.packing.radii.max()
    # at least d+1 force-carrying contacts on each backbone particle
    d = res.packing.dim
    assert cs.contact_counts(carrying)[backbone].min() >= d + 1
    assert res.max_unbalanced_force <= 1e-8 * res.mean_contact_force


@pytest.mark.parametrize("key", KEYS)
def test_rattlers_carry_no_force(generated, key):
    res, _ = generated[key]
    cs, st = res.contacts, res.state
    on_rattler = res.rattlers[cs.i] | res.rattlers[cs.j]
    assert np.all(st.normal_force[on_rattler] == 0.0)
    force, _ = particle_loads(cs, st.forces(cs.normal))
    assert np.all(force[res.rattlers] == 0.0)
    # the rattler set is the recursive definition applied to the force-carrying contacts
    np.testing.assert_array_equal(find_rattlers(cs, st.normal_force > 0, res.packing.dim), res.rattlers)


def test_some_fixture_has_rattlers(gen3d_bonded):
    """Make sure the rattler tests above test something."""
    assert gen3d_bonded.rattlers.sum() >= 1


def test_find_rattlers_is_recursive():
    """A chain: removing an under-connected particle can make its neighbour a rattler."""
    from granmech.contacts import ContactSet

    # 2D, d+1 = 3 contacts needed. Particles 0-3 form a K4 (3 contacts each); particle 4
    # touches 0, 1 and 5; particle 5 touches only 4.  5 is a rattler, then 4 is one.
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (0, 4), (1, 4), (4, 5)]
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    z = np.zeros((len(pairs), 2))
    cs = ContactSet(i, j, np.zeros((len(pairs), 2), int), z + 1, z + 1, np.zeros(len(pairs)),
                    np.zeros(len(pairs)), np.zeros(len(pairs)), 6)
    r = find_rattlers(cs, np.ones(len(pairs), bool), 2)
    np.testing.assert_array_equal(r, [False, False, False, False, True, True])


def test_same_seed_is_bitwise_identical_and_other_seed_differs(gen2d_bonded):
    again = generate(2, 80, bonded_law(), seed=1)
    np.testing.assert_array_equal(again.packing.positions, gen2d_bonded.packing.positions)
    np.testing.assert_array_equal(again.packing.cell, gen2d_bonded.packing.cell)
    np.testing.assert_array_equal(again.packing.radii, gen2d_bonded.packing.radii)
    np.testing.assert_array_equal(again.state.normal_force, gen2d_bonded.state.normal_force)
    other = generate(2, 80, bonded_law(), seed=2)
    assert other.packing.positions.shape == again.packing.positions.shape
    assert not np.array_equal(other.packing.positions, again.packing.positions)
    # the same radii (reordered by the seed), a different structure
    np.testing.assert_array_equal(np.sort(other.packing.radii), np.sort(again.packing.radii))
    assert other.packing.volume != again.packing.volume


def test_void_ratio_and_volume_are_consistent(generated):
    for (d, _), (res, _) in generated.items():
        pk = res.packing
        vs = np.sum(np.pi * pk.radii**2) if d == 2 else np.sum(4 / 3 * np.pi * pk.radii**3)
        assert pk.void_ratio == pytest.approx(abs(np.linalg.det(pk.cell)) / vs - 1, rel=1e-12)
        # jammed packings: disk packing fraction ~0.84, sphere ~0.64 (e ~0.19 and ~0.56)
        lo, hi = (0.1, 0.3) if d == 2 else (0.45, 0.75)
        assert lo < pk.void_ratio < hi


def test_make_radii():
    r = make_radii(10, 2, 12.7e-3, 1 / 1.4, 0.5)
    np.testing.assert_allclose(np.sort(r), [12.7e-3 / 2.8] * 5 + [6.35e-3] * 5, rtol=1e-15)
    r = make_radii(1000, 3, 1.0, polydispersity=0.2, rng=np.random.default_rng(0))
    assert np.std(2 * r) / np.mean(2 * r) == pytest.approx(0.2, rel=0.1)
    with pytest.raises(GranmechError):
        make_radii(1, 2, 1.0)
    with pytest.raises(GranmechError):
        make_radii(10, 2, -1.0)
    with pytest.raises(GranmechError):
        make_radii(10, 2, 1.0, size_ratio=1.5)


def test_generation_rejects_bad_input():
    law = bonded_law()
    with pytest.raises(GranmechError):
        generate_packing(10, 4, np.full(10, 1e-3), law, 1e3)
    with pytest.raises(GranmechError):
        generate_packing(10, 2, np.full(9, 1e-3), law, 1e3)


@pytest.mark.parametrize("pressure", [-1e3, 0.0, float("nan")])
def test_generation_validates_the_pressure_up_front(monkeypatch, pressure):
    import granmech.generation.compaction as gen

    def no_relaxation(*args, **kwargs):
        raise RuntimeError("the FIRE relaxation started before the input was validated")

    monkeypatch.setattr(gen, "_fire_barostat", no_relaxation)
    with pytest.raises(GranmechError, match="pressure"):
        gen.generate_packing(10, 2, np.full(10, 1e-3), bonded_law(), pressure)


# ----------------------------------------------------------------------------- presets
def test_preset_parameters_match_tables_1_and_2():
    a, b, c = get_preset("A"), get_preset("b"), get_preset("C")
    assert (a.dim, a.n_particles, a.diameter, a.pressure) == (2, 276, 12.7e-3, 17.25e3)
    assert (a.size_ratio, a.small_fraction) == (1.0, 0.0)
    assert (b.dim, b.n_particles, b.diameter, b.pressure) == (2, 278, 12.7e-3, 17.25e3)
    assert b.size_ratio == pytest.approx(1 / 1.4) and b.small_fraction == 0.5
    assert (c.dim, c.n_particles, c.diameter, c.pressure) == (3, 95, 0.6e-3, 69e3)
    for pre in (a, b):  # Table 2: 2.1e6 kPa, 0.1, 15 deg
        assert (pre.shear_modulus, pre.poisson_ratio, pre.friction_angle) == (2.1e9, 0.1, 15.0)
    assert (c.shear_modulus, c.poisson_ratio, c.friction_angle) == (29e9, 0.2, 15.0)
    for pre in (a, b, c):
        assert (pre.kn, pre.ks) == (17.5e5, 8.8e5)
        law = make_law("bonded", **pre.law_parameters("bonded"))
        assert (law.kn, law.ks) == (KN, KS)
        law = make_law("hertz-mindlin", **pre.law_parameters("hertz-mindlin"))
        assert law.shear_modulus == pre.shear_modulus
    # Table 1 as printed
    assert a.table1 == {"n_particles": 276, "n_contacts": 1414, "coordination_number": 5.12,
                        "area_or_volume": 3.61e-2, "void_ratio": 0.117}
    assert c.table1["n_contacts"] == 490 and c.table1["coordination_number"] == 5.16
    with pytest.raises(GranmechError):
        get_preset("D")
    assert set(PRESETS) == {"A", "B", "C"}


def test_preset_docstring_arithmetic_about_table_1():
    """The inconsistencies of Table 1 that the presets document."""
    a, b, c = (get_preset(k).table1 for k in "ABC")
    assert a["n_particles"] * a["coordination_number"] == pytest.approx(a["n_contacts"], abs=1)
    assert b["n_particles"] * b["coordination_number"] != pytest.approx(b["n_contacts"], rel=0.1)
    assert c["n_contacts"] / c["coordination_number"] == pytest.approx(95, abs=0.5)  # -> preset C: 95
    solid_a = 276 * math.pi * (12.7e-3 / 2) ** 2
    assert solid_a == pytest.approx(3.50e-2, rel=2e-3)
    assert a["area_or_volume"] / solid_a - 1 == pytest.approx(0.033, abs=1e-3)
    solid_c = 25 * 4 / 3 * math.pi * (0.3e-3) ** 3
    assert c["area_or_volume"] / solid_c - 1 == pytest.approx(1.06, abs=5e-3)


@pytest.fixture(scope="module")
def preset_c():
    pre = get_preset("C")
    law = make_law("hertz-mindlin", **pre.law_parameters("hertz-mindlin"))
    t0 = time.perf_counter()
    res = generate_packing(pre.n_particles, pre.dim,
                           make_radii(pre.n_particles, pre.dim, pre.diameter, pre.size_ratio,
                                      pre.small_fraction),
                           law, pre.pressure, seed=0, initial_fraction=pre.initial_fraction)
    return pre, law, res, time.perf_counter() - t0


def test_preset_c_generation(preset_c):
    pre, law, res, _ = preset_c
    pk, cs, st = res.packing, res.contacts, res.state
    assert pk.n_particles == 95 and pk.dim == 3
    np.testing.assert_allclose(pk.radii, 0.3e-3)
    sig = stress(cs.branch, st.forces(cs.normal), pk.volume)
    np.testing.assert_allclose(sig, 69e3 * np.eye(3), rtol=0, atol=1e-8 * 69e3)
    force, _ = particle_loads(cs, st.forces(cs.normal))
    assert np.abs(force[~res.rattlers]).max() <= 1e-8 * st.normal_force[st.normal_force > 0].mean()
    # a jammed frictionless sphere packing: Z of the backbone near the isostatic 6,
    # and Hertz overlaps far below the 5% limit of the small-strain theory
    back = ~(res.rattlers[cs.i] | res.rattlers[cs.j])
    z_back = 2 * back.sum() / (~res.rattlers).sum()
    assert 5.5 < z_back < 7.0
    assert cs.overlap.max() < 1e-3 * 0.3e-3


# ----------------------------------------------------------------------------- pressure vs stiffness
@pytest.mark.parametrize("dim,law,pressure,words", [
    (2, "bonded", 1e12, ["1e+12 Pa", "of their diameter", "kn = 1.75e+06 N/m per metre", "lower the pressure"]),
    (3, "bonded", 1e12, ["1e+12 Pa", "kn = 1.75e+06 N/m", "stiffen the contacts"]),
    (3, "hertz-mindlin", 1e10, ["E* = 3.625e+10 Pa", "lower the pressure"]),
    (2, "hertz-mindlin", 1e12, ["more than a third", "lower the pressure"]),
    (2, "bonded", 1e-30, ["only", "round-off", "raise the pressure"]),
    (3, "hertz-mindlin", 1e-3, ["only", "round-off", "soften the contacts"]),
    (2, "hertz-mindlin", 1.0, ["only", "round-off"]),
])
def test_implausible_pressures_are_refused_before_generating(monkeypatch, dim, law, pressure, words):
    """Pressure against the contact stiffness, before any relaxation: 1e12 Pa is not
    'too few particles', 1e-30 Pa not 40 s then 'try another seed'."""
    import granmech.generation.compaction as gen

    def no_relaxation(*args, **kwargs):
        raise RuntimeError("the FIRE relaxation started before the pressure was checked")

    monkeypatch.setattr(gen, "_fire_barostat", no_relaxation)
    the_law = bonded_law() if law == "bonded" else hm_law(dim)
    with pytest.raises(GranmechError) as info:
        gen.generate_packing(40, dim, np.full(40, 0.3e-3 if dim == 3 else 6.35e-3), the_law, pressure)
    for word in words:
        assert word in str(info.value), str(info.value)


def test_the_papers_presets_are_well_inside_the_plausible_overlaps():
    """The overlap scale of every preset and law is 20x or more above the lower end and
    9.5x or more below the upper end."""
    from granmech.generation.feasibility import OVERLAP_SCALE_RANGE, check_confinement, overlap_scale
    from granmech.laws import make_law

    low, high = OVERLAP_SCALE_RANGE
    for name in "ABC":
        pre = get_preset(name)
        for law_name in ("bonded", "hertz-mindlin"):
            law = make_law(law_name, **pre.law_parameters(law_name))
            scale = overlap_scale(law, pre.pressure, pre.diameter, pre.dim)
            assert 20 * low < scale < high / 9.5, (name, law_name)  # (the closest: A/B bonded, P/k_n = 0.99 %)
            check_confinement(law, pre.pressure, pre.diameter, pre.dim)


@pytest.mark.parametrize("fixture", ["gen2d_bonded", "gen3d_bonded", "gen2d_hm", "gen3d_hm"])
def test_the_overlap_scale_estimates_the_mean_overlap(request, fixture):
    from granmech.generation.feasibility import overlap_scale

    res = request.getfixturevalue(fixture)
    law = bonded_law() if "bonded" in fixture else hm_law(res.packing.dim)
    d = 2 * res.packing.radii.mean()
    ov = res.contacts.overlap
    measured = ov[ov > 0].mean() / d
    estimate = overlap_scale(law, 17.25e3 if res.packing.dim == 2 else 69e3, d, res.packing.dim)
    assert 1 / 1.3 < estimate / measured < 1.3, (estimate, measured)


def test_a_cell_too_small_during_the_compression_is_said_in_metres(monkeypatch):
    """generate_packing tells the contact detection's CellTooSmallError (in the reduced
    units of the relaxation) by its type, and says it in metres with the fix."""
    import granmech.generation.compaction as gen
    from granmech.errors import CellTooSmallError

    def shrunk(*args, **kwargs):
        raise CellTooSmallError(1.9, 1.0)  # reduced units: mean diameters

    monkeypatch.setattr(gen, "_fire_barostat", shrunk)
    with pytest.raises(GranmechError) as info:
        gen.generate_packing(40, 2, np.full(40, 6.35e-3), bonded_law(), P2D)
    message = str(info.value)
    assert message.startswith("40 particles are too few for a periodic cell: during the compression")
    assert "0.0292 m" in message and "use more particles" in message and "1.9" not in message


# ----------------------------------------------------------------------------- order of the presets
def _preset_packing(name: str, law_name: str, seed: int = 0):
    pre = get_preset(name)
    law = make_law(law_name, **pre.law_parameters(law_name))
    radii = make_radii(pre.n_particles, pre.dim, pre.diameter, pre.size_ratio, pre.small_fraction)
    return generate_packing(pre.n_particles, pre.dim, radii, law, pre.pressure, seed=seed,
                            initial_fraction=pre.initial_fraction)


def _carrying_order(res):
    from granmech.order import packing_order

    cs = res.contacts
    return packing_order(res.packing, cs.subset(res.state.normal_force > 0))


#: The 2D order check: |psi_6| below 0.5 (k grains of random orientation give ~1/sqrt(k):
#: 0.5 is four grains; one crystal is ~0.96) and no 5 deg bin of the normals (mod 60 deg)
#: above a quarter of the contacts (one crystal: ~0.98; uniform normals: 1/12).
PSI6_MAX, BIN_MAX = 0.5, 0.25


def test_the_2d_order_check_fails_a_hexagonal_lattice():
    from granmech.lattices import hexagonal
    from granmech.order import packing_order

    pk = hexagonal(6.35e-3, 8, 5)
    out = packing_order(pk, detect_contacts(pk))
    assert not (out["psi6"] < PSI6_MAX and out["max_normal_bin_fraction"] <= BIN_MAX)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_preset_a_is_random_and_closer_to_table_1(seed):
    """Preset A as the study generates it (``granmech pack --preset A``): 276 disks with
    a 10 % spread of diameters, frictionless compaction.  No crystal by the 2D order
    check (seeds 0-5: |psi6| 0.07-0.33, largest bin 11-17 %; a hexagonal lattice fails
    the same check), and denser and better connected than the one-size frictional
    compaction (e 0.19 and Z 3.8 against 0.25 and 3.0; Table 1: 0.117 and 5.12)."""
    pre = get_preset("A")
    assert pre.protocol == "frictionless" and pre.polydispersity == 0.1
    law = make_law("hertz-mindlin", **pre.law_parameters("hertz-mindlin"))
    radii = pre.radii(seed)
    assert np.std(2 * radii) / np.mean(2 * radii) == pytest.approx(0.1, rel=0.15)
    res = generate_packing(pre.n_particles, 2, radii, law, pre.pressure, seed=seed,
                           initial_fraction=pre.initial_fraction)
    out = _carrying_order(res)
    assert out["psi6"] < PSI6_MAX and out["max_normal_bin_fraction"] <= BIN_MAX
    carrying = res.state.normal_force > 0
    z = 2 * carrying.sum() / res.packing.n_particles
    assert 0.15 < res.packing.void_ratio < 0.22 and 3.5 < z < 4.2
    assert np.abs(res.stress - pre.pressure * np.eye(2)).max() <= 1e-6 * pre.pressure
    if seed == 0:
        assert_preset_rows("A, Hertz–Mindlin (10 % spread)", res)


@pytest.mark.slow
def test_one_size_disks_quenched_without_friction_crystallise():
    """Why preset A has a size spread: the same 276 disks of one size, quenched the same
    way, order into one hexagonal crystal (seed 0: |psi6| 0.96)."""
    pre = get_preset("A")
    law = make_law("hertz-mindlin", **pre.law_parameters("hertz-mindlin"))
    res = generate_packing(pre.n_particles, 2, make_radii(pre.n_particles, 2, pre.diameter), law, pre.pressure,
                           seed=0, initial_fraction=pre.initial_fraction)
    out = _carrying_order(res)
    assert out["psi6"] > 0.8 and out["max_normal_bin_fraction"] > 0.5
    assert_preset_rows("A one-size, Hertz–Mindlin, `--polydispersity 0`", res)


@pytest.fixture(scope="module")
def preset_a():
    """One-size preset A disks compacted with their own friction (15 deg): ``granmech
    pack --preset A --polydispersity 0 --protocol frictional``."""
    pre = get_preset("A")
    radii = make_radii(pre.n_particles, pre.dim, pre.diameter)
    return generate_packing(pre.n_particles, 2, radii, pre.geometry_law(), pre.pressure, seed=0,
                            protocol="frictional")


@pytest.mark.slow
def test_frictional_one_size_a_is_random_and_in_exact_equilibrium(preset_a):
    """Preset A's disks, one size, compacted with friction (``protocol="frictional"``):
    no crystal by the 2D order check (|psi6| 0.20 and 19 % of the normals in the
    fullest 5 deg bin; a hexagonal lattice fails the same check), in exact static
    equilibrium at 17.25 kPa with its tangential forces inside the Coulomb cones, and
    looser than Table 1 says (e 0.25 against 0.117, Z 2.9 against 5.12:
    docs/conventions.md, "Packings A, B, C")."""
    from granmech.engines.newton import IncrementSolver
    from granmech.mechanics.system import Control, start_state

    res = preset_a
    out = _carrying_order(res)
    assert out["psi6"] < PSI6_MAX and out["max_normal_bin_fraction"] <= BIN_MAX
    assert np.abs(res.stress - 17.25e3 * np.eye(2)).max() <= 1e-6 * 17.25e3
    st = res.state
    on = ~st.lost
    ft = np.linalg.norm(st.tangential_force[on], axis=1)
    law = get_preset("A").geometry_law()
    mu = law.friction_coefficient
    assert np.all(ft <= mu * st.normal_force[on] * (1 + 1e-9)) and ft.max() > 0.1 * mu * st.normal_force[on].max()
    # in equilibrium: a Newton increment of zero load takes no iteration to converge
    ss = start_state(res.packing, res.contacts, st)
    _, rec = IncrementSolver(law, "simulation", tolerance=1e-8).step(ss, Control.stress_path(2, {}))
    assert rec.converged and rec.residual <= 1e-8
    assert 0.2 < res.packing.void_ratio < 0.3 and 2.8 < 2 * on.sum() / res.packing.n_particles < 3.5
    assert_preset_rows("A one-size, Hertz–Mindlin, `--polydispersity 0 --protocol frictional`", res)


def test_preset_b_is_disordered():
    """Two sizes (ratio 1.4, half each): no crystal; |psi_6| within the random-bond
    scale (4/sqrt(C): P = exp(-16) for random bonds)."""
    res = _preset_packing("B", "bonded")
    out = _carrying_order(res)
    assert out["psi6"] < 4.0 * out["random_bond_scale"]
    assert out["max_normal_bin_fraction"] <= BIN_MAX
    assert_preset_rows("B, bonded", res)


def test_preset_c_has_low_q6(preset_c):
    """Spheres: Q6 far below FCC (0.575) and HCP (0.485); measured 0.11 (seed 0), a
    jammed packing's short-range order above the 1/sqrt(C) of random bonds."""
    _, _, res, _ = preset_c
    assert _carrying_order(res)["q6"] < 0.25
    assert_preset_rows("C, Hertz–Mindlin", res)


@pytest.mark.slow
def test_a_run_from_a_frictional_packing_file_keeps_its_tangential_forces(tmp_path, preset_a):
    """``granmech pack --protocol frictional`` then a run on the file with the same law:
    the run starts from the file's state, tangential forces included, so it starts in
    equilibrium at the pressure (no confinement increment needed); with another law the
    file's forces are not used."""
    from granmech.io import write_packing
    from granmech.runs.config import config_from_dict
    from granmech.runs.runner import _initial

    pre = get_preset("A")
    params = pre.law_parameters("hertz-mindlin")
    path = tmp_path / "a.npz"
    write_packing(str(path), preset_a.packing, preset_a.contacts, preset_a.state,
                  {"law": {"name": "hertz-mindlin", "parameters": params}})
    raw = {"packing": {"file": str(path)}, "law": {"name": "hertz-mindlin", **params},
           "loading": {"confinement": 17250.0, "increment": 862.5}, "output": {"folder": "out"}}
    pk, cs, st = _initial(config_from_dict(raw, str(tmp_path)), pre.geometry_law())
    from granmech.mechanics.system import start_state

    ss = start_state(pk, cs, st)
    assert np.abs(ss.stress - 17250.0 * np.eye(2)).max() <= 1e-6 * 17250.0
    assert np.linalg.norm(st.tangential_force, axis=1).max() > 0
    other = dict(raw, law={"name": "hertz-mindlin", **params, "friction_angle": 20.0})
    law20 = make_law("hertz-mindlin", **{**params, "friction_angle": 20.0})
    _, _, st20 = _initial(config_from_dict(other, str(tmp_path)), law20)
    assert not np.any(st20.tangential_force)


# ----------------------------------------------------------------------------- the compiled FIRE step
def _numpy_fire_pairs(cols, i, j, image_col, rsum, pair_force, harmonic, n):
    """One step's pair work as the FIRE relaxation did it in NumPy before it was compiled
    (gathers, ufuncs, np.bincount): net forces (with d*d zeros for the cell), the
    virial sum_c (f/|l|) l (x) l, the force-carrying pairs, branch vectors, f/|l| l."""
    d, n_pairs = cols.shape[0], len(i)
    delta = cols.take(j, axis=1)
    delta -= cols.take(i, axis=1)
    delta += cols.take(image_col, axis=1)
    dist = delta[0] * delta[0]
    for a in range(1, d):
        dist += delta[a] * delta[a]
    np.sqrt(dist, out=dist)
    ov = rsum - dist
    if harmonic:
        coef = np.maximum(ov, 0.0)
        n_on = int(np.count_nonzero(coef))
    else:
        on = ov > 0
        n_on = int(np.count_nonzero(on))
        coef = pair_force(np.maximum(ov, 1e-300))
        coef *= on
    coef /= dist
    weights = np.empty(2 * d * n_pairs)
    fvec = weights[:d * n_pairs].reshape(d, n_pairs)
    np.multiply(delta, coef, out=fvec)
    np.negative(weights[:d * n_pairs], out=weights[d * n_pairs:])
    rows = (np.arange(d) * n)[:, None]
    scatter = np.concatenate([(rows + j).ravel(), (rows + i).ravel()])
    state_f = np.bincount(scatter, weights, minlength=n * d + d * d)
    return state_f, fvec @ delta.T, n_on, delta, fvec, scatter, weights


def _fire_state(dim, law_name, seed=0):
    """A dense random state in the reduced units of the relaxation (a sheared periodic
    cell, overlaps up to a large fraction of a diameter) and its neighbour list."""
    from granmech.contacts import candidate_pairs
    from granmech.generation.fire import _HARMONIC, _image_table, _ReducedForce
    from granmech.packing import Packing

    rng = np.random.default_rng(seed)
    n = 70
    radii = rng.uniform(0.8, 1.2, n) * (D2D if dim == 2 else D3D) / 2  # SI
    unit = 2.0 * radii.mean()
    r_red = radii / unit
    solid = np.sum(np.pi * r_red**2) if dim == 2 else np.sum(4.0 / 3.0 * np.pi * r_red**3)
    side = (solid / (0.9 if dim == 2 else 0.7)) ** (1.0 / dim)
    strain = rng.uniform(-0.02, 0.02, (dim, dim))
    cell = side * (np.eye(dim) + strain + strain.T)
    pk = Packing.create(rng.uniform(0.0, side, (n, dim)), r_red, cell)
    rmax = r_red.max()
    i, j, shift = candidate_pairs(pk, 2 * rmax + 0.3 * rmax)
    images, image_of = _image_table(shift)
    ref_images, ref_of = np.unique(shift, axis=0, return_inverse=True)
    np.testing.assert_array_equal(images, ref_images)
    np.testing.assert_array_equal(image_of, ref_of.ravel())
    cols = np.concatenate([pk.positions.T, cell, cell @ images.T.astype(float)], axis=1)
    if law_name is None:
        force = _HARMONIC
    else:
        law = bonded_law() if law_name == "bonded" else hm_law(dim)
        pressure = P2D if dim == 2 else P3D
        k_ref = float(law.normal_stiffness(np.array([pressure * unit ** (dim - 1)]), np.full(1, unit / 2), dim)[0])
        force = _ReducedForce(law, radii, unit, k_ref * unit, dim)
    return n, cols, i, j, n + dim + image_of, r_red[i] + r_red[j], force


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("law_name", [None, "bonded", "hertz-mindlin"])
def test_the_compiled_fire_step_is_the_numpy_step_bit_for_bit(dim, law_name):
    """generation_kernels (the pair work of a FIRE step, compiled) gives exactly the
    numbers of the NumPy step it replaced: net forces, virial, branch vectors, forces,
    count of loaded pairs -- for the harmonic repulsion and the laws the kernels
    evaluate (linear; Hertz in 3D) and the one NumPy evaluates on their overlaps (Hertz
    in 2D), so that generated packings stay bit for bit what they were."""
    from granmech.generation import kernels

    n, cols, i, j, image_col, rsum, force = _fire_state(dim, law_name)
    kind, scale, pre = force.compiled(i, j)
    expected_kind = {None: kernels.HARMONIC, "bonded": kernels.LINEAR,
                     "hertz-mindlin": kernels.SPHERE_HERTZ if dim == 3 else -1}[law_name]
    assert kind == expected_kind
    ref_f, ref_vir, ref_on, ref_delta, ref_fvec, scatter, weights = _numpy_fire_pairs(
        cols, i, j, image_col, rsum, force.pairs(i, j), force.kind == "harmonic", n)
    n_pairs = len(i)
    assert 0 < ref_on < n_pairs  # loaded and separated pairs
    delta, fvec = np.empty((dim, n_pairs)), np.empty((dim, n_pairs))
    dist, ov = np.empty(n_pairs), np.empty(n_pairs)
    state_f = np.full(n * dim + dim * dim, np.nan)  # (the kernel zeroes it)
    if kind >= 0:
        n_on = kernels.pair_step(cols, i, j, image_col, rsum, kind, scale, pre, np.empty(n_pairs), delta, dist,
                                 ov, fvec, state_f, n)
    else:
        kernels.pair_geometry(cols, i, j, image_col, rsum, delta, dist, ov)
        coef = np.array(force.pairs(i, j)(np.maximum(ov, 1e-300)), dtype=float)
        n_on = kernels.pair_forces(kind, 0.0, pre, coef, ov, dist, delta, fvec, i, j, state_f, n)
    assert n_on == ref_on
    np.testing.assert_array_equal(delta, ref_delta)
    np.testing.assert_array_equal(fvec, ref_fvec)
    np.testing.assert_array_equal(state_f, ref_f)
    np.testing.assert_array_equal(fvec @ delta.T, ref_vir)
    # the comparison sees the order of the sums: the i side added first differs
    other = np.zeros_like(ref_f)
    half = len(weights) // 2
    np.add.at(other, scatter[half:], weights[half:])
    np.add.at(other, scatter[:half], weights[:half])
    assert not np.array_equal(other, ref_f)
    np.testing.assert_allclose(other, ref_f, rtol=0, atol=1e-12 * np.abs(ref_f).max())


def test_the_compiled_fire_updates_are_the_numpy_updates_bit_for_bit():
    """The FIRE velocity and position updates of generation_kernels against their NumPy
    formulation: a restart (x -= dt/2 v, v = 0) and the kick (v += dt f), the mixing
    (v = (1 - alpha) v + alpha |v|/|f| f) and the move (x += dt v), and the largest
    displacement since the last rebuild."""
    from granmech.generation import kernels

    rng = np.random.default_rng(5)
    n, d = 50, 3
    nd = n * d
    cols = rng.normal(size=(d, n + d + 4))
    state_v = rng.normal(size=nd + d * d)
    state_f = rng.normal(size=nd + d * d)
    ref_x = cols[:, :n] + rng.normal(scale=1e-3, size=(d, n))
    assert kernels.largest_change(cols, ref_x, n) == np.abs(cols[:, :n] - ref_x).max()
    dt, alpha = 0.0731, 0.093
    for restart in (False, True):
        c_ref, v_ref = cols.copy(), state_v.copy()
        xt, v = c_ref[:, :n], v_ref[:nd].reshape(d, n)
        if restart:
            xt -= (0.5 * dt) * v
            v_ref[:] = 0.0
        v_ref += dt * state_f
        c, sv = cols.copy(), state_v.copy()
        kernels.kick(c, sv, state_f, dt, 0.5 * dt, restart, n)
        np.testing.assert_array_equal(c, c_ref)
        np.testing.assert_array_equal(sv, v_ref)
        vnorm, fnorm = math.sqrt(float(np.vdot(v_ref, v_ref))), 1.7
        for mixing in (False, True):
            c2_ref, v2_ref = c_ref.copy(), v_ref.copy()
            if mixing:
                v2_ref *= 1 - alpha
                v2_ref += (alpha * vnorm / fnorm) * state_f
            c2_ref[:, :n] += dt * v2_ref[:nd].reshape(d, n)
            c2, sv2 = c.copy(), sv.copy()
            kernels.mix_and_move(c2, sv2, state_f, 1 - alpha, alpha * vnorm / fnorm, mixing, dt, n)
            np.testing.assert_array_equal(c2, c2_ref)
            np.testing.assert_array_equal(sv2, v2_ref)


def test_the_image_table_is_numpys_unique_of_the_rows():
    from granmech.generation.fire import _image_table

    rng = np.random.default_rng(1)
    for d in (2, 3):
        for low, high in ((0, 0), (-1, 1), (-2, 1), (0, 3)):
            for n_rows in (0, 1, 7, 400):
                shift = rng.integers(low, high + 1, size=(n_rows, d))
                images, image_of = _image_table(shift)
                ref_images, ref_of = np.unique(shift, axis=0, return_inverse=True)
                np.testing.assert_array_equal(images, ref_images)
                np.testing.assert_array_equal(image_of, ref_of.ravel())
                assert images.dtype == ref_images.dtype and images.shape == ref_images.shape


# ----------------------------------------------------------------------------- the Newton solve of large packings
def _newton_system_of(res, law, pressure):
    """The Newton system (matrix, rhs, nq, free) at a generated packing's equilibrium."""
    from granmech.generation.confinement import _equilibrium, _newton_system

    eq = _equilibrium(res.packing, law, pressure, res.rattlers.copy())
    mat, _, free, nq = _newton_system(eq, pressure)
    return eq, mat, nq, free


@pytest.mark.parametrize("fixture", ["gen2d_bonded", "gen3d_hm"])
def test_the_dissection_orders_every_particle_once_and_separates(request, fixture):
    """Nested dissection of a packing's contact graph: every particle in one node, and
    every contact between a node and one of its ancestors (a separator of the subtree
    it lies in), never between two subtrees -- what makes the multifrontal elimination
    exact."""
    import scipy.sparse as sp

    from granmech.mechanics.dissection import nested_dissection as _dissection

    res = request.getfixturevalue(fixture)
    law = bonded_law() if "bonded" in fixture else hm_law(res.packing.dim)
    _, mat, nq, free = _newton_system_of(res, law, P2D if res.packing.dim == 2 else P3D)
    d = res.packing.dim
    coo = sp.coo_matrix(mat[:nq, :nq])
    m = nq // d
    graph = sp.csr_matrix((np.ones(coo.nnz), (coo.row // d, coo.col // d)), shape=(m, m))
    nodes, parent = _dissection(res.packing.fractional_positions[free[1:]], np.linalg.norm(res.packing.cell, axis=0),
                                graph, 4)
    assert len(nodes) > 7 and (parent == -1).sum() == 1 and parent[-1] == -1
    np.testing.assert_array_equal(np.sort(np.concatenate(nodes)), np.arange(m))
    assert np.all(parent[:-1] > np.arange(len(nodes) - 1))  # postorder: children first
    node_of = np.empty(m, dtype=int)
    for k, verts in enumerate(nodes):
        node_of[verts] = k

    def ancestors(k):
        out = {k}
        while parent[k] >= 0:
            k = parent[k]
            out.add(k)
        return out

    for p, q in zip(coo.row // d, coo.col // d):
        a, b = node_of[p], node_of[q]
        assert a in ancestors(b) or b in ancestors(a)


@pytest.mark.parametrize("fixture", ["gen2d_hm", "gen3d_bonded", "gen3d_hm"])
@pytest.mark.parametrize("shift", [0.0, 0.3])
def test_the_schur_complement_solve_is_the_direct_solve(monkeypatch, request, fixture, shift):
    """The Newton system solved by the Schur complement on the strain unknowns, with the
    particle block factorized along a nested dissection (leaves of 4 particles here:
    several levels of fronts), equals a dense LU solve of the whole system to 1e-10
    (relative); also with the particle block shifted to be indefinite (some fronts then
    eliminated by LU), and the same numbers when solved again."""
    import granmech.generation.confinement as gen

    monkeypatch.setattr(gen, "_DISSECTION_LEAF", 4)
    res = request.getfixturevalue(fixture)
    d = res.packing.dim
    law = bonded_law() if "bonded" in fixture else hm_law(d)
    eq, mat, nq, free = _newton_system_of(res, law, P2D if d == 2 else P3D)
    mat = mat.tolil()
    if shift:  # an indefinite particle block: down by 30% of its mean diagonal
        mean = mat.diagonal()[:nq].mean()
        for k in range(nq):
            mat[k, k] -= shift * mean
    mat = mat.tocsr()
    rhs = np.random.default_rng(3).normal(size=mat.shape[0]) * np.abs(mat).sum(axis=1).A1.mean()
    info = {}
    sol = gen._solve_by_dissection(mat, rhs, nq, res.packing.fractional_positions[free[1:]], res.packing.cell, info)
    dense = np.linalg.solve(mat.toarray(), rhs)
    assert np.abs(sol - dense).max() <= 1e-10 * np.abs(dense).max()
    assert info["fronts"] > 7 and info["definite"] == (shift == 0.0) and info["backward_error"] < 1e-15
    if shift:
        assert info["indefinite_fronts"] >= 1
        assert np.linalg.eigvalsh(mat.toarray()[:nq, :nq]).min() < 0
    again = gen._solve_newton(mat, rhs, nq, eq.packing, free, method="dissection")
    np.testing.assert_array_equal(again, sol)
    direct = gen._solve_newton(mat, rhs, nq, eq.packing, free, method="splu")
    assert np.abs(direct - dense).max() <= 1e-10 * np.abs(dense).max()


def test_generation_by_dissection_is_in_exact_equilibrium_and_reproducible(monkeypatch):
    """A generation whose every Newton system is solved by the dissection (as above
    6000 unknowns: here 60 spheres, leaves of 8 particles): the confinement converges
    to an exact equilibrium (unbalanced force <= 1e-9 of the mean contact force, the
    stress P I to 1e-9), bit for bit the same packing when run again, and the packing
    the whole-system SuperLU solve gives to round-off."""
    import granmech.generation.confinement as gen

    law = hm_law(3)
    reference = generate(3, 60, law, seed=1)
    monkeypatch.setattr(gen, "_DISSECTION_SIZE", 0)
    monkeypatch.setattr(gen, "_DISSECTION_LEAF", 8)
    calls = []
    solve = gen._solve_by_dissection
    monkeypatch.setattr(gen, "_solve_by_dissection", lambda *a, **k: calls.append(1) or solve(*a, **k))
    res = generate(3, 60, law, seed=1)
    assert len(calls) >= res.iterations - 1 > 0
    assert res.max_unbalanced_force <= 1e-9 * res.mean_contact_force
    np.testing.assert_allclose(res.stress, P3D * np.eye(3), rtol=0, atol=1e-9 * P3D)
    cs, st = res.contacts, res.state
    force, _ = particle_loads(cs, st.forces(cs.normal))
    assert np.abs(force[~res.rattlers]).max() <= 1e-9 * res.mean_contact_force
    again = generate(3, 60, law, seed=1)
    np.testing.assert_array_equal(again.packing.positions, res.packing.positions)
    np.testing.assert_array_equal(again.packing.cell, res.packing.cell)
    # the same equilibrium as the SuperLU path, to round-off of the positions
    np.testing.assert_array_equal(reference.rattlers, res.rattlers)
    np.testing.assert_allclose(res.packing.positions, reference.packing.positions, rtol=0,
                               atol=1e-9 * 2 * res.packing.radii.mean())
