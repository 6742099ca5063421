"""Writing LAMMPS data files: the restricted triclinic form, LAMMPS's tilt limits, and
``granmech pack -o FILE.data`` against the .npz of the same command and seed.

LAMMPS reads a triclinic box only in its restricted form (``a`` along x, ``b`` in the xy
plane, ``c`` with positive z; LAMMPS 2024 also reads the general form, which it rotates
itself).  A generated packing's cell is general, so the data file holds the packing
rotated rigidly: every comparison here is up to that rotation, which the file's header
gives.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import cli_result, generate, hm_law
from granmech import io
from granmech.contacts import detect_contacts
from granmech.io import read_packing, write_packing
from granmech.io.lammps_box import is_restricted, restricted, within_tilt_limits
from granmech.io.lammps_data import write_data
from granmech.hypotheses.uniform_strain import uniform_strain_moduli
from granmech.packing import Packing

ROOT = Path(__file__).resolve().parents[1]
RTOL = 1e-9
BONDED = ["--law", "bonded", "--kn", "1e7", "--ks", "5e6"]
HM = ["--law", "hertz-mindlin", "--shear-modulus", "29e9", "--poisson-ratio", "0.2", "--friction-angle", "15"]
#: small, fast generations: two-size disks (no crystal) and packing C's spheres
PACKS = {
    "2d": (["--dim", "2", "--n", "40", "--diameter", "1e-2", "--pressure", "1e4", "--size-ratio", "0.7",
            "--small-fraction", "0.5", *BONDED], BONDED),
    "3d": (["--preset", "C", "--n", "40"], HM),
}


# ------------------------------------------------------------------ helpers
def header(text: str) -> list[str]:
    """The lines before the Atoms section."""
    return text.split("\nAtoms")[0].splitlines()


def rotation_of(text: str) -> np.ndarray | None:
    """R of the header comment ``x_file = R x_granmech, R by rows: ...``, or None."""
    match = re.search(r"R by rows: ([^\n]*)", text)
    if match is None:
        return None
    return np.array([[float(v) for v in row.split()] for row in match.group(1).split(" / ")])


def box_of(text: str) -> tuple[np.ndarray, np.ndarray]:
    """lo (3,) and the 3x3 cell of a restricted header."""
    values = {}
    for line in header(text):
        body = line.split("#")[0].split()
        if body[-2:] in (["xlo", "xhi"], ["ylo", "yhi"], ["zlo", "zhi"]):
            values[body[-2]] = (float(body[0]), float(body[1]))
        if body[-3:] == ["xy", "xz", "yz"]:
            values["tilt"] = tuple(float(v) for v in body[:3])
    xy, xz, yz = values.get("tilt", (0.0, 0.0, 0.0))
    lo = np.array([values[k][0] for k in ("xlo", "ylo", "zlo")])
    hi = np.array([values[k][1] for k in ("xlo", "ylo", "zlo")])
    cell = np.array([[hi[0] - lo[0], xy, xz], [0.0, hi[1] - lo[1], yz], [0.0, 0.0, hi[2] - lo[2]]])
    return lo, cell


def turned(tensor: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    return np.einsum("ia,jb,kc,ld,abcd->ijkl", rotation, rotation, rotation, rotation, tensor)


def kelvin(tensor: np.ndarray) -> np.ndarray:
    """The stiffness (made minor symmetric) as a matrix on the orthonormal basis of
    symmetric tensors (Kelvin/Mandel: shear entries scaled by sqrt 2): its eigenvalues
    are rotation invariants, unlike the Voigt matrix's."""
    d = tensor.shape[0]
    tensor = (tensor + tensor.transpose(1, 0, 2, 3) + tensor.transpose(0, 1, 3, 2) + tensor.transpose(1, 0, 3, 2)) / 4
    pairs = [(i, i) for i in range(d)] + [(i, j) for i in range(d) for j in range(i + 1, d)]
    scale = [1.0 if i == j else np.sqrt(2.0) for i, j in pairs]
    return np.array([[scale[a] * scale[b] * tensor[i, j, k, l] for b, (k, l) in enumerate(pairs)]
                     for a, (i, j) in enumerate(pairs)])


def bulk(tensor: np.ndarray) -> float:
    d = tensor.shape[0]
    return float(np.einsum("iijj->", tensor)) / d**2


def assert_close_tensor(a, b, rtol=RTOL):
    assert np.abs(a - b).max() <= rtol * np.abs(b).max()


def assert_same_positions(a: Packing, b: Packing, rtol=1e-12):
    """The same particles at the same places, modulo the lattice of ``b``."""
    assert a.n_particles == b.n_particles
    delta = np.linalg.solve(b.cell, (a.positions - b.positions).T).T
    delta -= np.round(delta) if b.periodic else 0.0
    assert np.abs(delta).max() <= rtol


def tensor_of(pk: Packing, law) -> np.ndarray:
    contacts = detect_contacts(pk)
    return uniform_strain_moduli(pk, contacts, law.initial_state(contacts, pk.radii), law).tensor


@pytest.fixture(scope="module")
def spheres():
    law = hm_law(3)
    return generate(3, 60, law, 11).packing, law


@pytest.fixture(scope="module")
def disks():
    law = hm_law(2)
    return generate(2, 60, law, 3).packing, law


def large_tilt(pk: Packing) -> Packing:
    """The same periodic packing in a basis of the same lattice tilted beyond LAMMPS's
    limits (``c + b - a``, ``b + a``: unit upper triangular, so the same rotation makes
    it restricted)."""
    u = np.eye(pk.dim)
    u[0, 1] = 1.0
    if pk.dim == 3:
        u[0, 2], u[1, 2] = -1.0, 1.0
    return Packing.create(pk.positions, pk.radii, pk.cell @ u, True, pk.origin)


# ------------------------------------------------------------------ the writer
def test_a_general_cell_is_rotated_into_the_restricted_form_and_the_header_says_so(tmp_path, spheres):
    pk, law = spheres
    assert not is_restricted(pk.cell)
    file = tmp_path / "p.data"
    write_data(str(file), pk)
    text = file.read_text()
    lines = header(text)
    assert any("ROTATED" in line and "restricted" in line for line in lines if line.startswith("#"))
    assert any(line.startswith("#") and "contact forces" in line for line in lines)
    assert "avec" not in text and "abc origin" not in text and "xy xz yz" in text
    # every header line after the title is blank, a comment, or a LAMMPS keyword line
    for line in lines[1:]:
        body = line.split("#")[0].split()
        assert not body or body[-1] in ("atoms", "types", "xhi", "yhi", "zhi", "yz"), line
    rotation = rotation_of(text)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(rotation, restricted(pk)[1], rtol=0, atol=0)  # printed with repr: exact
    back = read_packing(str(file)).packing
    assert is_restricted(back.cell)
    np.testing.assert_allclose(back.cell, rotation @ pk.cell, rtol=0, atol=1e-15 * np.abs(pk.cell).max())
    assert_same_positions(back, pk.rotated(rotation))
    np.testing.assert_array_equal(back.radii, pk.radii)
    c_back, c_pk = detect_contacts(back), detect_contacts(pk)
    assert c_back.n_contacts == c_pk.n_contacts > 100
    assert_close_tensor(tensor_of(back, law), turned(tensor_of(pk, law), rotation))


def test_general_true_keeps_the_axes_in_the_general_triclinic_form(tmp_path, spheres):
    pk, _ = spheres
    file = tmp_path / "g.data"
    write_data(str(file), pk, general=True)
    text = file.read_text()
    assert "avec" in text and "abc origin" in text and "ROTATED" not in text and rotation_of(text) is None
    back = read_packing(str(file)).packing
    np.testing.assert_allclose(back.cell, pk.cell, rtol=0, atol=4 * np.finfo(float).eps * np.abs(pk.cell).max())
    assert_same_positions(back, pk, rtol=1e-14)


def test_a_restricted_cell_is_written_as_it_is(tmp_path, spheres):
    pk = restricted(spheres[0])[0]
    file = tmp_path / "r.data"
    write_data(str(file), pk)
    text = file.read_text()
    assert "ROTATED" not in text and "tilted beyond" not in text
    lo, cell = box_of(text)
    np.testing.assert_array_equal(cell, pk.cell)  # 17 digits: every number reads back exactly
    np.testing.assert_array_equal(lo, pk.origin)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("general", [False, True], ids=["restricted", "general"])
def test_tilts_beyond_lammps_limits_are_brought_within_them(tmp_path, spheres, disks, dim, general):
    """LAMMPS's limits (|xy|, |xz| <= lx/2, |yz| <= ly/2; LIGGGHTS and LAMMPS before
    2023 refuse more without 'box tilt large'): the same lattice with smaller tilts."""
    pk, law = spheres if dim == 3 else disks
    reference = restricted(pk)[0]  # the restricted cell, tilts small (a generated cell is near cubic)
    skewed = large_tilt(pk if general else reference)
    file = tmp_path / "t.data"
    write_data(str(file), skewed)
    text = file.read_text()
    assert "tilted beyond LAMMPS's limits" in text
    assert ("ROTATED" in text) == general
    lo, cell = box_of(text)
    (lx, ly, _), (xy, xz, yz) = np.diag(cell), (cell[0, 1], cell[0, 2], cell[1, 2])
    assert abs(xy) <= lx / 2 and abs(xz) <= lx / 2 and abs(yz) <= ly / 2
    if dim == 2:
        assert xz == yz == 0.0 and lo[2] == -0.5 and cell[2, 2] == 1.0
    # the same lattice: an integer basis change of determinant 1
    change = np.linalg.solve(reference.cell, cell[:dim, :dim])
    np.testing.assert_allclose(change, np.rint(change), rtol=0, atol=1e-12)
    assert round(np.linalg.det(np.rint(change))) == 1
    back = read_packing(str(file)).packing
    assert_same_positions(back, reference)
    assert detect_contacts(back).n_contacts == detect_contacts(reference).n_contacts
    assert_close_tensor(tensor_of(back, law), tensor_of(reference, law))


def test_within_tilt_limits_leaves_small_tilts_and_boxes_alone(spheres):
    pk = spheres[0]
    assert within_tilt_limits(pk) == (pk, False)
    box = Packing.create([[0.5, 0.5, 0.5]], 0.1, np.array([[1.0, 0.9, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
                         periodic=False)
    assert within_tilt_limits(box) == (box, False)  # a box is no lattice: LAMMPS sets no limit there


def test_a_non_periodic_box_with_a_large_tilt_is_written_as_it_is(tmp_path):
    cell = np.array([[1.0, 0.9, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    box = Packing.create([[0.95, 0.5, 0.5], [1.2, 0.6, 0.4]], 0.1, cell, periodic=False)
    write_data(str(tmp_path / "box.data"), box)
    text = (tmp_path / "box.data").read_text()
    assert "tilted beyond" not in text and "boundary f f f" in text.splitlines()[0]
    np.testing.assert_array_equal(box_of(text)[1], cell)


# ------------------------------------------------------------------ granmech pack -o FILE.data
@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    """Each PACKS case written by granmech pack to .npz and to .data (same seed)."""
    from granmech.cli import main

    folder = tmp_path_factory.mktemp("packed")
    files = {}
    for name, (argv, _) in PACKS.items():
        for ext in (".npz", ".data"):
            out = folder / f"{name}{ext}"
            assert main(["pack", *argv, "--seed", "3", "--quiet", "--json", "-o", str(out)]) == 0
            files[name, ext] = out
    return files


@pytest.mark.parametrize("name", list(PACKS))
def test_pack_data_file_is_the_npz_packing_up_to_a_rotation(capsys, packed, name):
    """Same radii, contacts and uniform-strain moduli as the .npz of the same command
    and seed: rotation invariants as they are, the tensors once turned by the header's R."""
    capsys.readouterr()
    npz, data = packed[name, ".npz"], packed[name, ".data"]
    a, b = read_packing(str(npz)).packing, read_packing(str(data)).packing
    dim = a.dim
    assert b.dim == dim == (2 if name == "2d" else 3) and b.periodic and is_restricted(b.cell)
    np.testing.assert_array_equal(b.radii, a.radii)
    text = data.read_text()
    rotation = rotation_of(text)
    assert rotation is not None and rotation.shape == (dim, dim)  # generated cells are general
    np.testing.assert_allclose(b.cell, rotation @ a.cell, rtol=0, atol=1e-14 * np.abs(a.cell).max())
    assert_same_positions(b, a.rotated(rotation))
    # contacts: the same count and the same pairs
    ca, cb = detect_contacts(a), detect_contacts(b)
    assert cb.n_contacts == ca.n_contacts > 2 * a.n_particles
    pairs = lambda c: sorted(zip(np.minimum(c.i, c.j).tolist(), np.maximum(c.i, c.j).tolist()))  # noqa: E731
    assert pairs(cb) == pairs(ca)
    # the uniform-strain moduli of granmech moduli on each file
    law_args = PACKS[name][1]
    results = {}
    for file in (npz, data):
        rc, out, err = cli_result(capsys, "moduli", file, "--json", *law_args)
        assert rc == 0, err
        results[file.suffix] = json.loads(out)
    ta, tb = (np.array(results[ext]["stiffness_tensor"]) for ext in (".npz", ".data"))
    assert_close_tensor(tb, turned(ta, rotation))
    assert bulk(tb) == pytest.approx(bulk(ta), rel=RTOL)
    ea, eb = np.linalg.eigvalsh(kelvin(ta)), np.linalg.eigvalsh(kelvin(tb))
    np.testing.assert_allclose(eb, ea, rtol=0, atol=RTOL * np.abs(ea).max())
    assert results[".data"]["n_contact_pairs"] == results[".npz"]["n_contact_pairs"]
    assert results[".data"]["mean_stress"] == pytest.approx(results[".npz"]["mean_stress"], rel=RTOL)


def test_pack_2d_data_file_layout(packed):
    """LAMMPS dimension 2: atoms at z = 0, a z box from -0.5 to 0.5, no z tilt; lines
    'id type diameter density x y z' (atom_style sphere)."""
    text = packed["2d", ".data"].read_text()
    lo, cell = box_of(text)
    assert lo[2] == -0.5 and cell[2, 2] == 1.0 and cell[0, 2] == cell[1, 2] == 0.0
    atoms = text.split("Atoms # sphere\n\n")[1].splitlines()
    assert len(atoms) == 40
    for k, line in enumerate(atoms):
        fields = line.split()
        assert len(fields) == 7 and fields[0] == str(k + 1) and fields[1] == "1" and float(fields[6]) == 0.0
    assert text.splitlines()[0].startswith("LAMMPS data file from granmech: 2D, atom_style sphere, units si")


@pytest.mark.parametrize("json_flag", [False, True])
def test_pack_data_says_what_the_file_holds_on_stderr(capsys, tmp_path, json_flag):
    out = tmp_path / "p.data"
    rc, stdout, err = cli_result(capsys, "pack", *PACKS["2d"][0], "--seed", "1", "--quiet",
                                 *(["--json"] if json_flag else []), "-o", out)
    assert rc == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("granmech: note: ")
    for words in (str(out), "LAMMPS data file", "positions, diameters and the cell", "rotated",
                  "restricted triclinic", "contact forces are kept only in .npz"):
        assert words in lines[0], words
    if json_flag:
        assert json.loads(stdout)["n_particles"] == 40
    else:
        assert stdout.splitlines()[0] == f"wrote {out}"
    assert read_packing(str(out)).packing.n_particles == 40


@pytest.mark.parametrize("output, words", [
    ("p.dump", ["-o must end in .npz", ".data", "p.dump"]),
    ("p", ["-o must end in .npz", ".data"]),
    ("p.vtk", ["-o must end in .npz", ".data"]),
    ("p.spheres", ["sheared periodic cell", "YADE text cannot hold", "write .npz or .data"]),
    ("p.txt", ["YADE text cannot hold", ".data"]),
    ("p.dat", ["YADE text cannot hold", ".data"]),
])
def test_pack_output_extensions_refused_at_once(capsys, tmp_path, output, words):
    out = tmp_path / output
    rc, stdout, err = cli_result(capsys, "pack", *PACKS["2d"][0], "--quiet", "-o", out)
    assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for word in words:
        assert word in err, (word, err)
    assert not out.exists()


def test_pack_data_upper_case_extension(capsys, tmp_path):
    out = tmp_path / "P.DATA"
    rc, _, err = cli_result(capsys, "pack", *PACKS["2d"][0], "--quiet", "-o", out)
    assert rc == 0, err
    assert read_packing(str(out)).packing.n_particles == 40


def test_demo_writes_npz_only_and_says_how_to_get_a_data_file(capsys, tmp_path):
    out = tmp_path / "demo.data"
    rc, _, err = cli_result(capsys, "demo", "--quiet", "-o", out)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "granmech pack --preset C -o" in err and ".npz" in err and not out.exists()
    rc, _, err = cli_result(capsys, "demo", "--quiet", "-o", tmp_path / "demo.dump")
    assert rc == 2 and "-o must end in .npz" in err and ".data" not in err


def test_pack_help_names_both_output_formats(capsys):
    rc, out, _ = cli_result(capsys, "pack", "--help")
    text = " ".join(out.split())
    assert rc == 0 and ".npz" in text and ".data" in text and "LAMMPS data file" in text and "rotated" in text


# ------------------------------------------------------------------ every place a packing file is accepted
def test_the_run_configuration_lists_every_packing_extension():
    """packing.file's description comes from granmech.io.FORMATS (one source of
    truth), and docs/configuration.md shows it."""
    from granmech.runs.config import SCHEMA, describe_schema

    doc = SCHEMA["packing"]["file"].doc
    for ext in io.FORMATS:
        assert ext in doc, ext
    assert io.describe_extensions(last_frame=True) in doc
    for name in ("YADE text", "LAMMPS/LIGGGHTS dump", "LAMMPS data file"):
        assert name in doc
    row = next(line for line in describe_schema().splitlines() if line.startswith("| `packing.file`"))
    assert row in (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")


def test_describe_extensions_groups_formats_in_order():
    assert io.describe_extensions() == (".npz (granmech's own), .spheres/.txt/.dat (YADE text), "
                                        ".dump/.lammpstrj (LAMMPS/LIGGGHTS dump), "
                                        ".data (LAMMPS data file, atom_style sphere)")
    assert "(LAMMPS/LIGGGHTS dump; its last frame)" in io.describe_extensions(last_frame=True)


@pytest.mark.parametrize("page", ["README.md", "docs/formats.md", "docs/sweep.md"])
def test_the_docs_list_every_packing_extension(page):
    text = (ROOT / page).read_text(encoding="utf-8")
    for ext in io.FORMATS:
        assert f"`{ext}`" in text or f"{ext}`" in text or f"/{ext}" in text, (page, ext)
    if page != "docs/sweep.md":
        assert "--frame" in text


@pytest.mark.parametrize("command", ["info", "moduli"])
def test_info_and_moduli_help_name_every_extension_and_frame(capsys, command):
    rc, out, _ = cli_result(capsys, command, "--help")
    text = " ".join(out.split())
    assert rc == 0 and "--frame" in text
    for ext in io.FORMATS:
        assert ext in text, ext


def test_write_packing_dispatches_data_to_the_rotating_writer(tmp_path, spheres):
    pk = spheres[0]
    write_packing(str(tmp_path / "w.data"), pk)
    assert "ROTATED" in (tmp_path / "w.data").read_text()
