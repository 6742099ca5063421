"""The study as an ensemble over seeds (granmech.ensembles.seeds): the seed list, the ensemble
rule on hand-made verdicts, and ``reproduce --seeds`` end to end with its resume."""

from __future__ import annotations

import json
import os

import pytest

from granmech.study.claims.statements import FAILS, HOLDS, PARTLY, UNDETERMINED
from granmech.cli import main
from granmech.ensembles.seeds import AGREEMENT, ensemble_verdict, parse_seeds
from granmech.errors import GranmechError


def test_parse_seeds():
    assert parse_seeds("0-7") == list(range(8))
    assert parse_seeds("0,3,5-6") == [0, 3, 5, 6]
    for bad in ("3", "1,1", "5-2", "a-b", "0-300"):
        with pytest.raises(GranmechError):
            parse_seeds(bad)


def test_ensemble_rule_needs_agreement_and_a_figure_clear_of_its_threshold():
    """Holds: >= 80 % of the seeds hold and the 95 % interval of the deciding figure lies
    on the holding side; the same verdicts with a figure straddling the threshold, or
    fewer agreeing seeds, are undetermined."""
    assert AGREEMENT == 0.8
    clear = [0.02, 0.03, 0.025, 0.035, 0.03, 0.028, 0.022, 0.031]  # max |diff| below 10 %: holds below
    assert ensemble_verdict([HOLDS] * 8, clear, 0.10, False)[0] == HOLDS
    straddle = [0.02, 0.09, 0.095, 0.098, 0.2, 0.05, 0.099, 0.097]
    verdict, reason = ensemble_verdict([HOLDS] * 8, straddle, 0.10, False)
    assert verdict == UNDETERMINED and "does not clear" in reason
    five = [HOLDS] * 5 + [FAILS] * 3
    assert ensemble_verdict(five, clear, 0.10, False)[0] == UNDETERMINED
    assert ensemble_verdict([FAILS] * 8, [0.3 + 0.01 * k for k in range(8)], 0.10, False)[0] == FAILS
    # no figure rule: the frequencies alone
    assert ensemble_verdict([PARTLY] * 7 + [HOLDS], [float("nan")] * 8, float("nan"), True)[0] == PARTLY


@pytest.mark.slow
def test_reproduce_seeds_end_to_end_and_resume(tmp_path):
    """Two seeds of the quick study on 24-particle packings: each seed's own study and
    report, the ensemble table over both, and a resume that keeps both seeds untouched."""
    out = tmp_path / "ens"
    # (two local workers: CI's two cores run the two seeds at once)
    args = ["reproduce", "--quick", "--particles", "24", "--seeds", "0-1", "--workers", "2", "--quiet",
            "--out", str(out)]
    assert main(args) == 0
    result = json.loads((out / "ensemble.json").read_text())
    assert result["seeds"] == [0, 1] and (out / "report.html").exists() and (out / "ensemble.csv").exists()
    per_seed = {s: json.loads((out / f"seed{s}" / "summary.json").read_text()) for s in (0, 1)}
    assert per_seed[0]["seed"] == 0 and per_seed[1]["seed"] == 1
    for c in result["claims"]:
        mine = {s: next(x for x in per_seed[s]["claims"] if x["key"] == c["key"] and x["packing"] == c["packing"])
                for s in (0, 1)}
        assert c["verdicts"] == {str(s): mine[s]["verdict"] for s in (0, 1)} or \
            c["verdicts"] == {s: mine[s]["verdict"] for s in (0, 1)}
        assert sum(c["frequencies"].values()) == 2
        if len(set(mine[s]["verdict"] for s in (0, 1))) > 1:
            assert c["verdict"] == UNDETERMINED  # one of two seeds is below 80 % agreement
    stamps = {s: os.path.getmtime(out / f"seed{s}" / "summary.json") for s in (0, 1)}
    assert main(args + ["--resume"]) == 0
    assert {s: os.path.getmtime(out / f"seed{s}" / "summary.json") for s in (0, 1)} == stamps
    # the ensemble options need --seeds
    assert main(["reproduce", "--quick", "--workers", "2", "--quiet", "--out", str(tmp_path / "x")]) != 0
    # round-off: the load step x (1 + 1e-13) leaves every ensemble verdict as it was
    from granmech.ensembles.seeds import reproduce_seeds

    again = reproduce_seeds(str(tmp_path / "perturbed"), [0, 1], quick=True, particles=24, workers=2,
                            load_step_scale=1 + 1e-13)
    assert {(c["key"], c["packing"]): c["verdict"] for c in again["claims"]} == \
        {(c["key"], c["packing"]): c["verdict"] for c in result["claims"]}


def test_read_at_recovers_a_line_and_its_interval():
    from granmech.ensembles.seeds import read_at

    z = [4.5, 5.0, 5.5, 6.0]
    value, half = read_at(z, [2 * x + 1 for x in z], 5.16)
    assert value == pytest.approx(2 * 5.16 + 1) and half == pytest.approx(0.0, abs=1e-12)  # an exact line
    value, half = read_at(z, [1.0, 3.0, 2.0, 4.0], 5.16)
    assert half > 0 and min(z) < 5.16 < max(z)


@pytest.mark.slow
def test_paper_z_study_spans_the_coordination_number_by_its_protocols(tmp_path):
    """Packing C compacted with more friction has fewer contacts, bonded packing A formed
    at a higher bonding pressure more (the protocols that span Z); each claim is read at
    the paper's Z by the fitted line, and its verdict is the side of the threshold that
    the line's interval lies on."""
    from granmech.study.claims.statements import FAILS, HOLDS, UNDETERMINED
    from granmech.ensembles.seeds import paper_z, paper_z_html

    r = paper_z(str(tmp_path / "z"), [0], quick=True, particles=40, workers=2, packings=("C", "A"),
                values={"C": (0.0, 5.0, 15.0), "A": (1.0, 3.0, 5.0)})
    for letter, more_with_value in (("C", False), ("A", True)):
        res = r["packings"][letter]
        z = {p["value"]: p["z"] for p in res["points"]}
        assert len(z) >= 2, (letter, res["failed"])
        values = sorted(z)
        rising = [z[b] > z[a] for a, b in zip(values, values[1:])]
        assert all(rising) if more_with_value else not any(rising), (letter, z)
        assert res["paper_z"] == {"C": 5.16, "A": 5.12}[letter]
        for c in res["claims"]:
            lo, hi = c["value"] - c["half_width"], c["value"] + c["half_width"]
            above = c["holds_above"]
            expected = (HOLDS if above else FAILS) if lo > c["threshold"] else (
                (FAILS if above else HOLDS) if hi < c["threshold"] else UNDETERMINED)
            assert c["verdict"] == expected
    text = paper_z_html(r)
    assert "At the paper's Z" in text and "Packing A: bonding pressure" in text


def test_sizes_of_an_ensemble_side_by_side(tmp_path, monkeypatch):
    """``--sizes paper,1000 --seeds ...``: one ensemble per size, each statement's ensemble
    verdict per size in one report, marked where the sizes disagree (the ensembles
    themselves stubbed: their assembly is tested above)."""
    import granmech.ensembles.seeds as ens

    calls = []

    def fake(out, seeds, particles=None, **kwargs):
        calls.append((os.path.basename(out), particles, tuple(seeds)))
        verdict = HOLDS if particles is None else UNDETERMINED
        claim = {"key": "zeta_std_increases", "packing": "A-frictional", "quote": "q", "where": "w",
                 "verdict": verdict, "reason": "r", "figure_mean": 1.0, "figure_lo": 0.5, "figure_hi": 1.5,
                 "threshold": 0.0, "frequencies": {verdict: len(seeds)}}
        same = dict(claim, key="bonded_rho_exceeds_one", verdict=HOLDS)
        return {"claims": [claim, same], "seconds": 1.0}

    monkeypatch.setattr(ens, "reproduce_seeds", fake)
    comparison = ens.reproduce_seeds_sizes(str(tmp_path), [None, 1000], [0, 1])
    assert calls == [("paper", None, (0, 1)), ("n1000", 1000, (0, 1))]
    changed = {c["key"]: c["changed"] for c in comparison["claims"]}
    assert changed == {"zeta_std_increases": True, "bonded_rho_exceeds_one": False}
    report = (tmp_path / "report.html").read_text()
    assert "≠" in report and "n1000" in report


def test_a_tie_is_reported_the_same_in_every_process():
    """A tie of verdicts over the seeds names both, in a fixed order (not the order of a
    set of strings, which Python's hash randomisation changes from run to run)."""
    verdict, reason = ensemble_verdict([UNDETERMINED, PARTLY] * 4, [float("nan")] * 8, float("nan"), True)
    assert verdict == UNDETERMINED and reason == "4 of 8 seeds agree (partly, undetermined: a tie): below 80%"


def test_report_figures_are_legible(tmp_path, monkeypatch):
    """The ensemble report's figures (31 statements over 8 seeds; the Z study of three
    packings): every text at least plotting.MIN_TEXT_PX once the report shows them."""
    import numpy as np

    import granmech.ensembles.seeds as ens
    from granmech.study import plotting

    shown = {}
    save = ens._save_png

    def spy(fig, out, name):
        shown[name] = plotting.shown_text_px(fig, dpi=ens.FIGURE_DPI)
        return save(fig, out, name)

    monkeypatch.setattr(ens, "_save_png", spy)
    seeds = list(range(8))
    claims = [{"key": f"a_statement_of_the_paper_{k}", "packing": "A-, B-, C-bonded", "verdict": HOLDS,
               "threshold": 0.5, "figures": {s: 0.4 + 0.01 * s for s in seeds},
               "verdicts": {s: (HOLDS, FAILS)[s % 2] for s in seeds}, "figure_lo": 0.4, "figure_hi": 0.5}
              for k in range(31)]
    ens._figure(str(tmp_path), {"claims": claims})
    packings = {letter: {"claims": [{"key": f"claim_{j}", "figures": [0.1, 0.2, 0.3], "threshold": 0.2, "value": 0.25,
                                     "half_width": 0.05, "verdict": HOLDS} for j in range(2)],
                         "points": [{"z": z} for z in (4.0, 4.5, 5.0)], "paper_z": 5.12, "z_case": f"{letter}-bonded"}
                for letter in "ABC"}
    ens._z_figure(str(tmp_path), {"packings": packings})
    assert sorted(shown) == ["ensemble", "paper_z"]
    assert {name: round(px, 1) for name, px in shown.items() if not px >= plotting.MIN_TEXT_PX} == {}
    assert np.all(np.isfinite(list(shown.values())))
