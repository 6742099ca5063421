"""A torsional spring on disks: one rule (granmech.laws.check_torsion) for every input.

Eq. 6: G_ij = G_n n_i n_j + G_r (s_i s_j + t_i t_j).  A disk rotates about z only and
z is normal to every contact normal n, so n . dtheta = 0: the torsional term is never
loaded in 2D.  ``granmech moduli --torsional`` refused it while ``granmech run`` with
``[rotational] torsional`` ran a generated packing (its check came after an early
return); both now give the same refusal, exit 2 and one line, before writing anything,
and both accept it in 3D.
"""

from __future__ import annotations

import numpy as np
import pytest

from granmech.cli import main
from granmech.errors import GranmechError
from granmech.laws import TORSION_IN_2D, LinearBonded, RotationalSprings, check_torsion

KN, KS = 1.75e6, 8.8e5


def _packing(path, dim: int) -> str:
    from granmech.generation.compaction import generate_packing, make_radii
    from granmech.io import write_packing

    law = LinearBonded(KN, KS)
    if dim == 2:
        res = generate_packing(30, 2, make_radii(30, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=4)
    else:
        res = generate_packing(30, 3, make_radii(30, 3, 6e-4), law, 69e3, seed=1)
    write_packing(str(path), res.packing, res.contacts, res.state)
    return str(path)


def _config(tmp_path, packing: str, torsional: float, folder: str = "run") -> str:
    path = tmp_path / f"{folder}.toml"
    path.write_text(f'[packing]\n{packing}\n[law]\nname = "bonded"\nkn = {KN}\nks = {KS}\n'
                    "[loading]\nconfinement = 17250.0\nincrement = 1725.0\nmax_increments = 1\n"
                    '[solver]\nmethods = ["simulation"]\n'
                    f'[rotational]\ntorsional = {torsional}\n[output]\nfolder = "{folder}"\n')
    return str(path)


def _refusal(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_the_torsional_term_is_never_loaded_by_a_rotation_of_disks():
    """Eq. 6 with the in-plane normals of disks and a rotation about z: G_n n n . dtheta = 0."""
    from granmech.laws import contact_stiffness_matrices

    angle = np.linspace(0, 2 * np.pi, 7)
    normal = np.column_stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)])  # disks in the x-y plane
    torsion_only = contact_stiffness_matrices(np.full(7, 1.0), np.zeros(7), normal)
    np.testing.assert_allclose(torsion_only @ np.array([0.0, 0.0, 1.0]), 0.0, atol=1e-15)
    assert RotationalSprings(0.0, 2.0).matrices(normal[:, :2])[:, 0, 0].tolist() == [2.0] * 7  # rolling acts


def test_run_and_moduli_give_the_same_refusal_in_2d(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    disks = _packing(tmp_path / "disks.npz", 2)
    moduli = _refusal(capsys, ["moduli", disks, "--law", "bonded", "--kn", str(KN), "--ks", str(KS),
                               "--method", "simulation", "--torsional", "1e-3"])
    from_file = _refusal(capsys, ["run", _config(tmp_path, 'file = "disks.npz"', 1e-3, "file"), "--quiet"])
    # a generated packing (preset A, 276 disks): refused before it is generated
    preset = _refusal(capsys, ["run", _config(tmp_path, 'preset = "A"', 1e-3, "preset"), "--quiet"])
    assert moduli == f"granmech: error: --torsional {TORSION_IN_2D}"
    assert from_file == preset == f"granmech: error: rotational.torsional {TORSION_IN_2D}"
    assert not (tmp_path / "file").exists() and not (tmp_path / "preset").exists()  # nothing written
    with pytest.raises(GranmechError, match="has no meaning on a 2D packing"):
        check_torsion(1e-3, 2, "x")
    check_torsion(0.0, 2, "x")  # off: accepted in 2D


def test_run_and_moduli_accept_torsion_in_3d(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spheres = _packing(tmp_path / "spheres.npz", 3)
    assert main(["moduli", spheres, "--law", "bonded", "--kn", str(KN), "--ks", str(KS), "--method", "simulation",
                 "--torsional", "1e-3", "--json"]) == 0
    capsys.readouterr()
    assert main(["run", _config(tmp_path, 'file = "spheres.npz"', 1e-3), "--quiet"]) == 0
    assert (tmp_path / "run" / "simulation" / "history.csv").exists()
    check_torsion(1e-3, 3, "x")


def test_a_sweep_gives_the_same_reason(tmp_path):
    from granmech.ensembles.sweep_file import load_sweep

    path = tmp_path / "sweep.toml"
    path.write_text("[base]\ndim = 2\nn = 36\ndiameter = 12.7e-3\nshear_modulus = 2.1e9\npoisson_ratio = 0.1\n"
                    "friction_angle = 15.0\nmethods = ['simulation']\ntorsional = 1e-3\n"
                    "[grid]\npressure = [17.25e3]\nseeds = [0]\n[output]\nfolder = 'out'\n")
    with pytest.raises(GranmechError) as info:
        load_sweep(str(path))
    assert str(info.value) == f"sweep: base.torsional: {TORSION_IN_2D}"
