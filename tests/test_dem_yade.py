"""analyze-dem on a real YADE run (issue 27): tests/data/yade_run, written by
examples/yade_dump.py from YADE 2023.02a (100 Hertz-Mindlin spheres, a drained triaxial
test to 5 %, 11 frames; its README says how)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from granmech.io.dem_run import contact_frames, contact_stress, particle_frames
from granmech.laws import make_law
from granmech.study.dem_analysis import analyze_dem

RUN = Path(__file__).resolve().parent / "data" / "yade_run"
MU = np.tan(np.radians(15.0))


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_the_dumped_contacts_give_yades_own_stress_and_its_contact_count(tmp_path):
    """Eq. 13 over the contacts YADE wrote equals YADE's getStress() at every frame (to
    1e-12 of the confining stress), on YADE's general triclinic cell; the first frame has
    the 297 contacts and Z = 5.94 YADE reports for this packing (../shared/data's
    README); the tangential forces obey Coulomb (|f_t| <= tan 15 deg f_n) and a quarter
    to a third of the contacts slide once the axial strain grows, as in YADE's own test."""
    pressure = np.loadtxt(RUN / "pressure.txt", skiprows=1)
    frames = list(zip(particle_frames(RUN / "run.dump"), contact_frames(RUN / "contacts.dump")))
    assert len(frames) == 11 and np.array_equal([c.timestep for _, c in frames], pressure[:, 0])
    for (pf, cf), p in zip(frames, pressure):
        s = contact_stress(cf)
        ours = np.array([s[0, 0], s[1, 1], s[2, 2], s[0, 1], s[0, 2], s[1, 2]])
        assert np.abs(ours - p[1:]).max() <= 1e-12 * p[1:4].max()
        assert abs(pf.packing.volume - cf.volume) <= 1e-12 * cf.volume
        fn, ft = np.linalg.norm(cf.normal_force, axis=1), np.linalg.norm(cf.tangential_force, axis=1)
        assert np.all(ft <= MU * fn * (1 + 1e-9))
    assert len(frames[0][1].id1) == 297 and 2 * 297 / 100 == 5.94
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path), law, pressure=str(RUN / "pressure.txt"))
    dem, net = _rows(tmp_path / "stress_strain.csv"), _rows(tmp_path / "frames.csv")
    assert all(float(f["pressure_difference"]) < 1e-12 for f in net)
    assert float(net[0]["coordination_number"]) == 5.94
    assert all(0.25 <= float(r["sliding_fraction"]) <= 0.4 for r in dem[1:])
    assert float(dem[-1]["axial_strain"]) > 0.05 and 2.0 < float(dem[-1]["stress_ratio"]) < 3.0
    # the rotations are YADE's own (State.rot()): their increments between frames
    rot = [pf.rotation for pf, _ in frames]
    assert all(r is not None for r in rot) and np.abs(rot[0]).max() < 1e-3
    assert all(float(f["rotation_increment_std"]) > 0 for f in net[1:])


def test_uniform_strain_along_yades_path_starts_at_yades_stress(tmp_path):
    """The uniform strain model driven along YADE's strain path starts from the first
    frame's stress (its initial state: the Hertz normal forces of the overlaps -- YADE's
    own to 1e-7 -- without YADE's tangential forces: 69.19 kPa against YADE's 69.00), and
    stiffens far above the DEM, as the paper finds for frictional packings."""
    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path), law)
    dem, us = _rows(tmp_path / "stress_strain.csv"), _rows(tmp_path / "uniform-strain" / "stress_strain.csv")
    for key in ("stress_xx", "stress_yy", "stress_zz"):
        assert abs(float(us[0][key]) - 69e3) < 5e-3 * 69e3 and abs(float(dem[0][key]) - 69e3) < 1e-5 * 69e3
    assert len(us) == 11 and float(us[-1]["stress_ratio"]) > 3 * float(dem[-1]["stress_ratio"])


def test_the_papers_stages_are_read_on_the_runs_own_curve(tmp_path):
    """stages.json: stage 1 the first frame, 3 the onset of dilation (this dense packing
    dilates from its first 0.5 %), 4 95 % of the peak stress ratio, 2 midway; each at the
    first frame whose stress ratio reaches the stage's, and the frame before below it;
    uniform strain, stiffer, reaches every stage no later than the run."""
    import json

    law = make_law("hertz-mindlin", shear_modulus=29e9, poisson_ratio=0.2, friction_angle=15.0)
    analyze_dem(RUN / "run.dump", RUN / "contacts.dump", str(tmp_path), law)
    stages = json.loads((tmp_path / "stages.json").read_text())
    dem = _rows(tmp_path / "stress_strain.csv")
    ratio = [float(r["stress_ratio"]) for r in dem]
    ev = [float(r["volumetric_strain"]) for r in dem]
    s = {int(k): v for k, v in stages["stress_ratios"].items()}
    assert s[1] == 1.0 and s[2] == 0.5 * (1 + s[3]) and s[4] == 0.95 * max(ratio[1:])
    assert s[3] == ratio[1 + int(np.argmax(ev[1:]))] and 1 < s[2] < s[3] < s[4]
    frames = {int(k): v for k, v in stages["frames"]["DEM"].items()}
    assert frames[1] == 0
    for k in (2, 3, 4):
        assert ratio[frames[k]] >= s[k] * (1 - 1e-9) and all(r < s[k] for r in ratio[1:frames[k]])
    assert all(v <= frames[int(k)] for k, v in stages["frames"]["uniform-strain"].items())
    assert "The paper's stages on the run's curve" in (tmp_path / "report.html").read_text()
