"""Every number the README quotes comes from a command whose output a test compares
with the README's text, at the README's printed precision (issue 24, item 8).

Numbers of long runs (the study at the presets' sizes, the ensemble, the sweep) are not
quoted there: their reports print them.  Timings are not quoted as fixed numbers.
The YADE triaxial run (about a minute of CPU on the relaxation engine) is marked
``slow``: ``python -m pytest -m "not slow"`` leaves it out.  docs/conventions.md's
tables of the presets: :func:`assert_preset_rows`, called where tests/test_generation.py
generates a preset anyway, and a slow test for the other rows.
"""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import DATA_DIR

ROOT = Path(__file__).resolve().parents[1]


def _readme() -> str:
    """README.md with its line breaks and runs of spaces read as one space."""
    return re.sub(r"\s+", " ", (ROOT / "README.md").read_text(encoding="utf-8"))


def assert_quoted(*texts: str) -> None:
    readme = _readme()
    missing = [t for t in texts if t not in readme]
    assert not missing, f"the README does not say {missing} (the command gives these)"


def _summarize_run():
    path = ROOT / "examples" / "summarize_run.py"
    spec = importlib.util.spec_from_file_location("summarize_run", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _example_into(tmp_path: Path, name: str, methods: str | None = None) -> Path:
    """``examples/<name>`` with its folders absolute, its output in ``tmp_path / "run"``
    (no VTK) and, if given, other ``methods`` (a TOML list)."""
    text = (ROOT / "examples" / name).read_text(encoding="utf-8")
    if methods is not None:
        text = re.sub(r"^methods = .*$", f"methods = {methods}", text, flags=re.M)
    text = text.replace('"../', f'"{ROOT}/')
    text = re.sub(r'^folder = ".*"$', f'folder = "{tmp_path / "run"}"', text, flags=re.M)
    text = re.sub(r"^vtk = true$", "vtk = false", text, flags=re.M)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _run(config_path: Path, engine: str | None = None) -> None:
    """What ``granmech run CONFIG [--engine ENGINE]`` does (``cli._cmd_run``)."""
    import dataclasses

    from granmech.runs.config import load_config

    from granmech.runs.runner import run

    config = load_config(str(config_path))
    if engine is not None:
        config = dataclasses.replace(config, engine=engine)
    statuses = run(config)
    assert all(status.startswith("reached") for status in statuses.values()), statuses


def test_the_number_of_statements_is_the_registry_s():
    from granmech.study import claims

    assert_quoted(f"{len(claims.ALL_CLAIMS) + len(claims.PAPER_CHECKS)} statements of the paper")


def test_the_yade_moduli_table_is_granmech_moduli_of_the_yade_packing():
    """The validation table: YADE's probes (data/yade), ``granmech moduli --method both``."""
    import csv

    from granmech.io import read_packing
    from granmech.laws import HertzMindlin
    from granmech.hypotheses.simulation import simulation_moduli
    from granmech.hypotheses.uniform_strain import uniform_strain_moduli
    from test_simulation import _setup

    pf = read_packing(str(DATA_DIR / "yade_N100_13digits.spheres"))
    law = HertzMindlin(29e9, 0.2, 15.0)
    pk, cs, st = _setup(pf.packing, law)
    sim, us = simulation_moduli(pk, cs, st, law).moduli, uniform_strain_moduli(pk, cs, st, law).moduli
    with open(DATA_DIR / "yade_N100_probes.csv", newline="") as fh:
        probes = {r["probe"]: float(r["modulus_Pa"]) for r in csv.DictReader(fh)}

    def e(x: float) -> str:  # 4.264e8
        mantissa, exponent = f"{x:.3e}".split("e")
        return f"{mantissa}e{int(exponent)}"

    rows = []
    for key, ref in probes.items():
        change = f"{100 * (sim[key] / ref - 1):+.1f}".replace("-", "\u2212")
        rows.append(f"| {key} | {e(ref)} | {e(sim[key])} ({change} %) | {e(us[key])} |")
    assert_quoted(*rows)


def test_the_yade_packing_s_shear_stress_is_the_quoted_one(data_dir):
    """"the shear stresses of YADE's state (2.8 kPa)": its largest shear component."""
    from granmech.contacts import detect_contacts
    from granmech.io import read_packing
    from granmech.laws import HertzMindlin
    from granmech.mechanics.system import start_state

    pf = read_packing(str(data_dir / "yade_N100_13digits.spheres"))
    cs = detect_contacts(pf.packing)
    ss = start_state(pf.packing, cs, HertzMindlin(29e9, 0.2, 15.0).initial_state(cs, pf.packing.radii))
    shear = float(np.abs(ss.stress - np.diag(np.diag(ss.stress))).max())
    assert_quoted(f"shear stresses of YADE's state ({shear / 1e3:.1f} kPa)")


def test_the_bonded_biaxial_example_gives_the_quoted_difference(tmp_path):
    """``granmech run examples/biaxial_A_bonded.toml`` (about 4 s), then
    ``python examples/summarize_run.py``: the uniform strain model's axial strain below
    the simulation's, smallest to largest over the stress levels."""
    _run(_example_into(tmp_path, "biaxial_A_bonded.toml"))
    out = _summarize_run().summarize(str(tmp_path / "run"))
    for method in ("simulation", "uniform-strain"):
        assert out[method]["stress_ratio_at_end"] == pytest.approx(4.0, rel=1e-6)
    low, high = out["uniform_strain_below_simulation_pct"]
    assert_quoted(f"axial strain is {low:.1f}\u2013{high:.1f} % below the simulation's")


def _pct(x: float, digits: int = 2) -> str:
    return f"{100 * x:.{digits}f} %".replace("-", "\u2212")


@pytest.mark.slow
def test_the_yade_triaxial_example_gives_every_quoted_figure(tmp_path):
    """``granmech run examples/triaxial_yade.toml --engine relaxation`` (its simulation
    method: about a minute of CPU), then ``python examples/summarize_run.py``: every
    figure of the README's paragraph on the YADE triaxial test, and the path ends on its
    5 % to 1e-6."""
    config = _example_into(tmp_path, "triaxial_yade.toml", methods='["simulation"]')
    _run(config, engine="relaxation")
    sim = _summarize_run().summarize(str(tmp_path / "run"))["simulation"]
    assert abs(sim["axial_strain_at_end"] - 0.05) <= 1e-6 * 0.05
    assert sim["largest_residual"] <= 1e-4  # the unbalanced-force ratio of every state
    peak, past = sim["first_peak"], sim["past_1pct"]
    assert_quoted(
        f"All {sim['increments']} compression increments",
        f"a first peak, \u03c3_zz/\u03c3_xx = {peak['stress_ratio']:.2f} at {_pct(peak['axial_strain'])} axial strain",
        f"\u03c3_zz/\u03c3_xx = {sim['stress_ratio_at_1pct']:.2f} at 1 %",
        f"median {past['median']:.2f}, 98 % of the increments between {past['band_1_99'][0]:.2f} and "
        f"{past['band_1_99'][1]:.2f}, and {sim['stress_ratio_at_end']:.2f} at 5 %",
        f"{100 * sim['sliding_fraction_at_end']:.0f} % of the contacts sliding at 5 %",
        f"volumetric strain {_pct(sim['volumetric_strain_at_1pct'])} at 1 %, "
        f"{_pct(sim['volumetric_strain_at_end'])} at 5 %",
        f"within {sim['largest_drift_of_held_stresses_Pa']:.2g} Pa of their targets",
    )


# ------------------------------------------------------------------ docs/conventions.md
def _conventions() -> str:
    return (ROOT / "docs" / "conventions.md").read_text(encoding="utf-8")


def _e(x: float, digits: int) -> str:  # 4.29e-2
    mantissa, exponent = f"{x:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def assert_preset_rows(label: str, result) -> None:
    """docs/conventions.md, "Packings A, B, C": the row ``label`` of its table of Table 1
    quantities (what ``granmech pack`` prints: :func:`granmech.study.report_info.packing_info`)
    and of its table of order measures (:func:`granmech.order.packing_order` over the
    force-carrying contacts) are those of ``result``, a generation of seed 0, at the
    tables' precision.  Called by the tests of tests/test_generation.py that make these
    packings anyway, and by the slow test below for the others."""
    from granmech.order import packing_order
    from granmech.study.report_info import packing_info

    text = _conventions()
    pk, contacts, state = result.packing, result.contacts, result.state
    info = packing_info(pk, contacts, state)
    unit = "m²" if pk.dim == 2 else "m³"
    row = (f"| {label} | {info['n_particles']} | {info['n_contacts']} | {info['coordination_number']:.2f} "
           f"({info['mechanical_coordination_number']:.2f}) | {_e(info['area_or_volume'], 2)} {unit} | "
           f"{info['void_ratio']:.3f} | {info['rattlers']} |")
    measures = packing_order(pk, contacts.subset(state.normal_force > 0))
    cells = ([f"{measures['psi6']:.3f}", f"{measures['max_normal_bin_fraction']:.3f}", ""] if pk.dim == 2
             else ["", "", f"{measures['q6']:.3f}"]) + [f"{measures['random_bond_scale']:.3f}"]
    order_label = label.replace("Hertz–Mindlin, `--polydispersity 0 --protocol", "`--polydispersity 0 --protocol")
    order_table = text[text.index("**Order of the generated packings**"):]
    found = re.search(r"^\| " + re.escape(order_label) + r" \|(.*)\|$", order_table, flags=re.M)
    assert row in text, f"docs/conventions.md's table of the presets does not say {row}"
    assert found is not None and [c.strip() for c in found.group(1).split("|")] == cells, \
        f"docs/conventions.md's order table does not say {order_label}: {cells}"


@pytest.mark.slow
@pytest.mark.parametrize("label, name, law_name", [
    ("A, bonded (10 % spread)", "A", "bonded"),
    ("B, Hertz–Mindlin", "B", "hertz-mindlin"),
    ("C, bonded", "C", "bonded"),
])
def test_the_presets_the_suite_does_not_generate_are_the_conventions_rows(label, name, law_name):
    """The rows of docs/conventions.md's preset tables that no other test generates:
    ``granmech pack --preset X --law L`` (seed 0), a few seconds each."""
    from granmech.generation.compaction import generate_packing
    from granmech.laws import make_law
    from granmech.generation.presets import get_preset

    pre = get_preset(name)
    law = make_law(law_name, **pre.law_parameters(law_name))
    res = generate_packing(pre.n_particles, pre.dim, pre.radii(0), law, pre.pressure, seed=0,
                           initial_fraction=pre.initial_fraction, protocol=pre.protocol)
    assert_preset_rows(label, res)
