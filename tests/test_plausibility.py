"""granmech.plausibility: one check of a packing, met by every command that reads one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import bonded_law, cli_result, generate
from granmech.errors import GranmechError
from granmech.io import read_packing, write_packing
from granmech.laws import check_overlaps
from granmech.packing import Packing
from granmech.plausibility import MAX_OVERLAP_FRACTION, MIN_CENTRE_DISTANCE_FRACTION, check_packing

YADE = Path(__file__).resolve().parents[1] / "src" / "granmech" / "data" / "yade_N100_13digits.spheres"
BONDED = ["--law", "bonded", "--kn", "1.75e6", "--ks", "8.8e5"]


def _rows(path: Path):
    lines = path.read_text().splitlines()
    return lines[0], [line.split() for line in lines[1:]]


def _write(path: Path, header: str, rows) -> str:
    path.write_text(header + "\n" + "".join(" ".join(row) + "\n" for row in rows))
    return str(path)


@pytest.fixture
def scaled(tmp_path) -> str:
    """YADE's 100 spheres with every radius times 1.5 (void ratio -0.53, Z 14.8)."""
    header, rows = _rows(YADE)
    return _write(tmp_path / "scaled.spheres", header, [r[:3] + [repr(1.5 * float(r[3]))] for r in rows])


@pytest.fixture
def duplicated(tmp_path) -> str:
    """YADE's 100 spheres and its first sphere again: particles 0 and 100 coincide."""
    header, rows = _rows(YADE)
    return _write(tmp_path / "duplicated.spheres", header, rows + [rows[0]])


def _error(capsys, *argv) -> str:
    rc, out, err = cli_result(capsys, *argv)
    assert rc == 2 and out == "" and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("granmech: error: "), err
    return lines[0]


def _run_config(tmp_path: Path, packing: str) -> str:
    path = tmp_path / "run.toml"
    path.write_text(f'[packing]\nfile = {json.dumps(packing)}\n[law]\nname = "bonded"\nkn = 1.75e6\nks = 8.8e5\n'
                    '[loading]\nconfinement = 69000.0\nincrement = 1000.0\nmax_stress_ratio = 1.5\n'
                    f'[output]\nfolder = {json.dumps(str(tmp_path / "run"))}\n')
    return str(path)


def test_scaled_radii_are_refused_by_info_moduli_and_run_with_one_message(capsys, tmp_path, scaled):
    """The same line from each command: the file, the worst pair, the value and the limit."""
    messages = {
        "info": _error(capsys, "info", scaled),
        "moduli": _error(capsys, "moduli", scaled, *BONDED),
        "run": _error(capsys, "run", _run_config(tmp_path, scaled), "--quiet"),
    }
    assert len(set(messages.values())) == 1, messages
    line = messages["info"]
    assert "scaled.spheres: overlap too large: particles " in line
    assert f"of the smaller diameter (limit {100 * MAX_OVERLAP_FRACTION:g} %)" in line
    value = float(line.split(" overlap by ")[1].split(" %")[0])
    assert value == pytest.approx(100 / 3, abs=0.5)  # touching pairs: 0.5 (R_i+R_j) of 1.5 (R_i+R_j)
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").rglob("*.npz"))


def test_a_duplicated_particle_is_refused(capsys, duplicated):
    line = _error(capsys, "info", duplicated)
    assert "duplicated.spheres: particles 0 and 100 have centres 0 m apart" in line
    assert f"(at least {MIN_CENTRE_DISTANCE_FRACTION:g} is a distinct particle)" in line
    assert _error(capsys, "moduli", duplicated, *BONDED) == line


def test_a_nan_position_is_refused(capsys, tmp_path):
    header, rows = _rows(YADE)
    rows[3][1] = "nan"
    path = _write(tmp_path / "nan.spheres", header, rows)
    line = _error(capsys, "info", path)
    assert "nan.spheres" in line and "NaN" in line
    # and a packing in memory that bypassed Packing.create
    pk = read_packing(str(YADE)).packing
    positions = pk.positions.copy()
    positions[3, 1] = np.nan
    with pytest.raises(GranmechError, match=r"the positions contain NaN or infinite values \(particle 3\)"):
        check_packing(Packing(positions, pk.radii, pk.cell, True, pk.origin))


def test_non_positive_radius_and_negative_void_ratio_in_memory():
    pk = read_packing(str(YADE)).packing
    radii = pk.radii.copy()
    radii[7] = 0.0
    with pytest.raises(GranmechError, match="particle 7 has radius 0 m"):
        check_packing(Packing(pk.positions, radii, pk.cell, True, pk.origin))
    # a simple cubic lattice of spheres whose diameter is 1.32 spacings: each overlap is
    # 0.242 of the diameter, inside the limit, but the spheres fill 1.2 cells each
    sites = np.stack(np.meshgrid(*[np.arange(3.0)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    squeezed = Packing.create(sites, 0.66, np.full(3, 3.0))
    with pytest.raises(GranmechError, match=r"the void ratio is -0.1696, below 0"):
        check_packing(squeezed)


def test_the_limit_is_the_contact_laws_limit():
    """check_overlaps (for packings in memory) says the same limit and the same pair text."""
    pk = read_packing(str(YADE)).packing
    from granmech.contacts import detect_contacts

    big = Packing.create(pk.positions, 1.5 * pk.radii, pk.cell)
    with pytest.raises(GranmechError) as law_error:
        check_overlaps(detect_contacts(big), big.radii, "bonded")
    with pytest.raises(GranmechError) as file_error:
        check_packing(big, "x")
    law_text = str(law_error.value).split(": ", 1)[1].split(";")[0]
    assert law_text in str(file_error.value)
    assert f"(limit {100 * MAX_OVERLAP_FRACTION:g} %)" in law_text


def test_every_shipped_and_test_packing_still_loads():
    root = Path(__file__).resolve().parents[1]
    files = [YADE, *sorted((root / "tests" / "data" / "lammps").glob("*.d*")),
             *sorted((root / "tests" / "data" / "lammps").glob("*.lammpstrj"))]
    shared = Path("/work/shared/data")
    files += sorted(shared.glob("*.spheres")) if shared.is_dir() else []
    assert len(files) >= 10
    for path in files:
        assert read_packing(str(path)).packing.n_particles > 0, path


def test_a_generated_packing_is_accepted(capsys, tmp_path):
    res = generate(2, 40, bonded_law(), seed=2)
    path = tmp_path / "gen.npz"
    write_packing(str(path), res.packing, res.contacts, res.state)
    rc, out, err = cli_result(capsys, "info", path, "--json")
    assert rc == 0 and err == ""
    assert json.loads(out)["void_ratio"] > 0


def test_the_generator_refuses_what_a_reader_would(capsys, tmp_path):
    """At the high end of the plausible pressures a dense 2D packing has a negative void
    ratio: `pack` says so, with the same check, instead of writing a file `info` refuses."""
    line = _error(capsys, "pack", "--dim", "2", "--n", "60", "--diameter", "1e-3", "--pressure", "9.5e4",
                  *BONDED[:2], "--kn", "1e6", "--ks", "5e5", "--quiet", "-o", tmp_path / "dense.npz")
    assert line.startswith("granmech: error: the generated packing: the void ratio is -")
    assert "lower the pressure or stiffen the contacts" in line
    assert not (tmp_path / "dense.npz").exists()
