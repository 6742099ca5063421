"""granmech analyze-dem (issue 27): the committed LAMMPS run's stress-strain path from its
dumps, and the uniform strain model driven along the same strain path."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from conftest import cli_result
from granmech.hypotheses.registry import tangent_state
from granmech.errors import GranmechError
from granmech.io.dem_run import particle_frames
from granmech.io.lammps import write_dump
from granmech.laws import make_law
from granmech.laws.base import contact_stiffness_matrices
from granmech.mechanics.assembly import stiffness_tensor
from granmech.mechanics.system import start_state
from granmech.study.dem_analysis import analyze_dem

RUN = Path(__file__).resolve().parent / "data" / "lammps_run"
HM = ["--shear-modulus", "29e9", "--poisson-ratio", "0.2", "--friction-angle", "15"]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _tensor(row):
    xx, yy, zz, yz, zx, xy = (float(row[f"stress_{c}"]) for c in ("xx", "yy", "zz", "yz", "zx", "xy"))
    return np.array([[xx, xy, zx], [xy, yy, yz], [zx, yz, zz]])


def test_the_command_writes_the_dem_path_as_lammps_measured_it(tmp_path, capsys):
    """One row per frame; the stresses are LAMMPS's pair pressure tensor (pressure.txt,
    to 1e-9), the frames' timesteps its; the sliding fraction grows from none."""
    rc, out, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump",
                              "--out", tmp_path / "dem", *HM, "--quiet")
    assert rc == 0, err
    assert "10 frames" in out and "stress_strain.csv" in out
    rows = _rows(tmp_path / "dem" / "stress_strain.csv")
    pressure = np.loadtxt(RUN / "pressure.txt", comments="step")
    assert [int(r["timestep"]) for r in rows] == pressure[:, 0].astype(int).tolist()
    assert [int(r["increment"]) for r in rows] == list(range(10))
    for r, p in zip(rows, pressure):
        ours = np.array([float(r[f"stress_{c}"]) for c in ("xx", "yy", "zz", "xy", "zx", "yz")])
        assert np.abs(ours - p[1:]).max() <= 1e-9 * np.abs(p[1:4]).max()
        assert float(r["stress_ratio"]) == pytest.approx(p[3] / p[1], rel=1e-12)
    assert float(rows[0]["sliding_fraction"]) == 0.0 and float(rows[0]["lost_fraction"]) == 0.0
    assert min(float(r["sliding_fraction"]) for r in rows[1:]) > 0.15
    # the axial strain: 0.5 % a frame (fix deform z erate -10/s, 25,000 steps of 2e-8 s)
    assert [float(r["axial_strain"]) for r in rows] == pytest.approx([0.005 * k for k in range(10)], abs=2e-4)


def test_the_uniform_strain_model_follows_the_dem_strain_path_exactly(tmp_path):
    """The model's strain tensor after each frame is the DEM's (every component prescribed,
    the shear ones engineering in the control), and it starts at the DEM's stress (the
    packing granmech generated at 69 kPa, LAMMPS's Hertz law the same as granmech's)."""
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    result = analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path), law)
    us = _rows(tmp_path / "uniform-strain" / "stress_strain.csv")
    assert len(us) == 10
    for k, strain in enumerate(result["strains"]):
        assert float(us[k]["axial_strain"]) == pytest.approx(strain[2, 2], abs=1e-13)
        assert float(us[k]["volumetric_strain"]) == pytest.approx(np.trace(strain), abs=1e-13)
    dem0, us0 = _tensor(result["dem"][0]), _tensor(us[0])
    assert np.abs(us0 - dem0).max() <= 1e-6 * 69e3
    # uniform strain is far stiffer than the DEM (no fluctuations): the paper's point
    assert float(us[-1]["stress_ratio"]) > 3 * float(result["dem"][-1]["stress_ratio"])


def _affine_run(tmp_path, strain):
    """A two-frame 'run': the committed run's first frame, then the same particles mapped
    by the uniform strain (compression positive) ``strain`` (3, 3), with frame 0's contact
    entries twice, the second time their separations mapped too (the model reads only
    their frames' steps)."""
    first = next(particle_frames(RUN / "run.dump")).packing
    f = np.eye(3) - strain
    from granmech.packing import Packing

    mapped = Packing.create(first.positions @ f.T, first.radii, f @ first.cell, first.periodic, f @ first.origin,
                            wrap=False)
    a, b = tmp_path / "a.dump", tmp_path / "b.dump"
    write_dump(str(a), first, timestep=0)
    write_dump(str(b), mapped, timestep=10)
    (tmp_path / "run.dump").write_text(a.read_text() + b.read_text())
    text = (RUN / "contacts.dump").read_text()
    block = text[:text.index("ITEM: TIMESTEP", 10)]
    lines = block.rstrip("\n").split("\n")
    at = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ENTRIES")) + 1
    moved = []
    for line in lines[at:]:
        row = line.split()
        row[11:14] = [repr(float(v)) for v in f @ np.array([float(v) for v in row[11:14]])]
        moved.append(" ".join(row))
    second = "\n".join(lines[:at] + moved) + "\n"
    (tmp_path / "contacts.dump").write_text(block + second.replace("ITEM: TIMESTEP\n0\n", "ITEM: TIMESTEP\n10\n", 1))
    return tmp_path / "run.dump", tmp_path / "contacts.dump"


def test_a_small_affine_strain_gives_the_stiffness_tensor_by_hand(tmp_path):
    """On bonded contacts the uniform strain model's stress after a small strain (1e-8,
    every component, shear too) is sigma_0 + C : epsilon, C of Eq. 8 from the first
    frame's contacts (to the geometric change of one step, 1e-8)."""
    rng = np.random.default_rng(3)
    strain = rng.uniform(-1e-8, 1e-8, (3, 3))
    strain = 0.5 * (strain + strain.T)
    particles, contacts = _affine_run(tmp_path, strain)
    law = make_law("bonded", kn=1.75e6, ks=8.8e5)
    result = analyze_dem(particles, contacts, str(tmp_path / "out"), law)
    np.testing.assert_allclose(result["strains"][1], strain, rtol=1e-6, atol=1e-20)
    pk, cs, st = tangent_state(next(particle_frames(particles)).packing, None, None, law)
    kn, kt = law.stiffness(st, cs, pk.radii)
    c = stiffness_tensor(cs.branch, contact_stiffness_matrices(kn, kt, cs.normal), pk.volume)
    expected = np.einsum("ijkl,kl->ij", c, result["strains"][1])
    got = _tensor(result["uniform_strain"][1]) - start_state(pk, cs, st).stress
    # (the table holds sigma_ab for a <= b, as LAMMPS's pressure tensor: Eq. 13 of contact
    # forces is not symmetric where they carry shear, nor is C : epsilon)
    upper = np.triu_indices(3)
    assert np.abs(got[upper] - expected[upper]).max() <= 1e-6 * np.abs(expected).max()


def test_dumps_of_different_runs_or_lengths_are_refused_in_one_line(tmp_path, capsys):
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    text = (RUN / "contacts.dump").read_text()
    cut = tmp_path / "short.dump"
    cut.write_text(text[:text.index("ITEM: TIMESTEP\n125000\n")])
    with pytest.raises(GranmechError, match=r"ends at frame 4, .* goes on: the two dumps must hold the same frames"):
        analyze_dem(RUN / "run.dump", cut, str(tmp_path / "o1"), law)
    other = tmp_path / "other.dump"
    other.write_text(text.replace("\n1 55 107 ", "\n1 555 107 ", 1))
    with pytest.raises(GranmechError, match="atom 555, which .* does not hold: the contact dump is not this run's"):
        analyze_dem(RUN / "run.dump", other, str(tmp_path / "o2"), law)
    rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "run.dump",
                            "--out", tmp_path / "o3", *HM, "--quiet")
    assert rc == 2 and err.count("\n") == 1 and "NUMBER OF ENTRIES" in err


def test_the_first_frame_gives_what_reading_it_as_a_packing_gives(tmp_path):
    """first_frame.json: the Table 1 quantities and the initial moduli of every hypothesis
    are those of granmech info / granmech moduli on the dump's frame 0 (to 1e-12); the
    report embeds the figure of both curves."""
    import json

    import granmech

    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path), law)
    first = json.loads((tmp_path / "first_frame.json").read_text())
    frame0 = granmech.read_packing(str(RUN / "run.dump"), frame=0)
    for method, moduli in first["moduli"].items():
        direct = granmech.moduli(frame0, law, method).moduli
        assert moduli.keys() == direct.keys()
        for key, value in direct.items():
            assert moduli[key] == pytest.approx(value, rel=1e-12, abs=1e-12), (method, key)
    from granmech.study.report_info import packing_info

    pk, cs, st = tangent_state(frame0, None, None, law)
    info = packing_info(pk, cs, st)
    for key in ("n_particles", "n_contact_pairs", "coordination_number", "void_ratio", "rattlers"):
        assert first["packing"][key] == pytest.approx(info[key], rel=1e-12)
    # the run's own contacts at frame 0 are those granmech detects on the frame
    frames = _rows(tmp_path / "frames.csv")
    assert int(frames[0]["contacts"]) == info["n_contact_pairs"]
    assert float(frames[0]["coordination_number"]) == pytest.approx(info["coordination_number"], rel=1e-12)
    assert abs(float(frames[0]["rho_mean"])) < 1e-12  # (no shear at the isotropic start)
    # compression along z: the contact normals turn towards it, Z falls
    assert all(float(f["fabric_axial_over_lateral"]) > 1.3 for f in frames[1:])
    assert float(frames[0]["fabric_axial_over_lateral"]) == pytest.approx(1.0, abs=0.1)
    assert all(float(f["coordination_number"]) < 0.8 * info["coordination_number"] for f in frames[1:])
    report = (tmp_path / "report.html").read_text()
    assert report.count("data:image/png;base64,") == 1 and "under uniform-strain" in report
    assert (tmp_path / "figures" / "fig2_stress_strain.csv").exists()


def test_the_simulation_moduli_of_a_large_first_frame_are_left_out_unless_asked(monkeypatch, capsys, tmp_path):
    """--moduli auto leaves the simulation method out above SIMULATION_MODULI_PARTICLES
    (it factorizes the whole tangent: 48 s at 8000 spheres), and the particle and pair
    hypotheses above LOCAL_MODULI_PARTICLES, saying so in their place; the others'
    moduli are those of every size; a name that is no hypothesis is refused before a
    frame is read."""
    import granmech.study.dem_analysis as dem_analysis

    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    first = next(particle_frames(RUN / "run.dump")).packing
    whole = dem_analysis._first_frame(first, law)["moduli"]
    monkeypatch.setattr(dem_analysis, "SIMULATION_MODULI_PARTICLES", 199)
    auto = dem_analysis._first_frame(first, law)["moduli"]
    assert "error" not in whole["simulation"] and auto["simulation"]["error"].startswith("not computed: 200 particles")
    assert all(auto[m] == whole[m] for m in whole if m != "simulation")
    monkeypatch.setattr(dem_analysis, "LOCAL_MODULI_PARTICLES", 199)
    local = dem_analysis._first_frame(first, law)["moduli"]
    assert [m for m in local if "error" not in local[m]] == ["uniform-strain", "static"]
    assert local["pair"]["error"].startswith("not computed: 200 particles, more than 199 (the whole tangent")
    assert dem_analysis._first_frame(first, law, "all")["moduli"] == whole
    only = dem_analysis._first_frame(first, law, "uniform-strain,pair")["moduli"]
    assert [m for m in only if "error" not in only[m]] == ["uniform-strain", "pair"]
    rc, out, err = cli_result(capsys, "analyze-dem", str(RUN / "run.dump"), "--contacts", str(RUN / "contacts.dump"),
                              "--out", str(tmp_path / "out"), "--moduli", "uniform,pair", *HM)
    assert rc == 2 and not (tmp_path / "out" / "stress_strain.csv").exists()
    assert err.startswith("granmech: error: --moduli: unknown method 'uniform'") and err.count("\n") == 1


def test_an_output_folder_another_process_works_in_is_refused(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "busy"
    code = ("import sys, time; from granmech.runtime.locking import folder_lock\n"
            "with folder_lock(sys.argv[1]):\n    print('locked', flush=True); time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    try:
        assert proc.stdout.readline().strip() == "locked"
        with pytest.raises(GranmechError, match=rf"in use by another granmech process \(pid {proc.pid}"):
            analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(out), law)
        assert sorted(p.name for p in out.iterdir()) == []  # (nothing written)
    finally:
        proc.kill()
        proc.wait()


def test_the_command_reads_a_liggghts_contact_dump_by_its_keywords(tmp_path, capsys):
    from test_dem_run import _liggghts_file

    path = _liggghts_file(tmp_path, ["pos", "id", "force"])
    rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", path, "--liggghts", "pos,id,force",
                            "--out", tmp_path / "l", *HM, "--quiet")
    assert rc == 0, err
    rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump",
                            "--out", tmp_path / "m", *HM, "--quiet")
    assert rc == 0, err
    ours, lammps = _rows(tmp_path / "l" / "stress_strain.csv"), _rows(tmp_path / "m" / "stress_strain.csv")
    for a, b in zip(ours, lammps):
        assert _tensor(a) == pytest.approx(_tensor(b), rel=1e-9, abs=1e-9 * 69e3)
        assert float(a["sliding_fraction"]) == float(b["sliding_fraction"])


def test_an_affine_displacement_field_has_no_zeta(tmp_path):
    """zeta (Eqs. 18-19) measures the departure of the displacement field from its linear
    fit: between two frames related by a uniform strain it is zero (to round-off), and the
    field is the strain's, -epsilon x (compression positive), periodic images and all."""
    from granmech.study.dem_analysis import displacement_between

    strain = np.array([[-2e-4, 1e-4, 0.0], [1e-4, -2e-4, 5e-5], [0.0, 5e-5, 1e-3]])
    particles, contacts = _affine_run(tmp_path, strain)
    law = make_law("bonded", kn=1.75e6, ks=8.8e5)
    analyze_dem(particles, contacts, str(tmp_path / "out"), law)
    frames = _rows(tmp_path / "out" / "frames.csv")
    assert frames[0]["zeta_std"] == "nan"
    assert abs(float(frames[1]["zeta_std"])) < 1e-6 and abs(float(frames[1]["zeta_mean"])) < 1e-6
    a, b = (f.packing for f in particle_frames(particles))
    np.testing.assert_allclose(displacement_between(a, b), -a.positions @ strain.T, rtol=0, atol=1e-15)


def test_the_dumped_stress_is_compared_with_the_codes_own_pressure_where_given(tmp_path, capsys):
    rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump",
                            "--pressure", RUN / "pressure.txt", "--out", tmp_path / "p", *HM, "--quiet")
    assert rc == 0, err
    frames = _rows(tmp_path / "p" / "frames.csv")
    assert all(float(f["pressure_difference"]) <= 1e-9 for f in frames)
    assert "the dumped forces are those of the code's stress" in (tmp_path / "p" / "report.html").read_text()
    # a frame whose step the file lacks: one line
    lines = (RUN / "pressure.txt").read_text().splitlines()
    short = tmp_path / "short.txt"
    short.write_text("\n".join(line for line in lines if not line.startswith("75000 ")) + "\n")
    rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump",
                            "--pressure", short, "--out", tmp_path / "q", *HM, "--quiet")
    assert rc == 2 and err.count("\n") == 1 and "no line for timestep 75000" in err


def test_the_particle_stresses_average_to_the_frame_stress_and_spread_with_loading(tmp_path):
    """Eq. 21 on the run's own contacts: the volume-weighted mean of the particle stresses
    (Eq. 20) is the frame's stress to round-off; Lambda_zz (Eq. 22) spreads as the axial
    load grows (the paper's "increasingly heterogeneous")."""
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path), law)
    frames = _rows(tmp_path / "frames.csv")
    assert all(float(f["particle_stress_mean_difference"]) < 1e-12 for f in frames)
    assert all(float(f["lambda_zz_std"]) > 1.5 * float(frames[0]["lambda_zz_std"]) for f in frames[1:])


def test_the_kinematic_hypotheses_follow_the_path_until_they_fail_and_say_where(tmp_path, capsys):
    """--methods uniform-strain,particle,pair: each hypothesis in its own folder; one that
    finds no equilibrium near its state stops there (its rows end, the reason recorded):
    failure is data, the analysis goes on."""
    rc, out, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump",
                              "--methods", "uniform-strain,particle,pair", "--out", tmp_path / "k", *HM, "--quiet")
    assert rc == 0, err
    rows = {m: _rows(tmp_path / "k" / m / "stress_strain.csv") for m in ("uniform-strain", "particle", "pair")}
    assert len(rows["uniform-strain"]) == 10
    assert 1 < len(rows["pair"]) <= len(rows["particle"]) < 10
    assert "particle: stress ratio" in out and "fails before frame" in out
    # at the first frame, every hypothesis starts from the same state
    assert len({r[0]["stress_xx"] for r in rows.values()}) == 1
    # relaxing particles or pairs makes a softer answer than uniform strain (the paper's order)
    k = len(rows["pair"]) - 1
    assert float(rows["pair"][k]["stress_ratio"]) <= float(rows["uniform-strain"][k]["stress_ratio"])
    rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump",
                            "--methods", "simulation", "--out", tmp_path / "s", *HM, "--quiet")
    assert rc == 2 and err.count("\n") == 1 and "cannot follow a run's strain path" in err


def test_a_series_of_one_file_per_frame_is_the_same_run(tmp_path, capsys):
    """LAMMPS's ``dump ... run.*.dump`` writes one file per frame, the timestep for the
    *: the pattern reads them in the order of their steps (not of their names: 100000
    before 25000 as text) and gives the single file's analysis."""
    for name in ("run", "contacts"):
        text = (RUN / f"{name}.dump").read_text()
        for block in text.split("ITEM: TIMESTEP\n")[1:]:
            step = int(block.split("\n", 1)[0])
            (tmp_path / f"{name}.{step}.dump").write_text("ITEM: TIMESTEP\n" + block)
    rc, _, err = cli_result(capsys, "analyze-dem", str(tmp_path / "run.*.dump"), "--contacts",
                            str(tmp_path / "contacts.*.dump"), "--out", tmp_path / "series", *HM, "--quiet")
    assert rc == 0, err
    rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump",
                            "--out", tmp_path / "single", *HM, "--quiet")
    assert rc == 0, err
    for table in ("stress_strain.csv", "frames.csv", "uniform-strain/stress_strain.csv"):
        assert (tmp_path / "series" / table).read_text() == (tmp_path / "single" / table).read_text()
    rc, _, err = cli_result(capsys, "analyze-dem", str(tmp_path / "nothing.*.dump"), "--contacts",
                            RUN / "contacts.dump", "--out", tmp_path / "none", *HM, "--quiet")
    assert rc == 2 and err.count("\n") == 1 and "no file matches" in err


def test_the_frames_on_dask_give_the_same_files_and_the_earliest_error(tmp_path, capsys):
    """--workers 2: the frames as tasks on a local Dask cluster, the hypotheses' path as
    one more task beside them: the same tables byte for byte as in one process; and a
    run with two bad frames (the third's atom renamed, the last cut short) is refused at
    the earlier, whichever task finishes first.  The parallel kernels' threads are started
    first (as the rest of the suite, or a notebook, does): the cluster's workers are then
    spawned, not forked (forked from Dask's thread while TBB's workers existed, they hung
    under the full suite)."""
    import numba

    from granmech.runtime.backends import fork_is_safe

    @numba.njit(parallel=True)
    def total(a):
        s = 0.0
        for i in numba.prange(a.size):
            s += a[i]
        return s

    assert total(np.ones(1000)) == 1000.0 and not fork_is_safe()
    base = ["analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump", *HM, "--quiet"]
    rc, _, err = cli_result(capsys, *base, "--out", tmp_path / "one")
    assert rc == 0, err
    rc, _, err = cli_result(capsys, *base, "--out", tmp_path / "dask", "--workers", "2")
    assert rc == 0, err
    for name in ("stress_strain.csv", "frames.csv", "first_frame.json", "uniform-strain/stress_strain.csv"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes(), name
    text = (RUN / "contacts.dump").read_text()
    frames = text.split("ITEM: TIMESTEP\n")
    frames[3] = frames[3].replace("\n1 55 107 ", "\n1 555 107 ", 1)
    bad = tmp_path / "bad.dump"
    bad.write_text("ITEM: TIMESTEP\n".join(frames)[:-3000])
    for workers in ([], ["--workers", "2"]):
        rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", bad, *HM, "--quiet",
                                "--out", tmp_path / f"bad{len(workers)}", *workers)
        assert rc == 2 and err.count("\n") == 1 and "frame 2 has a contact of atom 555" in err, err


def _edit_frames(path, out, edit):
    """``path``'s frames, each with the rows of ITEM: ATOMS/ENTRIES passed through
    ``edit(k, header, rows) -> (header, rows)``, written to ``out``."""
    frames = path.read_text().split("ITEM: TIMESTEP\n")[1:]
    text = []
    for k, frame in enumerate(frames):
        lines = frame.rstrip("\n").split("\n")
        at = next(i for i, line in enumerate(lines) if line.startswith(("ITEM: ATOMS", "ITEM: ENTRIES")))
        header, rows = edit(k, lines[at], [r.split() for r in lines[at + 1:]])
        text.append("\n".join(lines[:at] + [header] + [" ".join(r) for r in rows]) + "\n")
    out.write_text("".join("ITEM: TIMESTEP\n" + t for t in text))
    return out


def test_the_particle_rotations_come_from_the_dumped_rotations_or_angular_velocities(tmp_path):
    """frames.csv's rotation increments over the force-carrying particles: from rotation
    vectors rotx roty rotz (their difference: every particle turned 0.01 rad about z a
    frame gives mean 0.01, spread 0), or from omegax omegay omegaz sampled at the frames
    times the steps between them (a constant 3 rad/s over 25,000 steps of 2e-8 s is
    1.5e-3 rad); NaN with neither."""
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)

    def turned(k, header, rows):
        for r in rows:
            r[-3:] = ["0", "0", repr(0.01 * k)]
        return header.replace("omegax omegay omegaz", "rotx roty rotz"), rows

    def spinning(k, header, rows):
        for r in rows:
            r[-3:] = ["0", "3.0", "0"]
        return header, rows

    for edit, dt, expected in ((turned, None, 0.01), (spinning, 2e-8, 3.0 * 25000 * 2e-8), (spinning, None, None)):
        dump = _edit_frames(RUN / "run.dump", tmp_path / f"{edit.__name__}{dt}.dump", edit)
        analyze_dem(dump, RUN / "contacts.dump", str(tmp_path / f"{edit.__name__}{dt}"), law, timestep_size=dt)
        frames = _rows(tmp_path / f"{edit.__name__}{dt}" / "frames.csv")
        for f in frames[1:]:
            mean, std = float(f["rotation_increment_mean"]), float(f["rotation_increment_std"])
            if expected is None:
                assert np.isnan(mean) and np.isnan(std)
            else:
                assert mean == pytest.approx(expected, rel=1e-12) and std < 1e-12 * expected
    with pytest.raises(GranmechError, match="--timestep-size must be a positive"):
        analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path / "bad"), law, timestep_size=-1.0)


def test_dumps_in_cgs_units_give_the_si_answer(tmp_path):
    """Both dumps written in units cgs (dump_modify units yes: ITEM: UNITS, lengths in cm,
    forces in dyne): the stresses, strains and network statistics are those of the SI
    run to 1e-12."""
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)

    def cgs(path, out, columns):
        def edit(k, header, rows):
            names = header.split()[2:]
            for r in rows:
                for c, name in enumerate(names):
                    if name in columns:
                        r[c] = repr(float(r[c]) * columns[name])
            return header, rows

        _edit_frames(path, out, edit)
        text = out.read_text()
        for lo in ("BOX BOUNDS xy xz yz pp pp pp\n",):
            head, *frames = text.split("ITEM: " + lo)
            fixed = [head]
            for frame in frames:
                lines = frame.split("\n")
                lines[:3] = [" ".join(repr(float(v) * 100) for v in line.split()) for line in lines[:3]]
                fixed.append("\n".join(lines))
            text = ("ITEM: " + lo).join(fixed)
        out.write_text("ITEM: UNITS\ncgs\n" + text)
        return out

    length = {name: 100.0 for name in ("x", "y", "z", "radius", "distance", "dx", "dy", "dz")}
    force = {name: 1e5 for name in ("fnx", "fny", "fnz", "ftx", "fty", "ftz", "ft")}
    dump = cgs(RUN / "run.dump", tmp_path / "run.dump", length)
    contacts = cgs(RUN / "contacts.dump", tmp_path / "contacts.dump", {**length, **force})
    analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path / "si"), law)
    analyze_dem(dump, contacts, str(tmp_path / "cgs"), law)
    for name in ("stress_strain.csv", "frames.csv"):
        for a, b in zip(_rows(tmp_path / "si" / name), _rows(tmp_path / "cgs" / name)):
            for key in a:
                assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-10, abs=1e-12, nan_ok=True), (name, key)


def test_contacts_of_another_step_or_in_other_units_are_refused(tmp_path, capsys):
    """A contact frame whose separations are not the particle frame's (the contacts of the
    next frame written under this frame's timestep; or a contact dump that says cgs while
    its numbers are SI) is refused in one line: its stress would be another state's."""
    frames = (RUN / "contacts.dump").read_text().split("ITEM: TIMESTEP\n")
    steps = [f.split("\n", 1)[0] for f in frames[1:]]
    swapped = list(frames)
    swapped[2], swapped[3] = (frames[3].replace(steps[2], steps[1], 1), frames[2].replace(steps[1], steps[2], 1))
    (tmp_path / "swapped.dump").write_text("ITEM: TIMESTEP\n".join(swapped))
    (tmp_path / "cgs.dump").write_text("ITEM: UNITS\ncgs\n" + (RUN / "contacts.dump").read_text())
    for name in ("swapped.dump", "cgs.dump"):
        rc, _, err = cli_result(capsys, "analyze-dem", RUN / "run.dump", "--contacts", tmp_path / name, *HM,
                                "--quiet", "--out", tmp_path / name.replace(".dump", ""))
        assert rc == 2 and err.count("\n") == 1, err
        assert "off the particle dump's positions: the two dumps are not of the same run at the same step" in err


def test_a_friction_that_is_not_the_runs_is_refused_or_noted(tmp_path, capsys):
    """The dumped |f_t| / f_n reach in.triaxial's 0.268: a friction angle of 10 deg
    (0.176) puts them outside its cone -- refused in one line, the sliding fractions
    would be counted at a cone the run never had; 25 deg (0.466) is reached by none --
    noted on stderr and in the report (no contact counts as sliding)."""
    base = ["analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump", "--shear-modulus", "29e9",
            "--poisson-ratio", "0.2", "--quiet"]
    rc, _, err = cli_result(capsys, *base, "--friction-angle", "10", "--out", tmp_path / "ten")
    assert rc == 2 and err.count("\n") == 1 and "beyond the friction coefficient given, 0.176327" in err
    rc, _, err = cli_result(capsys, *base, "--friction-angle", "25", "--out", tmp_path / "wide")
    assert rc == 0 and "granmech: note: no dumped contact reaches the given friction's cone" in err
    assert all(float(r["sliding_fraction"]) == 0.0 for r in _rows(tmp_path / "wide" / "stress_strain.csv"))
    assert "no dumped contact reaches the given friction" in (tmp_path / "wide" / "report.html").read_text()
    rc, _, err = cli_result(capsys, *base, "--friction-angle", "15", "--out", tmp_path / "right")
    assert rc == 0 and "note" not in err


def test_a_law_that_is_not_the_runs_is_noted(tmp_path, capsys):
    """The law given is the hypotheses' start: with in.triaxial's constants (G = 29 GPa)
    its forces on the first frame's overlaps make the run's mean stress, no note; with
    G = 20 GPa 69 % of it -- noted on stderr and in the report."""
    base = ["analyze-dem", RUN / "run.dump", "--contacts", RUN / "contacts.dump", "--poisson-ratio", "0.2",
            "--friction-angle", "15", "--quiet"]
    rc, _, err = cli_result(capsys, *base, "--shear-modulus", "29e9", "--out", tmp_path / "right")
    assert rc == 0 and "note" not in err
    rc, _, err = cli_result(capsys, *base, "--shear-modulus", "20e9", "--out", tmp_path / "soft")
    assert rc == 0 and "granmech: note: the hertz-mindlin law given makes a mean stress of 4.759e+04" in err
    assert "the hypotheses start from another state" in (tmp_path / "soft" / "report.html").read_text()


def test_in_one_process_a_bad_frame_stops_the_analysis_before_the_path(tmp_path, monkeypatch):
    """In one process the frames come first, in order, and the first bad one (here a
    friction that is not the run's, found at frame 1) stops the analysis before the
    hypotheses' path -- which at 10^6 particles takes most of the time -- is begun."""
    import granmech.study.dem_analysis as dem_analysis

    begun = []
    monkeypatch.setattr(dem_analysis, "_path_task", lambda task: begun.append(task) or {})
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=10.0)
    with pytest.raises(GranmechError, match="beyond the friction coefficient given"):
        analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path), law)
    assert begun == []
