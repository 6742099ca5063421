"""The study as an ensemble over seeds (granmech.ensemble): the seed list, the ensemble
rule on hand-made verdicts, and ``reproduce --seeds`` end to end with its resume."""

from __future__ import annotations

import json
import os

import pytest

from granmech.claims import FAILS, HOLDS, PARTLY, UNDETERMINED
from granmech.cli import main
from granmech.ensemble import AGREEMENT, ensemble_verdict, parse_seeds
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


def test_reproduce_seeds_end_to_end_and_resume(tmp_path):
    """Two seeds of the quick study on 24-particle packings: each seed's own study and
    report, the ensemble table over both, and a resume that keeps both seeds untouched."""
    out = tmp_path / "ens"
    args = ["reproduce", "--quick", "--particles", "24", "--seeds", "0-1", "--workers", "1", "--quiet",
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
