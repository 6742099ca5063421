"""LAMMPS and LIGGGHTS packings (granmech.io.lammps): dumps and data files.

The files in data/lammps/ are real LAMMPS output (22 Jul 2025, pair_style granular; see
data/lammps/in.lammps): LAMMPS read granmech's data files, computed the forces of the
packing ("run 0") and wrote the dumps and its pressure tensor.  No LAMMPS is needed here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import cli_result, generate, hm_law
from granmech.contacts import detect_contacts
from granmech.errors import GranmechError
from granmech.io import read_packing, write_packing
from granmech.io.lammps_box import bounds_from_box, box_from_bounds, is_restricted, restricted
from granmech.io.lammps_data import read_data, write_data
from granmech.io.lammps import read_dump, write_dump
from granmech.lattices import simple_cubic
from granmech.mechanics.assembly import stress
from granmech.hypotheses.uniform_strain import uniform_strain_moduli
from granmech.packing import Packing

DATA = Path(__file__).resolve().parent / "data" / "lammps"
LAW = hm_law(3)  # the law of in.lammps: E = 69.6 GPa, nu = 0.2
RTOL = 1e-9


def path(name: str) -> str:
    return str(DATA / name)


def analysis(pk: Packing, law=LAW):
    """Contacts, initial state, uniform-strain stiffness tensor and stress of a packing."""
    contacts = detect_contacts(pk)
    state = law.initial_state(contacts, pk.radii)
    tensor = uniform_strain_moduli(pk, contacts, state, law).tensor
    sigma = stress(contacts.branch, state.forces(contacts.normal), pk.volume)
    return contacts, tensor, sigma


def assert_close_tensor(a, b, rtol=RTOL):
    assert np.abs(a - b).max() <= rtol * np.abs(b).max()


def assert_same_positions(a: Packing, b: Packing, rtol=1e-12):
    """The same particles at the same places, modulo the lattice of ``b``."""
    assert a.n_particles == b.n_particles
    np.testing.assert_allclose(a.radii, b.radii, rtol=1e-15)
    delta = np.linalg.solve(b.cell, (a.positions - b.positions).T).T
    delta -= np.round(delta) if b.periodic else 0.0
    assert np.abs(delta).max() <= rtol


def one_line_error(exc) -> str:
    message = str(exc.value)
    assert "\n" not in message
    return message


# ------------------------------------------------------------------ LAMMPS's dumps against their data files
PAIRS = [  # (packing LAMMPS started from, what LAMMPS wrote, options)
    ("orthogonal.data", "orthogonal.dump", {"frame": 0}),
    ("packing.data", "packing_general.dump", {}),
    ("restricted.data", "packing_restricted.dump", {}),
    ("disks.data", "disks.dump", {}),
]


@pytest.mark.parametrize("source, dump, options", PAIRS)
def test_lammps_dump_is_the_packing_it_started_from(source, dump, options):
    start = read_packing(path(source)).packing
    written = read_packing(path(dump), **options).packing
    assert written.dim == start.dim and written.periodic
    np.testing.assert_allclose(written.cell, start.cell, rtol=0, atol=1e-14 * np.abs(start.cell).max())
    assert_same_positions(written, start)  # sorted by id: LAMMPS wrote them in another order
    law = hm_law(start.dim)
    c_start, tensor_start, _ = analysis(start, law)
    c_written, tensor_written, _ = analysis(written, law)
    assert c_written.n_contacts == c_start.n_contacts > 100
    np.testing.assert_array_equal(c_written.keys(), c_start.keys())
    assert_close_tensor(tensor_written, tensor_start)


def test_the_dumps_are_written_in_another_order_than_the_ids():
    with open(path("packing_general.dump")) as fh:
        ids = [int(line.split()[0]) for line in fh.readlines()[9:]]
    assert sorted(ids) == list(range(1, 121)) and ids != sorted(ids)


@pytest.mark.parametrize("dump, stress_file", [("orthogonal.dump", "stress_orthogonal.txt"),
                                               ("packing_restricted.dump", "stress_packing.txt")])
def test_granmech_stress_of_a_lammps_dump_is_lammps_pressure(dump, stress_file):
    """LAMMPS's pressure tensor of the packing (Hertz, no tangential force at run 0) is
    granmech's stress (Eq. 13, compression positive) of the dump it wrote."""
    pk = read_packing(path(dump), frame=0).packing
    contacts, _, sigma = analysis(pk)
    pxx, pyy, pzz, pxy, pxz, pyz, pairs = np.loadtxt(path(stress_file))
    lammps = np.array([[pxx, pxy, pxz], [pxy, pyy, pyz], [pxz, pyz, pzz]])
    assert_close_tensor(sigma, lammps)
    assert int((contacts.overlap > 0).sum()) == int(pairs)


def test_restricted_dump_is_the_packing_turned():
    """LAMMPS turned granmech's general cell into its restricted form as restricted() does."""
    original = read_packing(path("packing.data")).packing
    turned, rotation = restricted(original)
    np.testing.assert_allclose(rotation, np.loadtxt(path("restricted_rotation.txt")), rtol=0, atol=1e-15)
    dumped = read_packing(path("packing_restricted.dump")).packing
    assert is_restricted(dumped.cell) and is_restricted(turned.cell)
    np.testing.assert_allclose(dumped.cell, turned.cell, rtol=0, atol=1e-14 * np.abs(turned.cell).max())
    assert_same_positions(dumped, turned)
    _, tensor, _ = analysis(original)
    _, tensor_dumped, _ = analysis(dumped)
    turned_tensor = np.einsum("ia,jb,kc,ld,abcd->ijkl", rotation, rotation, rotation, rotation, tensor)
    assert_close_tensor(tensor_dumped, turned_tensor)
    assert not np.allclose(tensor_dumped, tensor, rtol=1e-3)  # the axes did turn


@pytest.mark.parametrize("dump", ["orthogonal_tilt0.dump", "orthogonal_tilted.dump"])
def test_triclinic_dump_of_an_orthogonal_packing(dump):
    """LAMMPS's triclinic box of tilt 0, and one of tilts (lx, -lx, ly) (the same lattice:
    every bounding-box term is non-zero) give the orthogonal dump's packing."""
    ortho = read_packing(path("orthogonal.dump"), frame=0).packing
    tri = read_packing(path(dump)).packing
    assert np.isclose(tri.volume, ortho.volume, rtol=1e-14)
    # the tilts (lx, -lx, ly) are brought within half an edge: the orthogonal cell again
    np.testing.assert_allclose(tri.cell, ortho.cell, rtol=0, atol=1e-15 * np.abs(ortho.cell).max())
    if dump == "orthogonal_tilted.dump":
        lines = Path(path(dump)).read_text().splitlines()
        tilts = [float(lines[k].split()[2]) for k in (5, 6, 7)]
        lx, ly = ortho.cell[0, 0], ortho.cell[1, 1]
        np.testing.assert_allclose(tilts, [lx, -lx, ly], rtol=1e-15)
    assert_same_positions(tri, ortho)
    c_ortho, tensor_ortho, _ = analysis(ortho)
    c_tri, tensor_tri, _ = analysis(tri)
    assert c_tri.n_contacts == c_ortho.n_contacts == 297
    assert_close_tensor(tensor_tri, tensor_ortho)


@pytest.mark.parametrize("dump, reference", [("orthogonal_scaled.lammpstrj", "orthogonal.dump"),
                                             ("orthogonal_unwrapped.dump", "orthogonal.dump"),
                                             ("packing_scaled.dump", "packing_restricted.dump")])
def test_scaled_and_unwrapped_coordinates_give_the_same_packing(dump, reference):
    pk = read_packing(path(dump)).packing
    ref = read_packing(path(reference), frame=0).packing
    assert_same_positions(pk, ref)
    assert analysis(pk)[0].n_contacts == analysis(ref)[0].n_contacts
    assert_close_tensor(analysis(pk)[1], analysis(ref)[1])


def test_unwrapped_dump_lies_outside_its_box():
    """(else the test above would not test unwrapping)"""
    text = Path(path("orthogonal_unwrapped.dump")).read_text().splitlines()
    lx = float(text[5].split()[1])
    assert min(float(line.split()[2]) for line in text[9:]) > lx


def test_frame_selection(tmp_path):
    last = read_packing(path("orthogonal.dump"))
    first = read_packing(path("orthogonal.dump"), frame=0)
    assert last.metadata["timestep"] == 100 and last.metadata["frame"] == 1 and last.metadata["frames"] == 2
    assert first.metadata["timestep"] == 0
    for frame, expected in ((-1, last), (1, last), (-2, first), (0, first)):
        np.testing.assert_array_equal(read_packing(path("orthogonal.dump"), frame=frame).packing.positions,
                                      expected.packing.positions)
    # frame 1: the cell stretched by 0.3 % along x with the atoms
    np.testing.assert_allclose(np.diag(last.packing.cell) / np.diag(first.packing.cell), [1.003, 1, 1], rtol=1e-14)
    assert analysis(last.packing)[0].n_contacts < analysis(first.packing)[0].n_contacts == 297
    for frame in (2, -3):
        with pytest.raises(GranmechError, match=r"frame .* does not exist: the file has 2 frame\(s\)"):
            read_packing(path("orthogonal.dump"), frame=frame)
    npz = str(tmp_path / "p.npz")
    write_packing(npz, first.packing)
    with pytest.raises(GranmechError, match="--frame applies to LAMMPS dumps"):
        read_packing(npz, frame=0)
    with pytest.raises(GranmechError, match="--frame applies to LAMMPS dumps"):
        read_packing(path("packing.data"), frame=-1)


def test_cli_info_frame_option(capsys):
    import json

    rc, out, _ = cli_result(capsys, "info", path("orthogonal.dump"), "--frame", "0", "--json")
    assert rc == 0 and json.loads(out)["n_contact_pairs"] == 297
    rc, out, _ = cli_result(capsys, "info", path("orthogonal.dump"), "--json")
    assert rc == 0 and json.loads(out)["n_contact_pairs"] < 297
    for argv in (("info", path("orthogonal.data"), "--frame", "0"), ("info", path("orthogonal.dump"), "--frame", "5"),
                 ("info", path("orthogonal.dump"), "--frame", "one")):
        rc, _, err = cli_result(capsys, *argv)
        assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_cli_moduli_frame_option(capsys):
    import json

    rc, out, err = cli_result(capsys, "moduli", path("orthogonal.dump"), "--frame", "-2", "--json",
                              "--law", "hertz-mindlin", "--shear-modulus", "29e9", "--poisson-ratio", "0.2",
                              "--friction-angle", "15")
    assert rc == 0, err
    result = json.loads(out)
    assert result["n_contact_pairs"] == 297, "moduli ignores --frame: _cmd_moduli must pass args.frame to _load"
    expected = analysis(read_packing(path("orthogonal.data")).packing)[1]
    assert_close_tensor(np.array(result["stiffness_tensor"]), expected)


# ------------------------------------------------------------------ 2D and periodicity rules
def test_lammps_2d_dump_reads_as_disks_unless_told():
    pf = read_packing(path("disks.dump"))
    assert pf.packing.dim == 2 and pf.packing.n_particles == 60
    three = read_dump(path("disks.dump"), dimension=3).packing
    assert three.dim == 3 and np.all(three.positions[:, 2] == 0.0)
    with pytest.raises(GranmechError, match="dimension must be 2, 3"):
        read_dump(path("disks.dump"), dimension=4)


def test_a_dump_without_z_is_2d(tmp_path):
    disks = read_packing(path("disks.data")).packing
    write_dump(str(tmp_path / "d.dump"), disks)
    text = (tmp_path / "d.dump").read_text().splitlines()
    atoms = ["ITEM: ATOMS id x y radius"] + [" ".join(np.array(line.split())[[0, 2, 3, 5]]) for line in text[9:]]
    (tmp_path / "noz.dump").write_text("\n".join(text[:8] + atoms) + "\n")
    pk = read_packing(str(tmp_path / "noz.dump")).packing
    assert pk.dim == 2
    assert_same_positions(pk, disks)


def test_a_flat_3d_dump_with_a_non_periodic_z_is_3d(tmp_path):
    """The 2D rule needs z periodic: a monolayer between walls stays 3D."""
    pk = Packing.create([[0.5, 0.5, 0.5], [0.7, 0.5, 0.5]], 0.1, np.eye(3), periodic=False)
    write_dump(str(tmp_path / "m.dump"), pk)
    assert read_packing(str(tmp_path / "m.dump")).packing.dim == 3
    pk = Packing.create([[0.5, 0.5, 0.5], [0.7, 0.5, 0.5]], 0.1, np.eye(3), periodic=True)
    write_dump(str(tmp_path / "p.dump"), pk)
    assert read_packing(str(tmp_path / "p.dump")).packing.dim == 2  # documented: flat + periodic z
    assert read_dump(str(tmp_path / "p.dump"), dimension=3).packing.dim == 3


def test_non_periodic_box_and_mixed_box(tmp_path):
    ortho = Path(path("orthogonal_tilt0.dump")).read_text()
    (tmp_path / "ff.dump").write_text(ortho.replace("xy xz yz pp pp pp", "xy xz yz ff fs fm"))
    pk = read_packing(str(tmp_path / "ff.dump")).packing
    assert not pk.periodic
    assert np.all(pk.fractional_positions >= -1e-12) and np.all(pk.fractional_positions <= 1 + 1e-12)
    (tmp_path / "mixed.dump").write_text(ortho.replace("xy xz yz pp pp pp", "xy xz yz pp pp fm"))
    with pytest.raises(GranmechError, match="periodic in x y only; a granmech packing is periodic in every"):
        read_packing(str(tmp_path / "mixed.dump"))


def test_non_periodic_box_is_widened_to_hold_every_centre(tmp_path):
    """A shrink-wrapped face moves only at re-neighbouring: atoms may stand a little out."""
    pk = Packing.create([[0.2, 0.5, 0.5], [0.8, 0.5, 0.5]], 0.1, np.eye(3), periodic=False)
    write_dump(str(tmp_path / "s.dump"), pk)
    text = (tmp_path / "s.dump").read_text().replace("ff ff ff", "ss ss ss").replace("\n0.0 1.0\n", "\n0.3 1.0\n", 1)
    (tmp_path / "s.dump").write_text(text)
    got = read_packing(str(tmp_path / "s.dump")).packing
    assert not got.periodic and np.isclose(got.origin[0], 0.2) and np.isclose(got.cell[0, 0], 0.8)
    np.testing.assert_array_equal(got.positions, pk.positions)


def test_units_item_converts_lengths(tmp_path):
    si = read_packing(path("packing_restricted.dump")).packing
    in_cm = Packing.create(si.positions * 100, si.radii * 100, si.cell * 100, origin=si.origin * 100)
    write_dump(str(tmp_path / "cm.dump"), in_cm)
    text = (tmp_path / "cm.dump").read_text()
    (tmp_path / "cgs.dump").write_text("ITEM: UNITS\ncgs\n" + text)
    cgs = read_packing(str(tmp_path / "cgs.dump")).packing
    np.testing.assert_allclose(cgs.cell, si.cell, rtol=0, atol=1e-15 * np.abs(si.cell).max())
    np.testing.assert_allclose(cgs.radii, si.radii, rtol=1e-15)
    assert_same_positions(cgs, si)
    assert np.isclose(read_packing(str(tmp_path / "cm.dump")).packing.volume, 1e6 * si.volume, rtol=1e-14)
    (tmp_path / "lj.dump").write_text("ITEM: UNITS\nlj\n" + text)
    with pytest.raises(GranmechError, match=r"lj.dump:2: units 'lj'"):
        read_packing(str(tmp_path / "lj.dump"))


def test_time_items_between_frames(tmp_path):
    """dump_modify time yes writes ITEM: TIME before each ITEM: TIMESTEP."""
    text = Path(path("orthogonal.dump")).read_text()
    (tmp_path / "t.dump").write_text(text.replace("ITEM: TIMESTEP", "ITEM: TIME\n0.5\nITEM: TIMESTEP"))
    for frame in (0, -1):
        np.testing.assert_array_equal(read_packing(str(tmp_path / "t.dump"), frame=frame).packing.positions,
                                      read_packing(path("orthogonal.dump"), frame=frame).packing.positions)


# ------------------------------------------------------------------ writing
@pytest.fixture(scope="module")
def generated():
    return generate(3, 60, LAW, 11).packing


def sheared(dim=3) -> Packing:
    cell = np.array([[1.0, 0.3, -0.2], [0.0, 1.1, 0.25], [0.0, 0.0, 0.9]])[:dim, :dim] * 1e-2
    rng = np.random.default_rng(5)
    return Packing.create(rng.random((20, dim)) @ cell.T + 1e-3, rng.uniform(1e-4, 2e-4, 20), cell,
                          origin=np.full(dim, 1e-3))


@pytest.mark.parametrize("kind", ["generated", "restricted", "sheared", "orthogonal", "2d", "2d-sheared"])
@pytest.mark.parametrize("ext", [".data", ".dump"])
def test_write_read_round_trip(tmp_path, generated, kind, ext):
    """A restricted cell is written as it is; a general one (a generated packing's) is
    rotated into the restricted form in a data file, and kept in the general triclinic
    form in a dump."""
    pk = {"generated": lambda: generated, "restricted": lambda: restricted(generated)[0],
          "sheared": sheared, "orthogonal": lambda: simple_cubic(1e-3, 3),
          "2d": lambda: read_packing(path("disks.data")).packing, "2d-sheared": lambda: sheared(2)}[kind]()
    file = str(tmp_path / ("p" + ext))
    write_packing(file, pk)
    back = read_packing(file).packing
    general = not is_restricted(pk.cell)
    expected = restricted(pk)[0] if general and ext == ".data" else pk
    assert back.dim == pk.dim and back.periodic
    np.testing.assert_array_equal(back.radii, pk.radii)
    scale = np.abs(pk.cell).max()
    np.testing.assert_allclose(back.cell, expected.cell, rtol=0, atol=4 * np.finfo(float).eps * scale)
    np.testing.assert_allclose(back.origin, expected.origin, rtol=0, atol=4 * np.finfo(float).eps * scale)
    assert_same_positions(back, expected, rtol=1e-14)
    text = Path(file).read_text()
    general_form = "avec" in text or "abc origin" in text
    assert general_form == (general and ext == ".dump")
    assert ("ROTATED" in text) == (general and ext == ".data")
    assert ("xy xz yz" in text) == (not general_form and bool(np.any(np.triu(expected.cell, 1) != 0)))


def test_generated_cells_are_general_and_restricted_turns_them(generated):
    assert not is_restricted(generated.cell)
    turned, rotation = restricted(generated)
    assert is_restricted(turned.cell)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(turned.cell, rotation @ generated.cell, atol=1e-15 * np.abs(generated.cell).max())
    assert analysis(turned)[0].n_contacts == analysis(generated)[0].n_contacts
    assert np.isclose(np.trace(analysis(turned)[2]), np.trace(analysis(generated)[2]), rtol=1e-12)


def test_data_file_holds_no_periodicity_and_is_read_periodic(tmp_path):
    box = Packing.create([[0.2, 0.5, 0.5], [0.8, 0.5, 0.5]], 0.1, np.eye(3), periodic=False)
    write_data(str(tmp_path / "box.data"), box)
    assert "non-periodic box: boundary f f f" in (tmp_path / "box.data").read_text().splitlines()[0]
    assert read_data(str(tmp_path / "box.data")).packing.periodic


def test_data_file_density_and_style(tmp_path):
    pk = simple_cubic(1e-3, 3)
    write_data(str(tmp_path / "p.data"), pk, density=2650.0)
    atoms = (tmp_path / "p.data").read_text().split("Atoms # sphere\n\n")[1].splitlines()
    diameter = repr(float(2 * pk.radii[0]))
    assert len(atoms) == 27 and all(line.split()[1:4] == ["1", diameter, "2650.0"] for line in atoms)
    with pytest.raises(GranmechError, match="density must be a positive number"):
        write_data(str(tmp_path / "q.data"), pk, density=0.0)


def test_bounding_box_conversion_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(20):
        cell = np.triu(rng.normal(size=(3, 3)))
        cell[np.diag_indices(3)] = rng.uniform(0.5, 2.0, 3)
        origin = rng.normal(size=3)
        bounds, tilt = bounds_from_box(origin, cell)
        o2, c2 = box_from_bounds(bounds, tilt)
        np.testing.assert_allclose(o2, origin, atol=1e-14)
        np.testing.assert_allclose(c2, cell, atol=1e-14)
        # the bounding box holds every corner of the parallelepiped, and touches them
        corners = origin + np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) @ cell.T
        np.testing.assert_allclose(corners.min(axis=0), bounds[:, 0], atol=1e-14)
        np.testing.assert_allclose(corners.max(axis=0), bounds[:, 1], atol=1e-14)


# ------------------------------------------------------------------ malformed files
def _dump_lines():
    return Path(path("orthogonal_tilt0.dump")).read_text().splitlines()


def _replace_value(lines, row, column, value):
    fields = lines[row].split()
    fields[column] = value
    lines[row] = " ".join(fields)
    return lines


BAD_DUMPS = {  # name -> (lines of the file, a piece of the message)
    "no_radius": (lambda l: l[:8] + ["ITEM: ATOMS id type x y z mass"] + l[9:], r":9: no radius or diameter column"),
    "no_id": (lambda l: l[:8] + ["ITEM: ATOMS ident type x y z radius"] + l[9:], r":9: no id column"),
    "no_positions": (lambda l: l[:8] + ["ITEM: ATOMS id type vx vy vz radius"] + l[9:], r":9: no positions"),
    "twice": (lambda l: l[:8] + ["ITEM: ATOMS id type x y z x"] + l[9:], r":9: column\(s\) x appear twice"),
    "truncated": (lambda l: l[:-5], r":104: the frame ends after 95 of its 100 atoms"),
    "half_line": (lambda l: l[:-1] + [" ".join(l[-1].split()[:3])], r":109: atom line has 3 values"),
    "too_many": (lambda l: l[:3] + ["99"] + l[4:], r":109: more lines than the 99 atoms"),
    "text_value": (lambda l: _replace_value(l, 20, 3, "abc"), r":21: not a number"),
    "nan_value": (lambda l: _replace_value(l, 20, 3, "nan"), r":21: NaN or infinite"),
    "zero_radius": (lambda l: _replace_value(l, 20, 5, "0"), r":21: atom \d+ has radius 0 m"),
    "duplicate_id": (lambda l: _replace_value(l, 20, 0, l[21].split()[0]), r":2[12]: atom id \d+ appears twice"),
    "small_box": (lambda l: l[:5] + [" ".join([v if k != 1 else repr(float(v) * 0.3) for k, v in
                                                enumerate(x.split())]) for x in l[5:8]] + l[8:],
                  r"lies at fractional coordinates .* the box does not belong to these atoms"),
    "no_volume": (lambda l: l[:5] + ["0 0 0"] + l[6:], r":5: the box has no volume"),
    "garbled_bounds": (lambda l: l[:5] + ["0 one 0"] + l[6:], r":6: expected box bounds"),
    "garbled_flags": (lambda l: l[:4] + ["ITEM: BOX BOUNDS xy xz yz pf pp pp"] + l[5:], r":5: garbled boundary flag"),
    "atoms_word": (lambda l: l[:2] + ["ITEM: NUMBER OF PARTICLES"] + l[3:], r":3: expected 'ITEM: NUMBER OF ATOMS'"),
    "bad_count": (lambda l: l[:3] + ["many"] + l[4:], r":4: expected the number of atoms"),
    "zero_atoms": (lambda l: l[:3] + ["0"] + l[4:8], r":4: the number of atoms must be at least 1"),
    "header_only": (lambda l: l[:2], r"the file ends before ITEM: NUMBER OF ATOMS"),
    "not_a_dump": (lambda l: ["hello", "world"], r"no 'ITEM: TIMESTEP' line"),
    "preamble": (lambda l: ["# comment"] + l, r":1: not a LAMMPS dump frame"),
    "empty": (lambda l: [], r"no 'ITEM: TIMESTEP' line"),
}


@pytest.fixture(scope="module")
def bad_dumps(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad_dumps")
    files = {}
    for name, (make, _) in BAD_DUMPS.items():
        files[name] = folder / f"{name}.dump"
        files[name].write_text("\n".join(make(_dump_lines())) + "\n")
    scaled = Path(path("orthogonal_scaled.lammpstrj")).read_text().splitlines()
    files["scaled_far"] = folder / "scaled_far.lammpstrj"
    files["scaled_far"].write_text("\n".join(_replace_value(scaled, 12, 2, "1.6")) + "\n")
    return files


@pytest.mark.parametrize("name", [*BAD_DUMPS, "scaled_far"])
def test_malformed_dump_one_line_error(bad_dumps, name, capsys):
    expected = BAD_DUMPS[name][1] if name in BAD_DUMPS else r":13: atom \d+ lies at fractional coordinates \(1.6,"
    file = str(bad_dumps[name])
    with pytest.raises(GranmechError, match=expected) as exc:
        read_packing(file)
    assert one_line_error(exc).startswith(file)
    rc, out, err = cli_result(capsys, "info", file)
    assert rc == 2 and out == "" and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and err.startswith("granmech: error: " + file)


def test_a_truncated_last_frame_leaves_the_earlier_ones(tmp_path):
    lines = Path(path("orthogonal.dump")).read_text().splitlines()
    (tmp_path / "cut.dump").write_text("\n".join(lines[:-30]) + "\n")
    with pytest.raises(GranmechError, match=r"frame 1 of 2\); the file is truncated .* choose an earlier frame"):
        read_packing(str(tmp_path / "cut.dump"))
    np.testing.assert_array_equal(read_packing(str(tmp_path / "cut.dump"), frame=0).packing.positions,
                                  read_packing(path("orthogonal.dump"), frame=0).packing.positions)


def _data_lines():
    return Path(path("orthogonal.data")).read_text().splitlines()


BAD_DATA = {
    "no_atoms_line": (lambda l: [x for x in l if not x.endswith(" atoms")], "no 'N atoms' line"),
    "no_zlo": (lambda l: [x for x in l if "zlo" not in x], "the header has no 'zlo zhi' line"),
    "no_section": (lambda l: [x.replace("100 atoms", "5 atoms") for x in l[:9]], "no Atoms section"),
    "atomic": (lambda l: [x.replace("Atoms # sphere", "Atoms # atomic") for x in l], ":10: Atoms section of atom "
                                                                                      "style 'atomic'"),
    "columns": (lambda l: l[:12] + [" ".join(l[12].split()[:5])] + l[13:], ":13: an atom_style sphere line has 7"),
    "truncated": (lambda l: l[:-10], ":"),
    "next_section": (lambda l: l[:-10] + ["", "Velocities", ""] + l[-10:], "the Atoms section ends after 90 of "
                                                                           "the 100 atoms"),
    "text": (lambda l: _replace_value(l, 12, 4, "x"), ":13: not a number"),
    "huge_count": (lambda l: [x.replace("100 atoms", "100000000000 atoms") for x in l], "more than the file has"),
    "far_atom": (lambda l: _replace_value(l, 12, 4, "1.0"), ":13: atom 2 lies at fractional coordinates"),
}


@pytest.mark.parametrize("name", list(BAD_DATA))
def test_malformed_data_file_one_line_error(tmp_path, name, capsys):
    make, expected = BAD_DATA[name]
    file = tmp_path / f"{name}.data"
    file.write_text("\n".join(make(_data_lines())) + "\n")
    with pytest.raises(GranmechError, match=expected) as exc:
        read_packing(str(file))
    assert one_line_error(exc).startswith(str(file))
    rc, _, err = cli_result(capsys, "info", str(file))
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_data_file_image_flags_and_comments(tmp_path):
    lines = _data_lines()
    lines = [x + " 1 -2 0  # image flags" if len(x.split()) == 7 else x for x in lines]
    lines.insert(3, "# a comment line in the header")
    (tmp_path / "img.data").write_text("\n".join(lines) + "\n\nVelocities\n\n1 0 0 0 0 0 0\n")
    np.testing.assert_array_equal(read_packing(str(tmp_path / "img.data")).packing.positions,
                                  read_packing(path("orthogonal.data")).packing.positions)


# ------------------------------------------------------------------ never another exception
@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(edits=st.lists(st.tuples(st.integers(0, 30), st.integers(0, 6),
                                st.sampled_from(["", "x", "nan", "-1", "0", "1e999", "2", "ITEM: ATOMS id",
                                                 "ITEM: TIMESTEP", "pp", "xy", "1.5", "-0.7", "\u00e9"])),
                      min_size=1, max_size=4),
       cut=st.integers(0, 40), ext=st.sampled_from([".dump", ".data"]))
def test_mutated_files_read_or_refuse(tmp_path_factory, edits, cut, ext):
    """A real file with a few tokens replaced and lines cut: read, or GranmechError."""
    source = _dump_lines()[:30] if ext == ".dump" else _data_lines()[:32]
    lines = [line.split() for line in source]
    for row, column, value in edits:
        fields = lines[row % len(lines)]
        if fields:
            fields[column % len(fields)] = value
        else:
            fields.append(value)
    text = "\n".join(" ".join(fields) for fields in lines[:len(lines) - cut % 5])
    if ext == ".dump":
        text = text.replace("NUMBER OF ATOMS\n100", "NUMBER OF ATOMS\n21")
    else:
        text = text.replace("100 atoms", "20 atoms")
    file = tmp_path_factory.mktemp("mutated") / ("m" + ext)
    file.write_text(text + "\n", encoding="utf-8")
    try:
        pf = read_packing(str(file))
    except GranmechError as exc:
        assert "\n" not in str(exc)
        return
    pk = pf.packing
    assert np.all(np.isfinite(pk.positions)) and np.all(pk.radii > 0) and abs(np.linalg.det(pk.cell)) > 0
