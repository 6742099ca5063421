"""The figures layer: every figure of a run folder, and the numbers behind each.

Two tiny bonded runs are built once: 50 disks by both methods (6 increments; bonded
contacts never dilate, so there is no stage 3) and 30 spheres by the simulation alone,
whose stages are rewritten to four distinct increments.  The CSV written beside each
figure is checked against the run's own files and the analysis kernels.  Stage 1 is
read from stages.json (the start state or the first increment, as
:func:`granmech.study.run_analysis.choose_stages` decides); the increment fields at stage 1
are those of increment 1 either way.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import sys

import numpy as np
import pytest

from granmech.study import figures, plotting, run_figures
from granmech.analysis import contact_force_ratio, linear_fit, polar_histogram, zeta
from granmech.errors import GranmechError
from granmech.generation.compaction import generate_packing, make_radii
from granmech.io import write_packing
from granmech.laws import LinearBonded
from granmech.study.run_analysis import run_friction_coefficient
from granmech.runs.config import config_from_dict
from granmech.runs.folder import load_state
from granmech.runs.runner import run

KN, KS = 1.75e6, 8.8e5
NAMES = ("fig2_stress_strain", "fig3a_contacts", "fig3b_normals", "fig4_displacements", "fig5_zeta",
         "fig6_rotations", "fig7_lambda", "fig9_rho")


def _make_run(folder, dim: int, methods: list[str], increments: int) -> str:
    law = LinearBonded(KN, KS)
    if dim == 2:
        res = generate_packing(50, 2, make_radii(50, 2, 0.0127, 1 / 1.4, 0.5), law, 17.25e3, seed=4)
        loading = {"confinement": 17250.0, "increment": 3000.0}
    else:
        res = generate_packing(30, 3, make_radii(30, 3, 6e-4), law, 69e3, seed=1)
        loading = {"confinement": 69e3, "increment": 12000.0}
    write_packing(str(folder / "p.npz"), res.packing, res.contacts, res.state)
    raw = {"packing": {"file": "p.npz"}, "law": {"name": "bonded", "kn": KN, "ks": KS},
           "loading": {**loading, "max_increments": increments}, "solver": {"methods": methods},
           "output": {"folder": "run"}}
    run(config_from_dict(raw, str(folder)))
    return str(folder / "run")


def _read(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _by_stage(rows: list[dict], key: str) -> dict[str, np.ndarray]:
    out: dict[str, list[float]] = {}
    for r in rows:
        out.setdefault(r["stage"], []).append(float(r[key]))
    return {k: np.array(v) for k, v in out.items()}


def _summary(run_dir: str, method: str = "simulation") -> dict:
    with open(os.path.join(run_dir, method, "stages.json"), encoding="utf-8") as fh:
        return json.load(fh)


def _stages(run_dir: str, method: str = "simulation") -> dict[str, int]:
    return {k: v["increment"] for k, v in _summary(run_dir, method).items()}


def _increment(run_dir: str, method: str, index: int):
    path = os.path.join(run_dir, method, "increments", f"{index:05d}.npz")
    with np.load(path) as z:
        extra = {k: z[k] for k in ("increment_displacement", "increment_rotation") if k in z.files}
    return load_state(path)[0], extra


#: run folder -> figure name -> its smallest text shown in the report (px), recorded by
#: the fixtures while plot_run draws (plotting.shown_text_px)
SHOWN: dict[str, dict[str, float]] = {}


def _plot_run_recorded(run_dir: str, out_dir: str | None = None) -> list[str]:
    """plot_run, recording each figure's smallest shown text into SHOWN[run_dir]."""
    save = figures._save
    shown = SHOWN.setdefault(run_dir, {})

    def spy(fig, out, name, header, rows):
        shown[name] = plotting.shown_text_px(fig)
        return save(fig, out, name, header, rows)

    figures._save = spy
    try:
        return run_figures.plot_run(run_dir, out_dir)
    finally:
        figures._save = save


@pytest.fixture(scope="module")
def run2d(tmp_path_factory):
    """(run folder, files written by plot_run): 50 bonded disks, both methods."""
    run_dir = _make_run(tmp_path_factory.mktemp("fig2d"), 2, ["simulation", "uniform-strain"], 6)
    assert not os.path.exists(os.path.join(run_dir, "simulation", "stages.json"))
    return run_dir, _plot_run_recorded(run_dir)


@pytest.fixture(scope="module")
def run3d(tmp_path_factory):
    """(run folder, files written by plot_run): 30 bonded spheres, simulation only, four
    distinct stages written into stages.json before plotting."""
    from granmech.study.run_analysis import analyze_run

    run_dir = _make_run(tmp_path_factory.mktemp("fig3d"), 3, ["simulation"], 4)
    analyze_run(run_dir)
    path = os.path.join(run_dir, "simulation", "stages.json")
    with open(path, encoding="utf-8") as fh:
        stages = json.load(fh)
    assert "3" not in stages and stages["4"]["increment"] == 4  # bonded: no dilation, no stage 3
    stages["2"] = {**stages["2"], "increment": 2, "field_increment": 2}
    stages["3"] = {**stages["2"], "increment": 3, "field_increment": 3}
    stages = dict(sorted(stages.items()))
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(stages, fh)
    return run_dir, _plot_run_recorded(run_dir, os.path.join(run_dir, "plots"))


# ---------------------------------------------------------------- plot_run: the files
@pytest.mark.parametrize("which", ["run2d", "run3d"])
def test_plot_run_writes_every_figure_as_png_svg_and_csv(which, request):
    run_dir, written = request.getfixturevalue(which)
    out = os.path.join(run_dir, "figures" if which == "run2d" else "plots")
    expected = [os.path.join(out, f"{name}.{ext}") for name in NAMES for ext in ("png", "svg", "csv")]
    assert written == expected
    assert sorted(os.listdir(out)) == sorted(os.path.basename(p) for p in expected)
    for path in expected:
        with open(path, "rb") as fh:
            head = fh.read(512)
        assert os.path.getsize(path) > 1000 or path.endswith(".csv")
        if path.endswith(".png"):
            assert head.startswith(b"\x89PNG\r\n\x1a\n")
        elif path.endswith(".svg"):
            assert b"<svg" in head
        else:
            assert len(_read(path)) > 0
    # the analysis the figures need was run on demand (2D) and kept (3D: the edited stages)
    assert os.path.exists(os.path.join(run_dir, "simulation", "stress_strain.csv"))
    pyplot = sys.modules.get("matplotlib.pyplot")
    assert pyplot is None or not pyplot.get_fignums()  # nothing left open in pyplot


def test_fig2_data_is_the_history(run2d):
    run_dir, _ = run2d
    rows = _read(os.path.join(run_dir, "figures", "fig2_stress_strain.csv"))
    assert {r["method"] for r in rows} == {"simulation", "uniform-strain"}
    for method in ("simulation", "uniform-strain"):
        hist = _read(os.path.join(run_dir, method, "history.csv"))
        mine = [r for r in rows if r["method"] == method]
        assert len(mine) == len(hist) == 6
        for r, h in zip(mine, hist):
            assert int(r["increment"]) == int(h["increment"])
            assert float(r["axial_strain_percent"]) == pytest.approx(100 * float(h["strain_yy"]), rel=1e-12)
            assert float(r["stress_ratio"]) == pytest.approx(float(h["stress_ratio"]), rel=1e-12)
            assert float(r["volumetric_strain_percent"]) == pytest.approx(100 * float(h["volumetric_strain"]),
                                                                          rel=1e-12)
    contacts = _read(os.path.join(run_dir, "figures", "fig3a_contacts.csv"))
    table = _read(os.path.join(run_dir, "simulation", "stress_strain.csv"))
    sim = [r for r in contacts if r["method"] == "simulation"]
    assert len(sim) == len(table) == 6
    assert [float(r["lost_percent"]) for r in sim] == pytest.approx([100 * float(t["lost_fraction"]) for t in table])
    assert [float(r["sliding_percent"]) for r in sim] == pytest.approx(
        [100 * float(t["sliding_fraction"]) for t in table])
    assert [float(r["stress_ratio"]) for r in sim] == pytest.approx([float(t["stress_ratio"]) for t in table])


def test_fig3b_rose_of_the_active_normals_at_stages_1_and_4(run2d):
    run_dir, _ = run2d
    rows = _read(os.path.join(run_dir, "figures", "fig3b_normals.csv"))
    fractions = _by_stage(rows, "fraction")
    s1 = _stages(run_dir)["1"]
    assert list(fractions) == [f"stage 1 (increment {s1})", "stage 4 (increment 6)"]
    for label, index in ((f"stage 1 (increment {s1})", s1), ("stage 4 (increment 6)", 6)):
        ss, _ = _increment(run_dir, "simulation", index)
        active = ~ss.contact_state.lost
        assert fractions[label].sum() == pytest.approx(1.0, rel=1e-12)
        assert {int(r["active_contacts"]) for r in rows if r["stage"] == label} == {int(active.sum())}
        _, direct = polar_histogram(ss.contacts.normal[active], bins=36)
        np.testing.assert_allclose(fractions[label], direct, rtol=1e-12)
        np.testing.assert_allclose(fractions[label][:18], fractions[label][18:])  # each normal is an axis


def _probe(run_dir: str, method: str, stage: str):
    """The fields of a stage's probe increment (run_analysis.probe_field)."""
    path = os.path.join(run_dir, method, _summary(run_dir, method)[stage]["probe"])
    with np.load(path) as z:
        return {k: z[k] for k in ("positions", "increment_displacement", "increment_rotation") if k in z.files}


def test_fig4_and_fig5_show_each_stages_probe_field(run2d):
    """Every stage's fields are its probe increment's (a quarter of the load step from the
    stage's state; stage 1 from the isotropic start); a bonded run has no stage 3 (it
    never dilates); zeta is that of analysis.zeta at the probe's start positions."""
    run_dir, _ = run2d
    zetas = _by_stage(_read(os.path.join(run_dir, "figures", "fig5_zeta.csv")), "zeta_percent")
    at = _stages(run_dir)
    labels = {f"stage {k} (probe from increment {at[k]})": k for k in ("1", "2", "4")}
    assert list(zetas) == list(labels) and at["2"] == 3 and at["4"] == 6
    fig4 = _read(os.path.join(run_dir, "figures", "fig4_displacements.csv"))
    stages = _summary(run_dir)
    for label, stage in labels.items():
        probe = _probe(run_dir, "simulation", stage)
        disp = probe["increment_displacement"]
        start = probe["positions"] - disp
        direct = zeta(start, disp)
        np.testing.assert_allclose(zetas[label], direct, rtol=1e-12, atol=1e-12)
        mine = [r for r in fig4 if r["stage"] == label]
        got = np.array([[float(r[k]) for k in ("du_x", "du_y")] for r in mine])
        fit = np.array([[float(r[k]) for k in ("fit_x", "fit_y")] for r in mine])
        np.testing.assert_allclose(got, disp, rtol=1e-12)
        np.testing.assert_allclose(fit, linear_fit(start, disp)[1], rtol=1e-9, atol=1e-15)
        # the same numbers as granmech analyze
        assert zetas[label].std() == pytest.approx(stages[stage]["zeta"]["std"], rel=1e-9)
    assert zetas[f"stage 2 (probe from increment {at['2']})"].std() > 1.0  # the simulation's field is not linear


def test_fig6_and_fig7_per_particle_values(run2d):
    run_dir, _ = run2d
    rot = _by_stage(_read(os.path.join(run_dir, "figures", "fig6_rotations.csv")), "rotation_rad")
    probe = _probe(run_dir, "simulation", "2")
    np.testing.assert_allclose(rot["stage 2 (probe from increment 3)"], probe["increment_rotation"][:, 0],
                               rtol=1e-12)
    assert rot["stage 2 (probe from increment 3)"].min() < 0 < rot["stage 2 (probe from increment 3)"].max()
    rows = _read(os.path.join(run_dir, "figures", "fig7_lambda.csv"))
    assert list(rows[0]) == ["stage", "particle", "lambda_xx", "lambda_yy", "lambda_xy"]
    stages = _summary(run_dir)
    for comp in ("xx", "yy", "xy"):
        values = _by_stage(rows, f"lambda_{comp}")
        assert list(values) == [f"stage 1 (increment {_stages(run_dir)['1']})", "stage 2 (increment 3)",
                                "stage 4 (increment 6)"]
        for label, stage in (("stage 2 (increment 3)", "2"), ("stage 4 (increment 6)", "4")):
            assert values[label].std() == pytest.approx(stages[stage]["lambda"][comp]["std"], rel=1e-9)
            assert values[label].size == 50


def test_fig9_rho_of_both_methods_at_each_stage(run2d):
    run_dir, _ = run2d
    rows = _read(os.path.join(run_dir, "figures", "fig9_rho.csv"))
    us_stages = _stages(run_dir, "uniform-strain")
    for method, label, index in (("simulation", "stage 2 (increment 3)", 3),
                                 ("uniform-strain", "stage 2 (increment 3)", us_stages["2"]),
                                 ("simulation", "stage 4 (increment 6)", 6)):
        ss, _ = _increment(run_dir, method, index)
        st = ss.contact_state
        rho = contact_force_ratio(ss.contacts.normal, st.normal_force, st.tangential_force, None)  # bonded
        mine = [r for r in rows if r["method"] == method and r["stage"] == label]
        contacts = np.array([int(r["contact"]) for r in mine])
        np.testing.assert_array_equal(contacts, np.flatnonzero(st.normal_force > 0))
        np.testing.assert_allclose([float(r["rho"]) for r in mine], rho[contacts], rtol=1e-12)
        n = ss.contacts.normal[contacts]
        np.testing.assert_allclose([float(r["theta_deg"]) for r in mine],
                                   np.degrees(np.mod(np.arctan2(n[:, 1], n[:, 0]), 2 * np.pi)), rtol=1e-12)


# ---------------------------------------------------------------- 3D, one method, four stages
def test_3d_single_method_run_four_stages_and_xz_plane(run3d):
    run_dir, _ = run3d
    out = os.path.join(run_dir, "plots")
    assert {r["method"] for r in _read(os.path.join(out, "fig2_stress_strain.csv"))} == {"simulation"}
    assert {r["method"] for r in _read(os.path.join(out, "fig9_rho.csv"))} == {"simulation"}
    zetas = _by_stage(_read(os.path.join(out, "fig5_zeta.csv")), "zeta_percent")
    at = _stages(run_dir)
    assert list(zetas) == [f"stage {k} (probe from increment {at[k]})" for k in ("1", "2", "3", "4")]
    lam = _read(os.path.join(out, "fig7_lambda.csv"))
    assert list(lam[0]) == ["stage", "particle", "lambda_xx", "lambda_zz", "lambda_xz"]
    assert list(_by_stage(lam, "lambda_zz")) == [f"stage 1 (increment {_stages(run_dir)['1']})",
                                                 "stage 2 (increment 2)", "stage 3 (increment 3)",
                                                 "stage 4 (increment 4)"]
    rot = _by_stage(_read(os.path.join(out, "fig6_rotations.csv")), "rotation_rad")
    ss4, _ = _increment(run_dir, "simulation", at["4"])
    from granmech.analysis import force_carrying

    carrying = force_carrying(ss4.contacts.i, ss4.contacts.j, ss4.contact_state.lost, ss4.packing.n_particles)
    assert 0 < (~carrying).sum() == _summary(run_dir)["4"]["rattlers"]  # this packing has rattlers: left out
    probe = _probe(run_dir, "simulation", "4")
    np.testing.assert_allclose(rot[list(rot)[-1]], np.linalg.norm(probe["increment_rotation"][carrying], axis=1),
                               rtol=1e-12)
    assert list(_read(os.path.join(out, "fig4_displacements.csv"))[0])[2:] == [
        "x", "y", "z", "du_x", "du_y", "du_z", "fit_x", "fit_y", "fit_z"]
    rho = _read(os.path.join(out, "fig9_rho.csv"))
    ss, _ = _increment(run_dir, "simulation", 3)
    n = ss.contacts.normal[[int(r["contact"]) for r in rho if r["stage"] == "stage 3 (increment 3)"]]
    np.testing.assert_allclose([float(r["theta_deg"]) for r in rho if r["stage"] == "stage 3 (increment 3)"],
                               np.degrees(np.mod(np.arctan2(n[:, 2], n[:, 0]), 2 * np.pi)), rtol=1e-12)
    assert min(float(r["rho"]) for r in rho) >= 0  # 3D: f_s = |f_t|
    fabric = _by_stage(_read(os.path.join(out, "fig3b_normals.csv")), "fraction")
    assert all(v.sum() == pytest.approx(1.0) for v in fabric.values())


# ---------------------------------------------------------------- failures
@pytest.mark.parametrize("analysed", [True, False], ids=["stages-json", "analyze-on-demand"])
def test_missing_increment_file_is_recomputed_bit_for_bit(run2d, tmp_path, analysed):
    """An increment file the run did not keep is recomputed from the checkpoint before
    it (granmech.runs.replay.materialize) and equals the original exactly."""
    src, _ = run2d
    run_dir = str(tmp_path / "copy")
    shutil.copytree(src, run_dir, ignore=shutil.ignore_patterns("figures"))
    if not analysed:
        os.remove(os.path.join(run_dir, "simulation", "stages.json"))
    path = os.path.join(run_dir, "simulation", "increments", "00003.npz")  # stage 2
    with np.load(path) as z:
        original = {k: z[k] for k in z.files}
    os.remove(path)
    run_figures.plot_run(run_dir)
    with np.load(path) as z:
        assert sorted(z.files) == sorted(original)
        for key, value in original.items():
            assert np.array_equal(z[key], value), key


def test_missing_increment_that_cannot_be_recomputed_is_a_clear_error(run2d, tmp_path):
    """A history row that the recomputation does not reproduce (a tampered or foreign
    run folder) stops the figures with one line naming the increment."""
    src, _ = run2d
    run_dir = str(tmp_path / "copy")
    shutil.copytree(src, run_dir, ignore=shutil.ignore_patterns("figures"))
    os.remove(os.path.join(run_dir, "simulation", "increments", "00003.npz"))  # stage 2
    hist = os.path.join(run_dir, "simulation", "history.csv")
    with open(hist, newline="") as fh:
        rows = list(csv.reader(fh))
    column = rows[0].index("stress_yy")
    rows[3][column] = repr(float(rows[3][column]) * (1 + 1e-12))  # increment 3
    with open(hist, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    with pytest.raises(GranmechError, match="increment 3 recomputed"):
        run_figures.plot_run(run_dir)
    assert not os.path.exists(os.path.join(run_dir, "figures"))  # fails before drawing anything


def test_plot_run_needs_a_run_folder(tmp_path):
    with pytest.raises(GranmechError, match="no such run folder"):
        run_figures.plot_run(str(tmp_path / "nowhere"))
    with pytest.raises(GranmechError, match="no method folders"):
        run_figures.plot_run(str(tmp_path))


def test_figure_functions_reject_inconsistent_arrays(tmp_path):
    out = str(tmp_path / "out")
    curve = {"increment": [1, 2, 3], "axial_strain": [0.1, 0.2], "stress_ratio": [1, 2, 3],
             "volumetric_strain": [0, 0, 0]}
    with pytest.raises(GranmechError, match="different lengths"):
        figures.fig2_stress_strain({"simulation": curve}, out)
    with pytest.raises(GranmechError, match="missing sliding_fraction"):
        figures.fig3a_contacts({"simulation": {"increment": [1], "stress_ratio": [1.0], "lost_fraction": [0]}}, out)
    rng = np.random.default_rng(0)
    with pytest.raises(GranmechError, match="same shape|different lengths"):
        figures.fig4_displacements({"s": {"positions": rng.random((6, 2)), "displacement": rng.random((5, 2))}}, out)
    with pytest.raises(GranmechError, match="same shape"):
        figures.fig5_zeta({"s": {"positions": rng.random((6, 2)), "displacement": rng.random((6, 3))}}, out)
    with pytest.raises(GranmechError, match="different lengths"):
        figures.fig9_rho({"s": {"normal": rng.random((4, 2)), "normal_force": np.ones(3),
                                "tangential_force": rng.random((4, 2))}}, out)
    good = {"normal": [[1.0, 0.0]], "normal_force": [1.0], "tangential_force": [[0.0, 0.1]]}
    with pytest.raises(GranmechError, match="not among the stages"):
        figures.fig9_rho({"a": good}, out, reference={"b": good})
    with pytest.raises(GranmechError, match=r"shape \(N,\)"):
        figures.fig6_rotations({"a": np.zeros((4, 1)), "b": np.zeros((4, 3))}, out)
    with pytest.raises(GranmechError, match="Lambda must have shape"):
        figures.fig7_lambda({"a": np.zeros((4, 2, 3))}, out)
    with pytest.raises(GranmechError, match="nothing to plot"):
        figures.fig3b_normals({}, out)
    with pytest.raises(GranmechError, match=r"shape \(n, 2 or 3\)"):
        figures.fig3b_normals({"a": np.ones(5)}, out)
    assert not os.path.exists(out)  # every check comes before any file is written


def test_figure_function_on_plain_arrays(tmp_path):
    """fig9 with a Coulomb law: rho = f_s / (f_n mu), signed as in Fig. 8, each contact once;
    the same data gives byte-identical SVG files."""
    normal = np.array([[1.0, 0.0], [0.0, 1.0], [np.sqrt(0.5), np.sqrt(0.5)], [1.0, 0.0]])
    fn = np.array([2.0, 1.0, 4.0, 0.0])  # the last one lost
    ft = np.array([[0.0, -0.5], [0.25, 0.0], [0.0, 0.0], [0.0, 1.0]])
    entry = {"normal": normal, "normal_force": fn, "tangential_force": ft}
    paths = figures.fig9_rho({"stage 3": entry}, str(tmp_path / "a"), friction_coefficient=0.5)
    assert [os.path.basename(p) for p in paths] == ["fig9_rho.png", "fig9_rho.svg", "fig9_rho.csv"]
    rows = _read(paths[2])
    assert [int(r["contact"]) for r in rows] == [0, 1, 2]
    # s = e_z x n; f_s = -f_t . s: n = x, s = y, f_t = -0.5 y -> f_s = 0.5; rho = 0.5 / (2 * 0.5)
    assert [float(r["rho"]) for r in rows] == pytest.approx([0.5, 0.5, 0.0])
    assert [float(r["theta_deg"]) for r in rows] == pytest.approx([0.0, 90.0, 45.0])
    again = figures.fig9_rho({"stage 3": entry}, str(tmp_path / "b"), friction_coefficient=0.5)
    with open(paths[1], "rb") as a, open(again[1], "rb") as b:
        assert a.read() == b.read()


def test_friction_coefficient_from_the_run_configuration(tmp_path):
    """rho of a Hertz-Mindlin run is scaled by tan(phi_mu) of config.json; bonded: None."""
    (tmp_path / "config.json").write_text(json.dumps({"law": {"name": "hertz-mindlin", "shear_modulus": 2.1e9,
                                                              "poisson_ratio": 0.1, "friction_angle": 15.0}}))
    assert run_friction_coefficient(str(tmp_path)) == pytest.approx(np.tan(np.radians(15.0)), rel=1e-14)
    (tmp_path / "config.json").write_text(json.dumps({"law": {"name": "bonded", "kn": KN, "ks": KS}}))
    assert run_friction_coefficient(str(tmp_path)) is None


def test_fig3b_counts_fractions_of_the_first_stage_so_lost_contacts_show(tmp_path):
    """Half the contacts lost, all of them along y: the second rose sums to 0.5 and has
    nothing along y, instead of a rose renormalised to 1."""
    rng = np.random.default_rng(3)
    theta = rng.uniform(0, 2 * np.pi, 400)
    normals = np.column_stack([np.cos(theta), np.sin(theta)])
    along_x = np.abs(normals[:, 0]) >= np.abs(normals[:, 1])
    kept = normals[along_x][: 200]
    figures.fig3b_normals({"stage 1": normals[:400], "stage 4": kept}, str(tmp_path))
    fractions = _by_stage(_read(tmp_path / "fig3b_normals.csv"), "fraction")
    assert fractions["stage 1"].sum() == pytest.approx(1.0)
    assert fractions["stage 4"].sum() == pytest.approx(len(kept) / 400)


def test_contact_fractions_are_of_the_total_at_the_start(generated):
    """Fig. 3a counts both sliding and lost contacts as fractions of the contacts that
    carried force at the start (the paper's 'percentage of contacts'), not sliding of
    those still active."""
    from dataclasses import replace

    from granmech.mechanics.system import start_state
    from granmech.runs.folder import active_keys, contact_fractions

    res, law = generated[(2, "hertz-mindlin")]
    ss = start_state(res.packing, res.contacts, res.state)
    start = active_keys(ss.contacts, ss.contact_state)
    st = ss.contact_state
    c = len(st.lost)
    lost = np.zeros(c, dtype=bool)
    lost[: c // 2] = True
    sliding = np.zeros(c, dtype=bool)
    sliding[c // 2: c // 2 + c // 4] = True
    later = replace(ss, contact_state=replace(st, lost=lost | st.lost, sliding=sliding))
    out = contact_fractions(start, later)
    n_start = len(start)
    assert out["sliding_of_start"] == pytest.approx((sliding & ~(lost | st.lost)).sum() / n_start)
    assert out["lost_since_start"] == pytest.approx(len(start - active_keys(later.contacts, later.contact_state))
                                                    / n_start)


# ---------------------------------------------------------------- Fig. 9's radius; text legible in the report
def _spy_save(monkeypatch) -> dict:
    """The figures drawn through figures._save while the test runs: name -> Figure."""
    drawn = {}
    save = figures._save

    def spy(fig, out, name, header, rows):
        drawn[name] = fig
        return save(fig, out, name, header, rows)

    monkeypatch.setattr(figures, "_save", spy)
    return drawn


def _bonded_contacts(rng, n: int, extremes=(-658.0, 358.0)) -> dict:
    """n bonded contacts with |rho| about 1 at most, but for the first ones: f_n near 0
    and rho = ``extremes``."""
    theta = rng.uniform(0, 2 * np.pi, n)
    normal = np.column_stack([np.cos(theta), np.sin(theta)])
    fn = rng.uniform(0.5, 1.0, n)
    fs = 0.3 * np.sin(2 * theta) + 0.1 * rng.normal(size=n)
    k = len(extremes)
    fn[:k] = 1e-3
    fs[:k] = 1e-3 * np.asarray(extremes)
    s_axis = np.column_stack([-normal[:, 1], normal[:, 0]])  # f_s = -f_t . (e_z x n)
    return {"normal": normal, "normal_force": fn, "tangential_force": -fs[:, None] * s_axis}


def test_fig9_radius_shows_the_spread_of_rho_with_bonded_contacts_near_fn_0(tmp_path, monkeypatch):
    """Bonded contacts whose f_n tends to 0 have rho of hundreds (here -658 and 358): on
    a linear radius from -658 to 358 every other contact (|rho| < ~1) lay on one circle.
    The radius drawn is figures.rho_radius(rho): nothing clipped, the bulk spread over
    a fair part of it; the CSV keeps every value, unscaled."""
    drawn = _spy_save(monkeypatch)
    paths = figures.fig9_rho({"stage 3": _bonded_contacts(np.random.default_rng(5), 300)}, str(tmp_path))
    rho = np.array([float(r["rho"]) for r in _read(paths[2])])
    assert rho.min() == pytest.approx(-658.0) and rho.max() == pytest.approx(358.0)
    ax = drawn["fig9_rho"].axes[0]
    radii = np.asarray(next(line for line in ax.get_lines() if line.get_label() == "simulation").get_ydata())
    np.testing.assert_allclose(radii, np.tile(figures.rho_radius(rho), 2), rtol=1e-12)
    lo, hi = ax.get_rmin(), ax.get_rmax()
    assert lo <= radii.min() and radii.max() <= hi  # every contact on the figure
    assert np.ptp(radii[np.abs(np.tile(rho, 2)) <= 1]) / (hi - lo) > 0.15  # not one circle
    assert (figures.rho_radius(1.0) - figures.rho_radius(-1.0)) / (hi - lo) > 0.2
    # the scale: rho itself on [-1, 1], increasing (the order of the contacts kept), NaN kept
    np.testing.assert_array_equal(figures.rho_radius([-1.0, -0.25, 0.0, 0.5, 1.0]), [-1.0, -0.25, 0.0, 0.5, 1.0])
    assert figures.rho_radius([-100.0, 10.0]) == pytest.approx([-3.0, 2.0])
    assert np.all(np.diff(figures.rho_radius(np.linspace(-1e3, 1e3, 20001))) > 0)
    assert np.isnan(figures.rho_radius(np.nan))


def test_shown_text_px_scales_a_wide_figure_down_to_the_report_column():
    from matplotlib.figure import Figure

    narrow = Figure(figsize=(4, 3))
    narrow.text(0.5, 0.5, "a", fontsize=12)
    assert plotting.shown_text_px(narrow) == pytest.approx(12 * plotting.DPI / 72)  # shown at its own size
    wide = Figure(figsize=(2 * plotting.REPORT_WIDTH_PX / plotting.DPI, 3))
    wide.text(0.5, 0.5, "a", fontsize=12)
    wide.text(0.1, 0.1, " ", fontsize=2)  # empty: not shown
    assert plotting.shown_text_px(wide) == pytest.approx(6 * plotting.DPI / 72)  # scaled by one half


def test_report_width_is_the_report_column():
    import re

    from granmech.study.pages import STYLE

    body = re.search(r"body\{[^}]*max-width:(\d+)px[^}]*padding:0 (\d+)px", STYLE)
    assert plotting.REPORT_WIDTH_PX == int(body.group(1)) - 2 * int(body.group(2))


@pytest.mark.parametrize("which", ["run2d", "run3d"])
def test_every_figure_of_a_run_is_legible_in_the_report(which, request):
    """Every text of every plot_run figure (3D: four stages, the widest Fig. 9) is at
    least MIN_TEXT_PX once the report shows the figure at most REPORT_WIDTH_PX wide."""
    run_dir, _ = request.getfixturevalue(which)
    shown = SHOWN[run_dir]
    assert sorted(shown) == sorted(NAMES)
    assert {name: round(px, 1) for name, px in shown.items() if px < plotting.MIN_TEXT_PX} == {}


def test_figures_of_the_study_report_are_legible(tmp_path, monkeypatch):
    """The report's other figures at their widest: Fig. 2 with its note on a curve that
    runs on, Fig. 9 of four stages, the hypotheses' moduli of four packings and the
    kinematic curves."""
    drawn = _spy_save(monkeypatch)
    out = str(tmp_path)
    strain = np.linspace(0.0, 0.01, 6)
    fig2 = {"simulation": {"increment": np.arange(6), "axial_strain": strain, "stress_ratio": 1 + 100 * strain,
                           "volumetric_strain": 0.1 * strain},
            "uniform-strain": {"increment": np.arange(6), "axial_strain": 5 * strain, "stress_ratio": 1 + 90 * strain,
                               "volumetric_strain": 0.2 * strain}}
    figures.fig2_stress_strain(fig2, out, marks={"1": 0, "2": 2, "3, 4": 5})
    contacts = _bonded_contacts(np.random.default_rng(2), 200)
    figures.fig9_rho({f"stage {k} (increment {k})": contacts for k in (1, 2, 3, 4)}, out,
                     reference={"stage 2 (increment 2)": {**contacts, "increment": 2}})
    record = {"relative_difference": {"E_xx": -0.1, "E_yy": -0.2, "G_xy": -0.3, "nu_xy": 0.1}}
    figures.fig_hypotheses({f"packing {k} (1000 spheres)": {m: record for m in figures.HYPOTHESIS_ESTIMATES}
                            | {"static": {"error": "mechanism"}} for k in "ABCD"}, out)
    kinematic = {m: {"increment": np.arange(6), "axial_strain": f * strain, "stress_ratio": 1 + 100 * strain}
                 for m, f in (("simulation", 1.0), ("uniform-strain", 0.3), ("particle", 0.5), ("pair", 0.7))}
    figures.fig_kinematic_curves(kinematic, out)
    shown = {name: plotting.shown_text_px(fig) for name, fig in drawn.items()}
    assert sorted(shown) == ["fig2_stress_strain", "fig9_rho", "hypotheses_moduli", "kinematic_curves"]
    assert {name: round(px, 1) for name, px in shown.items() if px < plotting.MIN_TEXT_PX} == {}
