"""File formats (.npz, YADE text), the YADE reference data and the command line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from conftest import cli_result
from granmech.contacts import detect_contacts
from granmech.errors import GranmechError
from granmech.io import read_packing, write_packing
from granmech.laws import HertzMindlin
from granmech.laws.base import ContactState
from granmech.mechanics.assembly import stress
from granmech.packing import Packing
from granmech.study.report_info import packing_info

YADE_FILES = ["yade_N100_13digits.spheres", "yade_N100.spheres"]
BONDED = ["--law", "bonded", "--kn", "1e6", "--ks", "5e5"]
HM_ARGS = ["--law", "hertz-mindlin", "--shear-modulus", "29e9", "--poisson-ratio", "0.2",
           "--friction-angle", "15"]


run_cli = cli_result


def assert_one_line_error(rc, err):
    assert rc == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("granmech: error: ")


def header_lengths(path):
    with open(path) as fh:
        first = fh.readline()
    assert first.startswith("##PERIODIC::")
    return np.array([float(v) for v in first.split()[1:]])


# ----------------------------------------------------------------------------- npz
def npz_round_trip(tmp_path, res):
    rng = np.random.default_rng(0)
    c, d = res.contacts.n_contacts, res.packing.dim
    # a state with every field non-trivial
    st = ContactState(res.state.normal_force, rng.normal(size=(c, d)), rng.random(c) < 0.3,
                      rng.random(c) < 0.1)
    meta = {"law": {"name": "hertz-mindlin", "parameters": {"shear_modulus": 29e9}}, "seed": 1,
            "pressure": 69e3, "note": "round trip"}
    path = tmp_path / "p.npz"
    write_packing(str(path), res.packing, res.contacts, st, meta)
    return st, meta, read_packing(str(path))


def test_npz_round_trip(tmp_path, gen3d_hm):
    res = gen3d_hm
    st, meta, pf = npz_round_trip(tmp_path, res)
    for name in ("radii", "cell", "origin"):
        a, b = getattr(pf.packing, name), getattr(res.packing, name)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert pf.packing.periodic is True
    np.testing.assert_allclose(pf.packing.positions, res.packing.positions, rtol=0,
                               atol=4 * np.finfo(float).eps * np.abs(res.packing.cell).max())
    np.testing.assert_array_equal(pf.contact_keys, res.contacts.keys())
    for name in ("normal_force", "tangential_force", "sliding", "lost"):
        np.testing.assert_array_equal(getattr(pf.state, name), getattr(st, name))
    assert pf.state.sliding.dtype == bool
    assert pf.metadata == meta
    # the stored contacts are still those of the packing read back
    np.testing.assert_array_equal(detect_contacts(pf.packing).keys(), pf.contact_keys)


@pytest.mark.parametrize("dim", [2, 3])
def test_npz_round_trip_positions_are_bitwise(tmp_path, generated, dim):
    res, _ = generated[(dim, "hertz-mindlin")]
    _, _, pf = npz_round_trip(tmp_path, res)
    np.testing.assert_array_equal(pf.packing.positions, res.packing.positions)


def test_npz_round_trip_without_state_and_non_periodic(tmp_path):
    pk = Packing.create([[0.1, 0.2], [0.5, 0.5]], [0.05, 0.07], np.diag([1.0, 2.0]), periodic=False,
                        origin=[-0.5, -1.0])
    path = tmp_path / "box.npz"
    write_packing(str(path), pk)
    pf = read_packing(str(path))
    assert pf.packing.periodic is False and pf.state is None and pf.contact_keys is None
    np.testing.assert_array_equal(pf.packing.origin, [-0.5, -1.0])
    np.testing.assert_array_equal(pf.packing.positions, pk.positions)


def test_npz_that_is_not_a_granmech_file(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, positions=np.zeros((2, 3)))
    with pytest.raises(GranmechError, match="not a granmech packing"):
        read_packing(str(path))


# ----------------------------------------------------------------------------- YADE text
@pytest.mark.parametrize("name", YADE_FILES)
def test_yade_reference_files(data_dir, name):
    """README: 100 spheres of 0.3 mm, periodic; YADE reports Z = 5.94, void ratio 0.587,
    2 floaters, 297 contacts."""
    path = data_dir / name
    pf = read_packing(str(path))
    pk = pf.packing
    assert pk.n_particles == 100 and pk.dim == 3 and pk.periodic
    np.testing.assert_array_equal(pk.cell, np.diag(header_lengths(path)))
    np.testing.assert_allclose(pk.radii, 3e-4, rtol=1e-12)
    frac = pk.fractional_positions
    assert np.all((frac >= 0) & (frac < 1))  # wrapped into the cell
    cs = detect_contacts(pk)
    info = packing_info(pk, cs)
    assert info["n_contact_pairs"] == 297
    assert info["n_contacts"] == 594
    assert info["coordination_number"] == pytest.approx(5.94, abs=5e-3)
    assert info["void_ratio"] == pytest.approx(0.587, abs=5e-4)
    assert info["rattlers"] == 2
    assert info["area_or_volume"] == pytest.approx(np.prod(header_lengths(path)), rel=1e-14)
    assert np.all(cs.overlap > 0)  # every contact carries force in YADE's state


@pytest.mark.parametrize("name,rel", [("yade_N100_13digits.spheres", 1e-4), ("yade_N100.spheres", 1e-2)])
def test_yade_mean_stress_is_69kpa_by_our_hertz_law(data_dir, name, rel):
    """Independent check of the Hertz law against YADE: the mean stress of Eq. 13 comes
    from the normal forces only (l . f_t = 0), so the overlaps in YADE's equilibrated
    state must give its 69 kPa with E* = G/(1-nu), R* = r/2 (13 digits: to 1e-4)."""
    pf = read_packing(str(data_dir / name))
    cs = detect_contacts(pf.packing)
    law = HertzMindlin(29e9, 0.2, 15.0)
    st = law.initial_state(cs, pf.packing.radii)
    sig = stress(cs.branch, st.forces(cs.normal), pf.packing.volume)
    assert np.trace(sig) / 3 == pytest.approx(69e3, rel=rel)


def orthogonal_packing(dim, n=60, seed=3):
    """Random particles in an orthogonal periodic cell (what YADE text can hold): a
    jittered lattice of 6 x 10 (3 x 4 x 5) sites 1 mm apart, radii 0.48-0.53 mm, so
    that neighbours overlap by at most 17 % of a diameter (a plausible packing,
    :mod:`granmech.plausibility`) and most of them touch."""
    rng = np.random.default_rng(seed)
    counts = (6, 10) if dim == 2 else (3, 4, 5)
    assert np.prod(counts) == n
    spacing = 1e-3
    sites = np.stack(np.meshgrid(*[np.arange(c) for c in counts], indexing="ij"), -1).reshape(-1, dim)
    positions = (sites + 0.5 + rng.uniform(-0.05, 0.05, (n, dim))) * spacing
    radii = rng.uniform(0.48, 0.53, n) * spacing
    return Packing.create(positions, radii, np.array(counts, float) * spacing)


@pytest.mark.parametrize("dim", [2, 3])
def test_yade_write_read_round_trip(tmp_path, dim):
    pk = orthogonal_packing(dim)
    cs = detect_contacts(pk)
    assert cs.n_contacts > 10
    path = tmp_path / f"p{dim}.spheres"
    write_packing(str(path), pk)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("##PERIODIC::") and len(lines[0].split()) == dim + 1
    assert len(lines) == pk.n_particles + 1 and all(len(l.split()) == dim + 1 for l in lines[1:])
    back = read_packing(str(path)).packing
    assert back.dim == dim and back.periodic
    np.testing.assert_allclose(back.cell, pk.cell, rtol=1e-15)
    np.testing.assert_allclose(back.positions, pk.positions, rtol=0, atol=1e-15 * pk.cell.max())
    np.testing.assert_allclose(back.radii, pk.radii, rtol=1e-15)
    cs_back = detect_contacts(back)
    np.testing.assert_array_equal(cs_back.keys(), cs.keys())
    np.testing.assert_allclose(cs_back.overlap, cs.overlap, rtol=0, atol=1e-14 * pk.cell.max())


def test_generated_cells_are_sheared_and_yade_text_refuses_them(tmp_path, generated):
    """The barostat of the generation lets the cell shape relax (the whole stress tensor
    is driven to P I), so generated cells are slightly sheared: YADE text cannot hold them."""
    for (d, _), (res, _) in generated.items():
        cell = res.packing.cell
        assert np.abs(cell - np.diag(np.diag(cell))).max() > 1e-6 * np.abs(cell).max()
        with pytest.raises(GranmechError, match="orthogonal"):
            write_packing(str(tmp_path / "g.spheres"), res.packing)


def test_cli_pack_to_yade_text_is_refused_before_generating(capsys, tmp_path):
    """Generated cells are sheared (sigma = P I on every component), which YADE text
    cannot hold: the refusal comes at once, before any generation work."""
    out = tmp_path / "p.spheres"
    rc, _, err = run_cli(capsys, "pack", "--dim", "2", "--n", "40", "--diameter", "1e-2", "--pressure", "1e4",
                         *BONDED, "--seed", "1", "--quiet", "-o", out)
    assert rc == 2
    assert err.startswith("granmech: error:") and ".npz" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_pack_npz(capsys, tmp_path):
    out = tmp_path / "p.npz"
    rc, stdout, err = run_cli(capsys, "pack", "--dim", "2", "--n", "40", "--diameter", "1e-2", "--pressure",
                              "1e4", *BONDED, "--seed", "1", "--quiet", "--json", "-o", out)
    assert rc == 0, err
    info = json.loads(stdout)
    assert info["n_particles"] == 40
    np.testing.assert_allclose(info["stress"], 1e4 * np.eye(2), rtol=0, atol=1e-8 * 1e4)
    assert info["max_unbalanced_force_ratio"] < 1e-8
    pf = read_packing(str(out))
    assert pf.metadata["law"]["name"] == "bonded" and pf.metadata["seed"] == 1
    # info on the written file uses the stored contact state: the same mean stress
    rc, stdout, _ = run_cli(capsys, "info", out, "--json")
    assert rc == 0
    assert json.loads(stdout)["mean_stress"] == pytest.approx(1e4, rel=1e-8)


def test_yade_clump_column_and_comments(tmp_path):
    path = tmp_path / "c.spheres"
    path.write_text("##PERIODIC:: 1 1 1\n# a comment\n0.1 0.1 0.1 0.11 -1\n\n0.9 0.1 0.1 0.11 -1\n")
    pk = read_packing(str(path)).packing
    assert pk.n_particles == 2 and pk.dim == 3
    cs = detect_contacts(pk)
    assert cs.n_contacts == 1 and tuple(cs.shift[0]) == (-1, 0, 0)
    np.testing.assert_allclose(cs.branch[0], [-0.2, 0, 0], atol=1e-15)


def test_yade_bench_state_file_is_periodic_in_its_hsize_cell(tmp_path, data_dir):
    """A YADE script's state file with the cell as a comment (``# hSize`` and Cell.hSize
    row-major, as shared/yade-bench's iso_N*.txt): periodic in that cell (it was read as a
    finite box, a specimen of other contacts); the YADE 100-sphere packing written that way
    has the contacts of its ##PERIODIC file, and a sheared hSize is the cell's columns."""
    ref = read_packing(str(data_dir / "yade_N100_13digits.spheres")).packing
    h = np.diag(np.diag(ref.cell))
    lines = ["# YADE 2023.02a isotropic periodic packing, N=100 equal spheres",
             "# hSize (row-major, columns = cell base vectors) " + " ".join(f"{v:.13e}" for v in h.ravel()),
             "# coordination Z=2C/N 5.9400"]
    lines += [" ".join(f"{v:.13e}" for v in (*x, r)) for x, r in zip(ref.positions, ref.radii)]
    path = tmp_path / "iso_N100.txt"
    path.write_text("\n".join(lines) + "\n")
    pk = read_packing(str(path)).packing
    assert pk.periodic and pk.dim == 3
    np.testing.assert_array_equal(pk.cell, ref.cell)
    assert detect_contacts(pk).n_contacts == detect_contacts(ref).n_contacts == 297
    sheared = h.copy()
    sheared[0, 1] = 1e-4  # x component of the second base vector
    path.write_text("\n".join([lines[0], "# hSize " + " ".join(f"{v:.13e}" for v in sheared.ravel())] + lines[3:]))
    np.testing.assert_allclose(read_packing(str(path)).packing.cell[:, 1], sheared[:, 1], rtol=1e-12)
    path.write_text("# hSize 1 0 0 0 1 0\n0 0 0 0.1\n")
    with pytest.raises(GranmechError, match="9 finite numbers"):
        read_packing(str(path))


def test_yade_without_header_is_a_box(tmp_path):
    path = tmp_path / "box.txt"
    path.write_text("0 0 1\n3 0 1\n")  # two disks, x y r
    pk = read_packing(str(path)).packing
    assert pk.dim == 2 and not pk.periodic
    np.testing.assert_allclose(pk.origin, [-1, -1])
    np.testing.assert_allclose(pk.cell, np.diag([5.0, 2.0]))


def test_yade_cannot_hold_a_sheared_cell(tmp_path):
    pk = Packing.create([[0.1, 0.1]], 0.01, [[1.0, 0.3], [0.0, 1.0]])
    with pytest.raises(GranmechError, match="orthogonal"):
        write_packing(str(tmp_path / "s.spheres"), pk)


# ----------------------------------------------------------------------------- CLI info/moduli
INFO_KEYS = {"n_particles", "n_contacts", "coordination_number", "void_ratio", "area_or_volume", "rattlers"}


@pytest.mark.parametrize("name", YADE_FILES)
def test_cli_info_json(capsys, data_dir, name):
    rc, out, err = run_cli(capsys, "info", data_dir / name, "--json")
    assert rc == 0
    info = json.loads(out)
    assert INFO_KEYS <= set(info)
    assert info["n_particles"] == 100
    assert info["n_contacts"] == 594  # Table 1 convention: sum over particles
    assert info["n_contact_pairs"] == 297
    assert info["coordination_number"] == pytest.approx(5.94, abs=5e-3)
    assert info["void_ratio"] == pytest.approx(0.587, abs=5e-4)
    assert info["rattlers"] == 2
    assert info["area_or_volume"] == pytest.approx(np.prod(header_lengths(data_dir / name)), rel=1e-12)


def test_cli_info_text(capsys, data_dir):
    rc, out, _ = run_cli(capsys, "info", data_dir / YADE_FILES[0])
    assert rc == 0
    assert "297" in out and "5.940" in out


@pytest.fixture(scope="module")
def yade_probes():
    from conftest import DATA_DIR

    path = DATA_DIR / "yade_N100_probes.csv"
    with open(path) as fh:
        return {row["probe"]: float(row["modulus_Pa"]) for row in csv.DictReader(fh)}


@pytest.mark.parametrize("name", YADE_FILES)
def test_cli_moduli_json_above_yade_relaxed_moduli(capsys, data_dir, yade_probes, name):
    """Uniform strain (affine) moduli are an upper bound of the relaxed ones.

    Measured (13 digits): E_xx, E_yy, E_zz are 26-30% above YADE's probes, G_xy 49%
    above: relaxation (non-affine fluctuations) softens shear more than extension, so
    the bound is 40% for the Young's moduli and 60% for the shear modulus."""
    rc, out, err = run_cli(capsys, "moduli", data_dir / name, *HM_ARGS, "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["method"] == "uniform-strain"
    c = np.array(res["stiffness_tensor"])
    assert c.shape == (3, 3, 3, 3)
    v = np.array(res["voigt_stiffness"])
    assert v.shape == (6, 6)
    np.testing.assert_allclose(v, v.T, rtol=1e-12)
    m = res["moduli"]
    assert {"E_xx", "E_yy", "E_zz", "G_yz", "G_zx", "G_xy", "nu_xy", "nu_yx"} <= set(m)
    for key in ("E_xx", "E_yy", "E_zz"):
        assert yade_probes[key] < m[key] < 1.4 * yade_probes[key], key
    assert yade_probes["G_xy"] < m["G_xy"] < 1.6 * yade_probes["G_xy"]
    # the other entries of the record
    assert res["n_particles"] == 100 and res["n_contact_pairs"] == 297
    assert res["law"]["name"] == "hertz-mindlin"


def test_cli_moduli_text_and_bonded(capsys, data_dir):
    rc, out, err = run_cli(capsys, "moduli", data_dir / YADE_FILES[0], "--law", "bonded", "--kn", "1.75e6",
                           "--ks", "8.8e5", "--json")
    assert rc == 0, err
    res = json.loads(out)
    # bonded: the Voigt-average bulk modulus is exactly sum(kn l^2)/(9V)
    pf = read_packing(str(data_dir / YADE_FILES[0]))
    cs = detect_contacts(pf.packing)
    v = np.array(res["voigt_stiffness"])
    bulk = (v[:3, :3].sum()) / 9
    assert bulk == pytest.approx(1.75e6 * np.sum(cs.branch**2) / (9 * pf.packing.volume), rel=1e-10)
    rc, out, _ = run_cli(capsys, "moduli", data_dir / YADE_FILES[0], *HM_ARGS)
    assert rc == 0 and "E_xx" in out


# ----------------------------------------------------------------------------- CLI errors
def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def outside_box_npz(tmp_path):
    path = tmp_path / "outside.npz"
    np.savez(path, format=np.array("granmech-packing"), version=np.array(1),
             positions=np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]]), radii=np.array([0.1, 0.1]),
             cell=np.eye(3), origin=np.zeros(3), periodic=np.array(False), metadata=np.array("{}"))
    return path


@pytest.mark.parametrize("case", [
    "missing", "garbled", "nan", "negative-radius", "negative-radius-box", "outside-box", "binary",
    "empty", "columns", "bad-extension", "directory", "friction-95", "negative-kn", "nan-kn",
    "missing-parameter", "no-contacts", "overlap-30%", "negative-tolerance",
])
def test_cli_bad_input_is_one_error_line(capsys, tmp_path, case):
    ok = "##PERIODIC:: 0.01 0.01 0.01\n0.002 0.002 0.002 0.001\n0.00398 0.002 0.002 0.001\n"
    if case == "missing":
        argv = ["info", tmp_path / "nope.spheres"]
    elif case == "garbled":
        argv = ["info", write(tmp_path, "g.spheres", "##PERIODIC:: 1 1 1\n0.1 0.2 zero 0.1\n")]
    elif case == "nan":
        argv = ["info", write(tmp_path, "n.spheres", "##PERIODIC:: 1 1 1\n0.1 nan 0.2 0.1\n0.5 0.5 0.5 0.1\n")]
    elif case == "negative-radius":
        argv = ["info", write(tmp_path, "r.spheres", "##PERIODIC:: 1 1 1\n0.1 0.1 0.1 -0.1\n0.5 0.5 0.5 0.1\n")]
    elif case == "negative-radius-box":
        argv = ["info", write(tmp_path, "r.txt", "0.1 0.1 0.1 -0.1\n0.5 0.5 0.5 0.1\n")]
    elif case == "outside-box":
        argv = ["info", outside_box_npz(tmp_path)]
    elif case == "binary":
        path = tmp_path / "b.spheres"
        path.write_bytes(b"\x00\xff\xfe\x89PNG")
        argv = ["info", path]
    elif case == "empty":
        argv = ["info", write(tmp_path, "e.spheres", "# nothing\n")]
    elif case == "columns":
        argv = ["info", write(tmp_path, "c.spheres", "0 0 0 1\n1 1 1\n")]
    elif case == "bad-extension":
        argv = ["info", write(tmp_path, "p.xyz", ok)]
    elif case == "directory":
        (tmp_path / "d.spheres").mkdir()
        argv = ["info", tmp_path / "d.spheres"]
    elif case == "friction-95":
        argv = ["moduli", write(tmp_path, "ok.spheres", ok), "--law", "hertz-mindlin", "--shear-modulus",
                "29e9", "--poisson-ratio", "0.2", "--friction-angle", "95"]
    elif case == "negative-kn":
        argv = ["moduli", write(tmp_path, "ok.spheres", ok), "--law", "bonded", "--kn=-1e6", "--ks", "1e5"]
    elif case == "nan-kn":
        argv = ["moduli", write(tmp_path, "ok.spheres", ok), "--law", "bonded", "--kn", "nan", "--ks", "1e5"]
    elif case == "missing-parameter":
        argv = ["moduli", write(tmp_path, "ok.spheres", ok), "--law", "hertz-mindlin", "--shear-modulus", "29e9"]
    elif case == "no-contacts":
        argv = ["moduli", write(tmp_path, "far.spheres",
                                "##PERIODIC:: 0.01 0.01 0.01\n0.001 0.001 0.001 0.001\n0.005 0.005 0.005 0.001\n"),
                *BONDED]
    elif case == "overlap-30%":
        # centres 1.4 mm apart, radii 1 mm: overlap 0.6 mm = 30% of the diameter
        argv = ["moduli", write(tmp_path, "ov.spheres",
                                "##PERIODIC:: 0.01 0.01 0.01\n0.002 0.002 0.002 0.001\n0.0034 0.002 0.002 0.001\n"),
                *BONDED]
    elif case == "negative-tolerance":
        argv = ["info", write(tmp_path, "ok.spheres", ok), "--contact-tolerance", "-1"]
    rc, out, err = run_cli(capsys, *argv)
    assert_one_line_error(rc, err)
    assert out == ""
    if case == "overlap-30%":
        assert "overlap too large" in err and "30 %" in err
    if case == "no-contacts":
        assert "no contacts" in err
    if case == "friction-95":
        assert "friction" in err


def test_cli_unknown_law_exits_2(capsys, tmp_path):
    path = write(tmp_path, "ok.spheres", "##PERIODIC:: 0.01 0.01 0.01\n0.002 0.002 0.002 0.001\n0.00398 0.002 0.002 0.001\n")
    rc, out, err = run_cli(capsys, "moduli", path, "--law", "plastic", "--kn", "1e6", "--ks", "1e5")
    assert rc == 2
    assert "invalid choice" in err and "Traceback" not in err
    assert out == ""


def test_cli_valid_small_file_works(capsys, tmp_path):
    """The files of the error cases differ from this valid one in one thing only."""
    path = write(tmp_path, "ok.spheres", "##PERIODIC:: 0.01 0.01 0.01\n0.002 0.002 0.002 0.001\n0.00398 0.002 0.002 0.001\n")
    rc, out, err = run_cli(capsys, "info", path, "--json")
    assert rc == 0 and err == ""
    info = json.loads(out)
    assert info["n_contact_pairs"] == 1 and info["rattlers"] == 2
    # a single contact cannot carry every load: a clear error, not a traceback
    rc, out, err = run_cli(capsys, "moduli", path, *BONDED)
    assert_one_line_error(rc, err)
    assert "singular" in err


# ----------------------------------------------------------------------------- run, help, names
def fake_runs(monkeypatch, tmp_path, behaviour):
    """Replace granmech.runs.runner (and the configuration loader) by a stub: the CLI's
    part of `run` without a simulation."""
    import sys
    import types

    calls = []
    stub = types.ModuleType("granmech.runs.runner")
    stub.load_config = lambda path: types.SimpleNamespace(folder=str(tmp_path / "out"), path=path)

    def run(config, resume=False, overwrite=False, progress=None):
        calls.append({"resume": resume, "overwrite": overwrite})
        return behaviour()

    stub.run = run
    monkeypatch.setitem(sys.modules, "granmech.runs.runner", stub)
    monkeypatch.setattr("granmech.runs.runner", stub, raising=False)
    monkeypatch.setattr("granmech.runs.config.load_config", stub.load_config)
    config = tmp_path / "run.toml"
    config.write_text('[packing]\npreset = "A"\n')
    return calls, config


@pytest.mark.parametrize("flags,expected", [([], (False, False)), (["--overwrite"], (False, True)),
                                            (["--resume"], (True, False))])
def test_cli_run_passes_resume_and_overwrite(capsys, monkeypatch, tmp_path, flags, expected):
    calls, config = fake_runs(monkeypatch, tmp_path, lambda: {"simulation": "finished"})
    rc, out, err = run_cli(capsys, "run", config, "--quiet", *flags)
    assert rc == 0, err
    assert (calls[0]["resume"], calls[0]["overwrite"]) == expected
    assert "simulation: finished" in out


def test_cli_run_resume_with_overwrite_is_refused(capsys, monkeypatch, tmp_path):
    calls, config = fake_runs(monkeypatch, tmp_path, lambda: {})
    rc, _, err = run_cli(capsys, "run", config, "--resume", "--overwrite")
    assert_one_line_error(rc, err)
    assert calls == []


def test_cli_run_interrupted_says_how_to_resume(capsys, monkeypatch, tmp_path):
    def interrupted():
        raise KeyboardInterrupt

    _, config = fake_runs(monkeypatch, tmp_path, interrupted)
    rc, _, err = run_cli(capsys, "run", config, "--quiet")
    assert rc == 130
    assert err.strip() == (f'granmech: interrupted; the finished increments are saved: resume with '
                           f'"granmech run {config} --quiet --resume"')  # (the same command, --resume)


@pytest.mark.parametrize("command", ["pack", "info", "moduli", "run", "analyze", "reproduce", "demo"])
def test_cli_help_gives_defaults_and_units(capsys, command):
    rc, out, _ = run_cli(capsys, command, "--help")
    assert rc == 0
    text = " ".join(out.split())
    options = [line for line in out.splitlines() if line.strip().startswith("-") and "--help" not in line]
    assert options
    assert text.count("(default") + text.count("(required)") >= len(options) - text.count("show this help"), text
    if command == "pack":
        assert ".spheres" not in text and ".npz" in text
        for unit in ("Pa", "particles, m", "N/m", "degrees"):
            assert unit in text, unit
    if command == "moduli":
        assert "N m/rad" in text and "simulation method only" in text
    # each command's law defaults say where they come from for it: pack has no packing
    # file, moduli no preset
    if command == "pack":
        assert "packing file's" not in text and "the preset's; required without --preset" in text
        assert "[1e-09, 10]" in text  # --diameter, m
    if command == "moduli":
        assert "preset" not in text and "the packing file's, if it records one" in text
    if command in ("info", "moduli"):
        assert "in [0, 0.01]" in text  # --contact-tolerance


def test_cli_pack_says_it_overwrote_an_existing_file(capsys, tmp_path):
    out = tmp_path / "p.npz"
    argv = ["pack", "--dim", "2", "--n", "40", "--diameter", "1e-2", "--pressure", "1e4", *BONDED, "--seed", "1",
            "--quiet", "-o", out]
    rc, stdout, err = run_cli(capsys, *argv)
    assert rc == 0, err
    assert stdout.splitlines()[0] == f"wrote {out}"
    first = out.read_bytes()
    rc, stdout, err = run_cli(capsys, *argv)
    assert rc == 0, err
    assert stdout.splitlines()[0] == f"overwrote {out}"
    assert read_packing(str(out)).packing.n_particles == 40 and out.read_bytes() != b"" and len(first) > 0


def test_cli_a_closed_stdout_ends_quietly(data_dir):
    """``granmech info FILE | head -0``: the reader is gone before the output is
    written; no 'Broken pipe' error (exit 2) and no message, exit 141 (128 + SIGPIPE)."""
    import os
    import subprocess
    import sys

    read, write_end = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "granmech.cli", "info", str(data_dir / YADE_FILES[0])],
                              stdout=write_end, stderr=subprocess.PIPE, timeout=120)
    finally:
        os.close(write_end)
    assert proc.stderr == b"", proc.stderr
    assert proc.returncode == 141


def test_cli_broken_pipe_in_process(capsys, monkeypatch, data_dir):
    import sys

    class Closed:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", Closed())
    from granmech.cli import main

    assert main(["info", str(data_dir / YADE_FILES[0])]) == 141
    assert capsys.readouterr().err == ""


def test_cli_shows_no_numpy_runtime_warnings(capsys, monkeypatch):
    """A RuntimeWarning raised inside a command does not reach stderr (cli.main
    filters them: the results are checked for finiteness instead)."""
    import granmech.cli as cli

    def noisy(args):
        with np.errstate(all="warn"):
            np.float64(1e308) * np.float64(10.0)
            np.log(np.float64(-1.0))
        print("done")
        return 0

    import warnings

    monkeypatch.setattr(cli, "_cmd_info", noisy)
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")  # (what a plain interpreter would print on stderr)
        rc, out, err = run_cli(capsys, "info", "whatever.spheres")
    assert rc == 0 and out == "done\n" and err == ""
    assert not [w for w in shown if issubclass(w.category, RuntimeWarning)]


def test_cli_version_matches_the_package(capsys):
    from importlib.metadata import version

    rc, out, _ = run_cli(capsys, "--version")
    assert rc == 0 and out.strip() == f"granmech {version('granmech')}"


def test_cli_info_names_both_contact_counts(capsys, data_dir):
    rc, out, _ = run_cli(capsys, "info", data_dir / YADE_FILES[0])
    assert rc == 0
    assert "contact pairs      297" in out
    assert "contact ends       594" in out and "Table 1" in out
    rc, out, _ = run_cli(capsys, "moduli", data_dir / YADE_FILES[0], *BONDED)
    assert rc == 0 and "297 contact pairs" in out.splitlines()[0]


def test_cli_paths_are_printed_normalised(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "p.spheres"
    path.write_text("##PERIODIC:: 0.01 0.01 0.01\n0.002 0.002 0.002 0.001\n0.00398 0.002 0.002 0.001\n")
    rc, out, _ = run_cli(capsys, "info", f"{tmp_path}/sub/./../sub/p.spheres")
    assert rc == 0 and out.splitlines()[0] == "sub/p.spheres"


def test_write_packing_reports_os_errors(tmp_path):
    pk = Packing.create([[0.1, 0.1]], 0.01, np.eye(2))
    with pytest.raises(GranmechError, match="cannot write .*: Not a directory"):
        write_packing("/dev/null/p.npz", pk)
    with pytest.raises(GranmechError, match="cannot write"):
        write_packing(str(tmp_path / "missing" / "p.npz"), pk)


def test_cli_demo_writes_to_a_new_temporary_folder_and_says_where(capsys, tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # mkdtemp creates its folder here
    rc, out, err = run_cli(capsys, "demo", "--quiet")
    assert rc == 0, err
    folders = [p for p in tmp_path.iterdir() if p.name.startswith("granmech-demo-")]
    assert len(folders) == 1 and (folders[0] / "demo-C.npz").exists()
    assert out.splitlines()[-1] == f"the packing is in {folders[0] / 'demo-C.npz'}"
    assert read_packing(str(folders[0] / "demo-C.npz")).packing.n_particles == 95
