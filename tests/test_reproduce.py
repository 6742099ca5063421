"""``granmech reproduce --quick`` end to end on reduced packings (issue: the paper's study).

Runs the six cases (A, B, C x bonded, frictional) by both methods on packings of a few
tens of particles and checks that every figure and table is produced, and that every
number in the tables and the report is finite.
"""

from __future__ import annotations

import csv
import json
import math
import re

import pytest

from granmech.cli import main
from granmech.reproduce import CASES, strain_difference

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
    with open(reproduced / "table3_moduli.csv", newline="") as fh:
        table3 = list(csv.reader(fh))[1:]
    assert {r[0] for r in table3} == {c.name for c in CASES}
    for rows in (table1, table3):
        assert all(math.isfinite(v) for v in _numbers(rows))
    # Table 3 rows of C carry the paper's values beside ours
    c = [r for r in table3 if r[0] == "C-frictional"]
    assert [r[1] for r in c] == ["E_xx", "E_yy", "E_zz", "G_xy"] and all(r[2] and r[3] for r in c)


def test_report_holds_every_claim_and_no_undefined_number(reproduced):
    summary = json.loads((reproduced / "summary.json").read_text())
    report = (reproduced / "report.html").read_text()
    assert len(summary["claims"]) >= 8
    for claim in summary["claims"]:
        assert claim["verdict"] in ("holds", "does not hold", "n/a")
        assert claim["claim"].split(":")[0] in report
    assert report.count("data:image/png;base64,") >= len(CASES) + 7  # Fig. 2 per case, Figs. 3-10 of A
    text = re.sub(r"<img[^>]*>", "", report)
    assert not re.search(r"\b(nan|inf)\b", text, flags=re.IGNORECASE)
    for run in summary["runs"]:
        assert run[3] >= 2 and math.isfinite(run[4]) and run[4] > 1.0


def test_strain_difference_of_known_curves():
    """Two curves whose strains differ by exactly 10 % at every stress ratio."""
    import numpy as np

    ratio = np.linspace(1.0, 3.0, 21)
    strain = 1e-3 * (ratio - 1.0) ** 1.5
    levels, diff = strain_difference(ratio, 1.1 * strain, ratio, strain)
    assert levels.min() >= 1.05 and levels.max() == 3.0
    np.testing.assert_allclose(diff, 0.1, rtol=1e-12)
