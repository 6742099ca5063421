"""``granmech reproduce --quick`` end to end on reduced packings (issue: the paper's study).

Runs the six cases (A, B, C x bonded, frictional) by both methods on packings of a few
tens of particles and checks that every figure and table is produced, and that every
number in the tables and the report is finite.
"""

from __future__ import annotations

import csv
import html
import json
import math
import re

import pytest

from granmech.cli import main
from granmech.runtime.csvfiles import read_float
from granmech.study.reproduce import CASES
from granmech.study.measurements import strain_difference

FIGURES = ("fig2_stress_strain", "fig3a_contacts", "fig3b_normals", "fig4_displacements", "fig5_zeta",
           "fig6_rotations", "fig7_lambda", "fig9_rho")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--quick", "--particles", "24", "--quiet", "--out", str(out)]) == 0
    return out


def _numbers(rows):
    for row in rows:
        for value in row:
            try:
                yield float(value)
            except ValueError:
                continue


def test_every_figure_of_every_case(reproduced):
    for case in CASES:
        folder = reproduced / "figures" / case.name
        for base in FIGURES:
            for ext in (".png", ".svg", ".csv"):
                path = folder / (base + ext)
                assert path.exists() and path.stat().st_size > 0, path


def test_tables_are_complete_and_finite(reproduced):
    with open(reproduced / "table1_packings.csv", newline="") as fh:
        table1 = list(csv.reader(fh))[1:]
    assert {r[0] for r in table1} == {"A", "B", "C"}
    assert len(table1) == 3 + len(CASES)  # the paper's row and one per case
    # B's two sizes: 12.7 mm and 12.7/1.4 = 9.07 mm (the size ratio multiplies)
    assert {r[2] for r in table1 if r[0] == "B" and r[1] != "paper"} == {"0.0127 and 0.00907"}
    # the bonded rows are the isotropic state the bonded tests start from: the preset's
    # confining stress (17.25 kPa for A and B, 69 kPa for C), not the geometry before the
    # bonded confinement
    from granmech.generation.presets import get_preset

    for r in table1:
        if r[1] == "granmech bonded":
            assert float(r[-1]) == pytest.approx(get_preset(r[0]).pressure, rel=0.01), r  # (was 52 Pa for A)
    with open(reproduced / "table3_moduli.csv", newline="") as fh:
        table3 = list(csv.reader(fh))[1:]
    assert {r[0] for r in table3} == {c.name for c in CASES}
    for rows in (table1, table3):
        assert all(math.isfinite(v) for v in _numbers(rows))
    # Table 3 rows of C carry the paper's values beside ours
    c = [r for r in table3 if r[0] == "C-frictional"]
    assert [r[1] for r in c] == ["E_xx", "E_yy", "E_zz", "G_xy"] and all(r[2] and r[3] for r in c)


VERDICTS = ("holds", "partly", "does not hold", "undetermined", "not tested", "packing difference")
FIELDS = ("group", "key", "where", "quote", "packing", "measured", "rule", "verdict", "note")


def test_report_holds_every_claim_and_no_undefined_number(reproduced):
    summary = json.loads((reproduced / "summary.json").read_text())
    report = (reproduced / "report.html").read_text()
    assert len(summary["claims"]) >= 26
    for claim in summary["claims"]:
        assert claim["verdict"] in VERDICTS
        assert claim["quote"].strip() and claim["rule"].strip() and claim["where"].strip()
        assert html.escape(claim["quote"].replace("$", "")) in report
        assert html.escape(claim["rule"]) in report
        if claim["verdict"] == "not tested":
            assert claim["note"].strip(), claim["key"]  # every "not tested" says why
        else:
            assert claim["measured"].strip(), claim["key"]
    assert sum(summary["verdict_counts"].values()) == len(summary["claims"])
    assert report.count("data:image/png;base64,") >= len(CASES) + 7  # Fig. 2 per case, Figs. 3-10 of A
    text = re.sub(r"<img[^>]*>", "", report)
    assert not re.search(r"\b(nan|inf)\b", text, flags=re.IGNORECASE)
    for run in summary["runs"]:
        assert run[3] >= 2 and math.isfinite(run[4]) and run[4] > 1.0


def test_claims_csv_carries_the_same_fields(reproduced):
    summary = json.loads((reproduced / "summary.json").read_text())
    with open(reproduced / "claims.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == FIELDS + ("figure", "threshold")
    assert [r["key"] for r in rows] == [c["key"] for c in summary["claims"]]
    for row, claim in zip(rows, summary["claims"]):
        assert all(row[f] == claim[f] for f in FIELDS)
        for f in ("figure", "threshold"):  # the deciding figure, as a number (an empty cell where none)
            assert read_float(row[f]) == claim[f] or (row[f] == "" and math.isnan(claim[f]))
    # the paper's own tables and the K_s variation run are judged too
    keys = {r["key"] for r in rows}
    assert {"table1_contacts_consistent", "hertz_mindlin_ks_range", "bonded_ks_half_kn"} <= keys
    assert next(r for r in rows if r["key"] == "ks_range_similar")["verdict"] != "not tested"
    assert next(r for r in rows if r["key"] == "particle_stress_mean_equals_stress")["verdict"] == "holds"


def test_report_quotes_the_papers_tables_and_names_its_limits(reproduced):
    report = (reproduced / "report.html").read_text()
    for rel in ("+6.8%", "-4.3%", "-4.2%", "+3.5%"):  # Table 3's (US - sim)/sim, packing C
        assert rel in report
    assert "5.49×10<sup>5</sup> kPa" in report and "1,414" in report and "5.83×10<sup>-9</sup>" in report
    assert "Limits of this reproduction" in report and "docs/conventions.md, Packings" in report
    assert "--particles 24" in report and "--quick" in report
    assert "where it stopped and why" in report


#: a mention of the project's own work items ("issue 23", "item 6", "#12"); CSS colours
#: (``color:#555``) and HTML entities (``&#8201;``) are not
WORK_ITEM = re.compile(r"\b(?:issues?|items?|tickets?|PR)\s*#?\s*\d+|(?<![&\w:])#\d{1,4}\b|\bthe issue's\b", re.I)


def test_user_visible_text_speaks_of_the_project_only():
    """No string of the package -- messages, report text, claims, captions, help,
    docstrings -- nor README.md or docs/ names a work item of the project's tracker
    (code comments may)."""
    import ast
    import pathlib

    import granmech

    found = []
    for path in sorted(pathlib.Path(granmech.__file__).parent.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                found += [f"{path.name}:{node.lineno}: {m.group(0)!r}" for m in WORK_ITEM.finditer(node.value)]
    root = pathlib.Path(__file__).resolve().parents[1]  # the user's documentation too
    for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        found += [f"{path.name}: {m.group(0)!r}" for m in WORK_ITEM.finditer(path.read_text(encoding="utf-8"))]
    assert found == []
    assert WORK_ITEM.search("the relaxation engine (issue 13)") and WORK_ITEM.search("see #12")
    assert not WORK_ITEM.search("td{color:#555} &#8201; item 'a'")


def test_the_report_speaks_of_the_project_only(reproduced):
    for name in ("report.html", "claims.csv", "summary.json"):
        text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", (reproduced / name).read_text(encoding="utf-8"))
        assert [m.group(0) for m in WORK_ITEM.finditer(html.unescape(text))] == [], name


def test_strain_difference_of_known_curves():
    """Two curves whose strains differ by exactly 10 % at every stress ratio."""
    import numpy as np

    ratio = np.linspace(1.0, 3.0, 21)
    strain = 1e-3 * (ratio - 1.0) ** 1.5
    levels, diff = strain_difference(ratio, 1.1 * strain, ratio, strain)
    assert levels.min() >= 1.05 and levels.max() == 3.0
    np.testing.assert_allclose(diff, 0.1, rtol=1e-12)


def test_one_packing_per_letter_loaded_with_both_laws(reproduced):
    """As in the paper's Table 1, the bonded and the frictional case of a packing start
    from the same particles (positions, radii and cell identical), each with its law."""
    import numpy as np

    for preset in ("A", "B", "C"):
        with np.load(reproduced / "packings" / f"{preset}-frictional.npz") as f, \
                np.load(reproduced / "packings" / f"{preset}-bonded.npz") as b:
            for key in ("positions", "radii", "cell"):
                assert np.array_equal(f[key], b[key]), (preset, key)
            assert not np.array_equal(f["normal_force"], b["normal_force"])  # each law's own forces


def test_each_case_runs_on_its_engine_and_the_report_names_it(reproduced):
    """``--engine auto``: Newton for the bonded cases, the relaxation engine for the
    frictional ones; the run configurations, the summary and the report agree."""
    summary = json.loads((reproduced / "summary.json").read_text())
    assert summary["engine"] == "auto"
    for name, engine in summary["engines"].items():
        assert engine == ("newton" if "bonded" in name else "relaxation"), name
        config = json.loads((reproduced / "runs" / name / "config.json").read_text())
        assert config["solver"]["engine"] == engine
    report = (reproduced / "report.html").read_text()
    assert "Engine of the simulation curves" in report and "A-frictional" in report


def test_the_report_prints_the_order_of_every_2d_packing(reproduced):
    """Issue 12: the report gives |psi6| and the fullest 5-degree normal bin of each 2D
    packing (and Q6 in 3D), from the summary's numbers."""
    summary = json.loads((reproduced / "summary.json").read_text())
    report = (reproduced / "report.html").read_text()
    for name, info in summary["packings"].items():
        order = info["order"]
        if name.startswith(("A", "B")):
            assert 0 <= order["psi6"] <= 1 and 0 < order["max_normal_bin_fraction"] <= 1
            assert f"{order['psi6']:.3f}" in report
        else:
            assert f"{order['q6']:.3f}" in report


# ---------------------------------------------------------------- beyond the paper (issue 14)
HYPOTHESES = ("uniform-strain", "static", "particle", "pair", "simulation")
EXTRA = ("beads", "YADE")


def _hypotheses_csv(reproduced):
    with open(reproduced / "hypotheses_moduli.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_case_and_method_in_the_hypotheses_csv_and_summary(reproduced):
    """Each case (and the two extra packings) has every method: moduli with their
    relative difference to the simulation, or the one-line reason it raised."""
    summary = json.loads((reproduced / "summary.json").read_text())
    hyp = summary["hypotheses"]
    names = [c.name for c in CASES] + list(EXTRA)
    assert list(hyp) == names
    rows = _hypotheses_csv(reproduced)
    assert list(rows[0]) == ["case", "method", "modulus", "value_Pa", "relative_difference_to_simulation", "error"]
    for name in names:
        assert list(hyp[name]) == list(HYPOTHESES)
        for method, rec in hyp[name].items():
            mine = [r for r in rows if r["case"] == name and r["method"] == method]
            assert mine, (name, method)
            if "error" in rec:
                assert rec["error"].strip() and "\n" not in rec["error"]
                assert len(mine) == 1 and mine[0]["error"] == rec["error"] and not mine[0]["value_Pa"]
                continue
            assert set(rec["relative_difference"]) <= set(rec["moduli"])
            keys = [k for k in rec["moduli"] if k.startswith(("E_", "G_"))]
            assert [r["modulus"] for r in mine] == keys
            for r in mine:
                value, rel = float(r["value_Pa"]), float(r["relative_difference_to_simulation"])
                assert math.isfinite(value) and value > 0 and math.isfinite(rel)
                assert value == pytest.approx(rec["moduli"][r["modulus"]], rel=1e-12)
                sim = hyp[name]["simulation"]["moduli"][r["modulus"]]
                assert rel == pytest.approx((value - sim) / sim, rel=1e-9, abs=1e-12)
        if name in summary["moduli"]:  # the same tangent as Table 3's two methods
            for method in ("uniform-strain", "simulation"):
                for k, v in summary["moduli"][name][method].items():
                    assert hyp[name][method]["moduli"][k] == pytest.approx(v, rel=1e-9)
    # the generated beads: max(particles, 60) spheres under --particles 24; YADE's 100
    extra = summary["hypotheses_packings"]
    assert extra["beads"]["n_particles"] == 60 and extra["YADE"]["n_particles"] == 100
    assert extra["YADE"]["n_contacts"] > 0 and "error" not in hyp["YADE"]["simulation"]
    assert summary["hypotheses_seconds"] > 0


def test_particle_and_pair_lie_between_the_simulation_and_uniform_strain(reproduced):
    """C_sim <= C_particle, C_pair <= C_us in the Loewner order (docs/hypotheses.md,
    H3): the diagonal Voigt entries, and the Young's and shear moduli (1 / diagonal of
    the compliance, ordered the other way), are ordered, for every case."""
    import numpy as np

    hyp = json.loads((reproduced / "summary.json").read_text())["hypotheses"]
    for name, methods in hyp.items():
        sim, us = methods["simulation"], methods["uniform-strain"]
        d_sim, d_us = np.diag(sim["voigt"]), np.diag(us["voigt"])
        tol = 1e-9 * np.abs(d_us).max()
        for method in ("particle", "pair"):
            assert "error" not in methods[method], (name, method, methods[method].get("error"))
            d = np.diag(methods[method]["voigt"])
            assert np.all(d_sim - tol <= d) and np.all(d <= d_us + tol), (name, method, d_sim, d, d_us)
            for key, value in methods[method]["moduli"].items():
                if key.startswith(("E_", "G_")):
                    lo, hi = sim["moduli"][key], us["moduli"][key]
                    assert lo * (1 - 1e-9) <= value <= hi * (1 + 1e-9), (name, method, key)


def test_the_report_has_the_section_and_its_figure(reproduced):
    import base64

    report = (reproduced / "report.html").read_text()
    title = "Beyond the paper: other micromechanical hypotheses"
    assert report.count(title) == 1
    start = report.index(title)
    assert report.index("<h2>The paper's statements</h2>") < start < report.index("<h2>Figures</h2>")
    folder = reproduced / "figures" / "beyond"
    for ext in (".png", ".svg", ".csv"):
        path = folder / ("hypotheses_moduli" + ext)
        assert path.exists() and path.stat().st_size > 0, path
    png = base64.b64encode((folder / "hypotheses_moduli.png").read_bytes()).decode("ascii")
    assert png in report[start:report.index("<h2>Figures</h2>")]
    with open(folder / "hypotheses_moduli.csv", newline="") as fh:
        drawn = list(csv.DictReader(fh))
    assert {r["packing"].split(" ")[0] for r in drawn} == {"A-frictional", "C-frictional", "beads", "YADE"}
    assert {r["method"] for r in drawn} <= {"uniform-strain", "static", "particle", "pair"}
    section = report[start:report.index("<h2>Figures</h2>")]
    for head in ("simulation (Pa)", "(uniform-strain − sim)/sim", "(static − sim)/sim", "(particle − sim)/sim",
                 "(pair − sim)/sim"):
        assert html.escape(head) in section
    assert "60 spheres" in section and "100 spheres" in section


def test_the_sentences_name_the_closest_method_from_the_csv(reproduced):
    """Per packing, the method with the smallest mean |(est - sim)/sim| over the rows of
    hypotheses_moduli.csv is the one the report names."""
    summary = json.loads((reproduced / "summary.json").read_text())
    report = (reproduced / "report.html").read_text()
    rows = _hypotheses_csv(reproduced)
    extra = summary["hypotheses_packings"]
    for name in summary["hypotheses"]:
        means = {}
        for method in HYPOTHESES[:-1]:
            rel = [abs(float(r["relative_difference_to_simulation"])) for r in rows
                   if r["case"] == name and r["method"] == method and r["value_Pa"]]
            if rel:
                means[method] = sum(rel) / len(rel)
        best = min(means, key=means.get)
        label = f"{name} ({extra[name]['n_particles']} spheres)" if name in extra else name
        sentence = f"<b>{html.escape(label)}</b>: closest to the simulation is <b>{best}</b>"
        assert sentence in report, (name, best, means)
        assert summary["hypotheses_verdicts"][name]["closest"] == best


def _stress_strain(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [float(r["stress_ratio"]) for r in rows], [float(r["axial_strain"]) for r in rows]


def test_the_kinematic_curves_of_packing_a_frictional_from_their_runs(reproduced):
    """The particle and pair paths of packing A frictional run to 25 % past the
    simulation's failure ratio; the report's strains at each stress ratio are those of
    the runs' stress_strain.csv (interpolated on the rising branch, by hand here), and
    its relative differences and closest methods follow from them."""
    summary = json.loads((reproduced / "summary.json").read_text())
    kin = summary["kinematic_curves"]
    runs = reproduced / "runs"
    curves = {m: _stress_strain(runs / "A-frictional" / m / "stress_strain.csv")
              for m in ("simulation", "uniform-strain")}
    curves.update({m: _stress_strain(runs / "A-frictional-hypotheses" / m / "stress_strain.csv")
                   for m in ("particle", "pair")})
    failure = max(curves["simulation"][0])
    assert kin["failure"] == failure and kin["levels"][-1] == failure
    assert kin["levels"][:-1] == pytest.approx([1.25 + 0.25 * k for k in range(len(kin["levels"]) - 1)])
    top = math.ceil(1.25 * failure / 0.05) * 0.05
    for m in ("particle", "pair"):
        assert max(curves[m][0]) == pytest.approx(top, rel=1e-6)
        assert kin["ends"][m]["status"] == f"reached stress ratio {top:g}"

    def strain_at(ratio, strain, level):
        peak = ratio.index(max(ratio))
        for k in range(peak + 1):
            low = max(ratio[:k]) if k else -math.inf
            if ratio[k] >= level and ratio[k] > low:
                if k == 0:
                    return strain[0]
                return strain[k - 1] + (level - low) * (strain[k] - strain[k - 1]) / (ratio[k] - low)
        return None

    for k, level in enumerate(kin["levels"]):
        sim = strain_at(*curves["simulation"], level)
        assert kin["strain"]["simulation"][k] == pytest.approx(sim, rel=1e-9)
        gaps = {}
        for m in ("uniform-strain", "particle", "pair"):
            e = strain_at(*curves[m], level)
            assert kin["strain"][m][k] == pytest.approx(e, rel=1e-9)
            gaps[m] = (e - sim) / sim
            assert kin["gap"][m][k] == pytest.approx(gaps[m], rel=1e-9, abs=1e-12)
        assert kin["closest"][k] == min(gaps, key=lambda m: abs(gaps[m]))
    report = (reproduced / "report.html").read_text()
    assert "Stress-strain curves of the kinematic hypotheses (packing A frictional)" in report
    for ext in (".png", ".svg", ".csv"):
        assert (reproduced / "figures" / "beyond" / ("kinematic_curves" + ext)).stat().st_size > 0


def test_a_method_that_raises_is_recorded_with_its_reason(monkeypatch):
    """A GranmechError (e.g. static with sliding contacts) is one method's record, not a
    failed study; the YADE packing is found as package data."""
    from granmech.contacts import detect_contacts
    from granmech.errors import GranmechError
    from granmech.io import read_packing
    from granmech.laws import make_law
    from granmech.hypotheses import registry as hypotheses
    from granmech.study.beyond import GLASS_BEADS, _hypotheses_rows, hypotheses_moduli, yade_packing_path

    with yade_packing_path() as path:
        pk = read_packing(str(path)).packing
    law = make_law("hertz-mindlin", **GLASS_BEADS)
    contacts = detect_contacts(pk)
    state = law.initial_state(contacts, pk.radii)
    real = hypotheses.estimate_moduli

    def fake(packing, cs, st, lw, method, **kw):
        if method == "static":
            raise GranmechError("a sliding contact: the static hypothesis needs sticking contacts\nsecond line")
        return real(packing, cs, st, lw, method, **kw)

    monkeypatch.setattr(hypotheses, "estimate_moduli", fake)
    rec = hypotheses_moduli(pk, contacts, state, law)
    assert rec["static"]["error"] == "a sliding contact: the static hypothesis needs sticking contacts"
    assert all("moduli" in rec[m] for m in HYPOTHESES if m != "static")
    rows = [r for r in _hypotheses_rows({"YADE": rec}) if r[1] == "static"]
    assert rows == [["YADE", "static", "", "", "", rec["static"]["error"]]]


# ----------------------------------------------------------------------------- --sizes
def test_sizes_are_parsed_and_bad_lists_refused_in_one_line():
    from granmech.errors import GranmechError
    from granmech.study.sizes import parse_sizes

    assert parse_sizes("paper,1000") == [None, 1000]
    assert parse_sizes(" 200 , Paper ") == [200, None]
    for text, words in (("paper", "at least 2 sizes"), ("paper,paper", "twice"), ("paper,15", "at least 16"),
                        ("paper,1e3", "'1e3'"), ("paper,", "''")):
        with pytest.raises(GranmechError) as info:
            parse_sizes(text)
        assert words in str(info.value) and len(str(info.value).splitlines()) == 1, (text, info.value)


def test_the_sizes_report_puts_each_claims_verdicts_side_by_side(tmp_path, monkeypatch):
    """reproduce_sizes runs the study once per size into its own folder (the particles
    handed down as given) and tabulates each claim's verdict per size: a claim whose
    verdicts differ, or that one size lacks, is marked changed; sizes.csv has one row
    per claim and size."""
    from granmech.study import measurements, sizes

    verdicts = {None: {"a": "holds", "b": "partly"}, 1000: {"a": "holds", "b": "does not hold", "c": "holds"}}
    calls = []

    def fake(out, quick=False, particles=None, seed=0, progress=None, engine="auto", resume=False, overwrite=False):
        calls.append((out, particles, quick, seed, engine))
        claims = [{"key": k, "packing": "A", "quote": f"claim {k}", "group": "g", "where": "p. 1", "verdict": v,
                   "measured": f"{k} at {particles}", "rule": "r"} for k, v in verdicts[particles].items()]
        return {"claims": claims, "verdict_counts": measurements.verdict_counts(claims),
                "packings": {"A-frictional": {"n_particles": particles or 276}}}

    monkeypatch.setattr(sizes, "reproduce", fake)
    comparison = sizes.reproduce_sizes(str(tmp_path), [None, 1000], quick=True, seed=3)
    assert [c[:2] for c in calls] == [(str(tmp_path / "paper"), None), (str(tmp_path / "n1000"), 1000)]
    assert all(c[2:] == (True, 3, "auto") for c in calls)
    by_key = {c["key"]: c for c in comparison["claims"]}
    assert [c["key"] for c in comparison["claims"]] == ["a", "b", "c"]
    assert {k: c["changed"] for k, c in by_key.items()} == {"a": False, "b": True, "c": True}
    assert by_key["b"]["verdicts"] == {"paper": "partly", "n1000": "does not hold"}
    with open(tmp_path / "sizes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 and {(r["key"], r["size"], r["verdict"]) for r in rows} >= {("c", "n1000", "holds")}
    report = (tmp_path / "report.html").read_text()
    assert "<b>2</b> of 3 statements change their verdict" in report
    assert "href='paper/report.html'" in report and "href='n1000/report.html'" in report
    assert json.loads((tmp_path / "sizes.json").read_text())["verdict_counts"]["n1000"]["does not hold"] == 1


def test_sizes_and_particles_exclude_each_other(tmp_path, capsys):
    assert main(["reproduce", "--sizes", "paper,1000", "--particles", "100", "--out", str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err
    assert "--sizes and --particles exclude each other" in err and len(err.strip().splitlines()) == 1
    assert main(["reproduce", "--sizes", "paper", "--out", str(tmp_path / "o")]) != 0
    assert "at least 2 sizes" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_the_kinematic_section_does_not_call_a_capped_simulation_a_failure():
    """A simulation stopped by a strain cap did not fail: the section says so, and its
    last level is the simulation's largest stress ratio, not its failure."""
    from granmech.study.beyond import _kinematic_html

    kin = {"levels": [1.25, 1.4], "strain": {"simulation": [1e-4, 3e-4]},
           "gap": {"uniform-strain": [-0.4, -0.5], "particle": [-0.3, -0.45], "pair": [-0.2, -0.4]},
           "closest": ["pair", "pair"], "failure": 1.4,
           "ends": {"simulation": {"stress_ratio": 1.4, "axial_strain": 5e-4, "status": "reached axial strain 0.05"},
                    **{m: {"stress_ratio": 1.75, "axial_strain": 2e-4, "status": "reached stress ratio 1.75"}
                       for m in ("uniform-strain", "particle", "pair")}}}
    text = _kinematic_html(kin, None)
    assert "1.4 (largest)" in text and "(failure)" not in text
    assert "the simulation did not fail (reached axial strain 0.05)" in text
    assert "fails at" not in text and "none has a peak" not in text
    kin["ends"]["simulation"]["status"] = "failure at stress ratio 1.4: the strain ran past 0.01"
    text = _kinematic_html(kin, None)
    assert "1.4 (failure)" in text and "the simulation fails at a stress ratio of 1.4" in text
