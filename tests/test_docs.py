"""The documentation builds (Sphinx, warnings as errors): the guide pages of docs/ and
the API reference from the numpydoc docstrings (issue 26, item 4)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_the_docs_build_without_a_warning_and_document_the_api(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                           str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    api = (tmp_path / "api.html").read_text(encoding="utf-8")
    # the API functions with their parameters, and a result's properties, from the docstrings
    for name in ("granmech.api.moduli", "granmech.api.generate_packing", "granmech.api.Run.history",
                 "granmech.mechanics.moduli.ModuliResult.E", "granmech.engines.newton.IncrementSolver"):
        assert f'id="{name}"' in api, name
    assert "Eq. 8" in api  # (the paper's equation numbers come along)
    for page in ("conventions", "configuration", "formats", "hypotheses", "sweep", "dem"):
        assert (tmp_path / f"{page}.html").exists(), page
    # the DEM page's figure, drawn from the committed LAMMPS run at build time
    assert "dem-1.png" in (tmp_path / "dem.html").read_text(encoding="utf-8")
    assert (tmp_path / "_images" / "dem-1.png").stat().st_size > 10_000
