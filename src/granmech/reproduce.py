"""The paper's study from one command: ``granmech reproduce [--quick] --out DIR``.

Packings A and B (disks) and C (spheres) of Table 1, each with bonded and with
frictional (Hertz-Mindlin) contacts (Table 2), are generated at their confining stress
and loaded in biaxial (2D) or triaxial (3D) compression by both methods: bonded to a
stress ratio of 4 (3 in 3D), frictional until the packing fails.  Then every analysis
of the paper is run, every figure drawn, and one self-contained ``report.html`` puts
them in the paper's order beside the paper's own numbers and claims, each claim with
our measured figure and a plain verdict.

Output folder::

    DIR/report.html            the report (figures embedded)
    DIR/table1_packings.csv    Table 1: paper and granmech
    DIR/table3_moduli.csv      Table 3 (packing C) and the initial moduli of every case
    DIR/claims.csv             each claim, the measured figure, the verdict
    DIR/summary.json           everything above as data
    DIR/packings/<case>.npz    the generated packings
    DIR/runs/<case>/           the runs (see :mod:`granmech.runs`), with stress_strain.csv
                               and stages.json per method (:mod:`granmech.run_analysis`)
    DIR/figures/<case>/        every figure as PNG and SVG with the CSV behind it

``--quick`` takes coarser load increments (the same packings); ``particles`` (a
testing aid) replaces the number of particles of every preset (at least 40 spheres,
so that the periodic cell is wider than two diameters).
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
import os
import time
from dataclasses import dataclass, replace

import numpy as np

from .errors import require

#: the paper's Table 3 (packing C, frictional contacts), Pa
PAPER_TABLE3 = {"E_xx": (5.49e8, 5.14e8), "E_yy": (5.39e8, 5.63e8), "E_zz": (5.21e8, 5.44e8),
                "G_xy": (2.68e8, 2.59e8)}


@dataclass(frozen=True)
class Case:
    """One packing with one contact law."""

    preset: str  # "A", "B", "C"
    law: str  # "bonded" | "hertz-mindlin"

    @property
    def name(self) -> str:
        return f"{self.preset}-{'bonded' if self.law == 'bonded' else 'frictional'}"


#: The frictional case of a packing runs first: its stages (stress ratios read off its
#: simulation curve) are those of the bonded case too (Fig. 10 compares them)
CASES = tuple(Case(p, law) for p in ("A", "B", "C") for law in ("hertz-mindlin", "bonded"))


def _loading(case: Case, pressure: float, quick: bool) -> dict:
    """The loading section of a case's run configuration."""
    if case.law == "bonded":
        top = 4.0 if case.preset != "C" else 3.0
        steps = 12 if quick else 30
        return {"confinement": pressure, "control": "stress", "increment": (top - 1.0) * pressure / steps,
                "max_stress_ratio": top, "max_axial_strain": 1.0, "max_increments": 4 * steps}
    # frictional: stress control until the packing flows (failure) or, where it keeps
    # hardening slowly through rearrangements (3D), to an axial strain of 1 % (0.3 %
    # quick); the increment is about the paper's resolution of Fig. 2
    frac = 0.1 if quick else 0.05
    return {"confinement": pressure, "control": "stress", "increment": frac * pressure,
            "max_stress_ratio": 10.0, "max_axial_strain": 0.003 if quick else 0.01, "max_increments": 1500}


# ---------------------------------------------------------------- packings
def _generate(case: Case, seed: int, particles: int | None, progress=None):
    from .contacts import detect_contacts
    from .generation import generate_packing, make_radii
    from .laws import make_law
    from .packing import Packing
    from .presets import get_preset
    from .report_info import packing_info

    pre = get_preset(case.preset)
    if particles is not None:
        # a periodic cell must be wider than two particle diameters: 40 spheres at least
        pre = replace(pre, n_particles=max(int(particles), 40 if pre.dim == 3 else 8))
    law = make_law(case.law, **pre.law_parameters(case.law))
    radii = make_radii(pre.n_particles, pre.dim, pre.diameter, pre.size_ratio, pre.small_fraction)
    res = generate_packing(pre.n_particles, pre.dim, radii, law, pre.pressure, seed=seed,
                           initial_fraction=pre.initial_fraction)
    pk = res.packing
    pk = Packing.create(pk.positions, pk.radii, pk.cell, pk.periodic, pk.origin, wrap=True)
    contacts = detect_contacts(pk)
    state = law.initial_state(contacts, pk.radii)
    return pre, law, pk, contacts, state, packing_info(pk, contacts, state)


def _moduli(pk, contacts, state, law) -> dict:
    from .mechanics.simulation import simulation_moduli
    from .mechanics.uniform_strain import uniform_strain_moduli

    us = uniform_strain_moduli(pk, contacts, state, law).moduli
    sim = simulation_moduli(pk, contacts, state, law).moduli
    return {"uniform-strain": us, "simulation": sim}


# ---------------------------------------------------------------- reading runs
def _curve(run_dir: str, method: str):
    """The stress-strain table of one method of a run (columns as arrays)."""
    from .run_analysis import read_stress_strain

    return read_stress_strain(os.path.join(run_dir, method))


def _stages(run_dir: str, method: str) -> dict:
    with open(os.path.join(run_dir, method, "stages.json"), encoding="utf-8") as fh:
        return json.load(fh)


def strain_difference(ratio_a, strain_a, ratio_b, strain_b, low: float = 1.05):
    """Relative difference of the axial strains of two curves at common stress ratios.

    Both curves are interpolated at the stress ratios of curve b's increments between
    ``low`` and the largest ratio both reach (curves must rise monotonically there).

    Returns
    -------
    levels, difference : ndarray
        The stress ratios and ``(strain_a - strain_b) / strain_b`` at them.
    """
    ra, ea, rb, eb = (np.asarray(x, dtype=float) for x in (ratio_a, strain_a, ratio_b, strain_b))
    top = min(np.maximum.accumulate(ra).max(), np.maximum.accumulate(rb).max())
    # the monotone (pre-peak) branches
    ka = int(np.argmax(ra)) + 1
    kb = int(np.argmax(rb)) + 1
    ra, ea, rb, eb = ra[:ka], ea[:ka], rb[:kb], eb[:kb]
    levels = rb[(rb >= low) & (rb <= top)]
    if levels.size == 0:
        return levels, levels
    ia = np.interp(levels, np.maximum.accumulate(ra), ea)
    ib = np.interp(levels, np.maximum.accumulate(rb), eb)
    with np.errstate(divide="ignore", invalid="ignore"):
        diff = (ia - ib) / ib
    ok = np.isfinite(diff)
    return levels[ok], diff[ok]


# ---------------------------------------------------------------- claims
def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("holds" if ok else "does not hold")


def _claim(claim: str, measured: str, ok: bool | None, note: str = "") -> dict:
    return {"claim": claim, "measured": measured, "verdict": _verdict(ok), "note": note}


def evaluate_claims(runs: dict, moduli: dict) -> list[dict]:
    """The paper's claims, each with what we measured and a verdict.

    ``runs`` maps case names to run folders; ``moduli`` case names to
    ``{"uniform-strain": {...}, "simulation": {...}}``.
    """
    claims = []
    # 1. bonded: the methods within 10 % at all levels of deviatoric stress
    worst, where = 0.0, []
    for name, run_dir in runs.items():
        if not name.endswith("bonded"):
            continue
        us, sim = _curve(run_dir, "uniform-strain"), _curve(run_dir, "simulation")
        _, diff = strain_difference(us["stress_ratio"], us["axial_strain"], sim["stress_ratio"], sim["axial_strain"])
        if diff.size:
            w = float(np.abs(diff).max())
            where.append(f"{name[0]} {100 * w:.1f}%")
            worst = max(worst, w)
    claims.append(_claim("Bonded contacts: the two methods differ by less than 10% at all levels of deviatoric "
                         "stress (axial strain at equal stress ratio)",
                         f"largest difference {100 * worst:.1f}% ({', '.join(where)})" if where else "no bonded run",
                         worst <= 0.10 if where else None,
                         "the difference is the non-affine relaxation that uniform strain leaves out; ours rises "
                         "as the coordination number per dimension Z/2d falls (Table 1); for the spheres an "
                         "independent code agrees with us: YADE's relaxed moduli of its own Hertz-Mindlin packing "
                         "(Z = 5.94) are 20-33% below the uniform-strain ones"))
    # 2. Table 3: initial moduli of C within 10 %
    c = moduli.get("C-frictional")
    if c is not None:
        diffs = {k: (c["uniform-strain"][k] - c["simulation"][k]) / c["simulation"][k] for k in PAPER_TABLE3}
        w = max(abs(v) for v in diffs.values())
        claims.append(_claim("Frictional packing C: the initial moduli of the two methods are within 10% "
                             "(Table 3)", "; ".join(f"{k} {100 * v:+.1f}%" for k, v in diffs.items()), w <= 0.10,
                             "paper: -6.4% to +7.3% (US - sim)/sim. With the same tangent stiffness the "
                             "simulation (a Schur complement) can never be stiffer than uniform strain, so the "
                             "paper's negative differences cannot come from one state; and YADE, an independent "
                             "code, gives relaxed moduli 20-33% below the uniform-strain ones of its own "
                             "100-sphere packing (tests/test_simulation.py), as we find here"))
    # 3. frictional: close at low stress, deviating rapidly at higher stress
    for name, run_dir in runs.items():
        if not name.endswith("frictional"):
            continue
        us, sim = _curve(run_dir, "uniform-strain"), _curve(run_dir, "simulation")
        levels, diff = strain_difference(us["stress_ratio"], us["axial_strain"], sim["stress_ratio"],
                                         sim["axial_strain"])
        if levels.size < 2:
            claims.append(_claim(f"Frictional {name[0]}: methods close at low stress, deviating at high stress",
                                 "too few common stress levels", None))
            continue
        low = float(np.abs(diff[levels <= min(1.3, levels.max())]).max())
        high = float(np.abs(diff[-1]))
        claims.append(_claim(f"Frictional {name[0]}: the methods match closely at low stress and deviate rapidly "
                             "at higher stress levels",
                             f"difference {100 * low:.1f}% up to stress ratio 1.3, {100 * high:.1f}% at "
                             f"{levels[-1]:.2f} (the highest ratio both reach)", high > max(2 * low, 0.10)))
    # 4. A frictional: at a stress ratio of about 1.5, sliding within 5 %, no contact lost
    run_a = runs.get("A-frictional")
    if run_a is not None:
        sim = _curve(run_a, "simulation")
        k = int(np.argmax(sim["stress_ratio"]))
        r, s, lost = sim["stress_ratio"][:k + 1], sim["sliding_fraction"][:k + 1], sim["lost_fraction"][:k + 1]
        if r.max() >= 1.5:
            s15 = float(np.interp(1.5, np.maximum.accumulate(r), s))
            l15 = float(np.interp(1.5, np.maximum.accumulate(r), lost))
            claims.append(_claim("Frictional A at a stress ratio of about 1.5: sliding contacts within 5% of the "
                                 "total, no contact lost (Fig. 3a)",
                                 f"sliding {100 * s15:.1f}%, lost {100 * l15:.2f}%", s15 <= 0.05 and l15 <= 0.005))
            claims.append(_claim("Frictional A: the percentages of sliding and of lost contacts increase with the "
                                 "stress ratio (Fig. 3a)",
                                 f"at the peak ratio {r[-1]:.2f}: sliding {100 * s[-1]:.1f}%, lost "
                                 f"{100 * lost[-1]:.1f}%", s[-1] > s15 and lost[-1] > l15))
        st = _stages(run_a, "simulation")
        claims.extend(_stage_claims(st, _stages(runs["A-bonded"], "simulation") if "A-bonded" in runs else None))
    return claims


def _std(stage: dict, key: str) -> float:
    item = stage.get(key) or {}
    return float(item.get("std", math.nan))


def _stage_claims(st: dict, bonded: dict | None) -> list[dict]:
    """Claims on the four stages of frictional packing A (Figs. 3b-10).  A claim on a
    stage that a curve did not reach (stages.json leaves it out) is not tested."""
    out = []

    def missing(stages: dict | None, *needed: str) -> str | None:
        gone = [k for k in needed if stages is None or k not in stages]
        return f"stage {', '.join(gone)} not reached by the run" if gone else None

    text = "Contacts along the minor principal stress direction disappear with loading (Fig. 3b)"
    if (why := missing(st, "1", "4")) is not None:
        out.append(_claim(text, why, None))
    else:
        f1, f4 = np.array(st["1"]["fabric"]), np.array(st["4"]["fabric"])
        a1, a4 = f1[-1, -1] / f1[0, 0], f4[-1, -1] / f4[0, 0]
        out.append(_claim(text, f"fabric F_axial/F_lateral {a1:.3f} at stage 1, {a4:.3f} at stage 4", a4 > a1))
    text = ("The standard deviation of zeta increases as the loading progresses: uniform strain is a poor "
            "representation at high stress ratios (Fig. 5)")
    z = [_std(st[k], "zeta") if k in st else math.nan for k in ("2", "3", "4")]
    if (why := missing(st, "2", "3", "4")) is not None:
        out.append(_claim(text, why, None))
    else:
        out.append(_claim(text, "std of zeta at stages 2, 3, 4: " + ", ".join(f"{v:.1f}" for v in z),
                          bool(z[2] > z[0]) if np.all(np.isfinite(z)) else None))
    if bonded is not None:
        text = ("Bonded contacts: the displacement field is fairly linear at all stress levels (smaller zeta "
                "scatter than frictional)")
        zb = _std(bonded["4"], "zeta") if "4" in bonded else math.nan
        if (why := missing(bonded, "4") or missing(st, "4")) is not None:
            out.append(_claim(text, why, None))
        else:
            out.append(_claim(text, f"std of zeta at stage 4: bonded {zb:.1f}, frictional {z[2]:.1f}",
                              bool(zb < z[2]) if np.isfinite(zb) and np.isfinite(z[2]) else None))
    r1, r4 = st.get("1", {}).get("rotation_increment", {}), st.get("4", {}).get("rotation_increment", {})
    if r1.get("n") and r4.get("n"):
        small_mean = abs(r4["mean"]) <= 0.2 * r4["std"]
        out.append(_claim("The mean particle rotation is almost zero, its standard deviation grows with the stress "
                          "level (Fig. 6)",
                          f"stage 4: mean {r4['mean']:.2e} rad, std {r4['std']:.2e} rad; stage 1 std "
                          f"{r1['std']:.2e} rad", small_mean and r4["std"] > r1["std"]))
    text = "The stress field becomes increasingly heterogeneous with loading (spread of Lambda, Fig. 7)"
    if (why := missing(st, "1", "4")) is not None:
        out.append(_claim(text, why, None))
    else:
        lam1 = max(_std(st["1"]["lambda"], k) for k in st["1"]["lambda"])
        lam4 = max(_std(st["4"]["lambda"], k) for k in st["4"]["lambda"])
        out.append(_claim(text, f"largest std of Lambda_ij: {lam1:.3f} at stage 1, {lam4:.3f} at stage 4",
                          lam4 > lam1))
    return out


# ---------------------------------------------------------------- tables
def _write_csv(path: str, header: list[str], rows: list[list]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)


TABLE1_KEYS = ("n_particles", "n_contacts", "coordination_number", "area_or_volume", "void_ratio")


def _table1_rows(infos: dict) -> list[list]:
    from .presets import get_preset

    rows = []
    for preset in ("A", "B", "C"):
        paper = get_preset(preset).table1
        rows.append([preset, "paper"] + [paper[k] for k in TABLE1_KEYS] + [""])
        for name, info in infos.items():
            if name.startswith(preset + "-"):
                rows.append([preset, "granmech " + name.split("-", 1)[1]] + [info[k] for k in TABLE1_KEYS]
                            + [info["rattlers"]])
    return rows


def _table3_rows(moduli: dict) -> list[list]:
    rows = []
    for name, m in moduli.items():
        for k in ("E_xx", "E_yy", "E_zz", "G_xy"):
            if k not in m["uniform-strain"]:
                continue
            us, sim = m["uniform-strain"][k], m["simulation"][k]
            paper = PAPER_TABLE3.get(k) if name == "C-frictional" else None
            rows.append([name, k, paper[0] if paper else "", paper[1] if paper else "", us, sim, (us - sim) / sim])
    return rows


# ---------------------------------------------------------------- report
_FIGURE_ORDER = [
    ("fig2_stress_strain", "Fig. 2: stress ratio and volumetric strain against axial strain", None),
    ("fig3a_contacts", "Fig. 3a: contacts sliding and lost against stress ratio", "A-frictional"),
    ("fig3b_normals", "Fig. 3b: contact-normal distributions at stages 1 and 4", "A-frictional"),
    ("fig4_displacements", "Fig. 4: incremental displacement field and its linear least-squares fit",
     "A-frictional"),
    ("fig5_zeta", "Fig. 5: frequency distribution of zeta (Eqs. 18-19)", "A-frictional"),
    ("fig6_rotations", "Fig. 6: frequency distribution of particle rotations", "A-frictional"),
    ("fig7_lambda", "Fig. 7: frequency distribution of Lambda_ij (Eq. 22)", "A-frictional"),
    ("fig9_rho", "Fig. 9: contact force ratio rho at the four stages, frictional A", "A-frictional"),
    ("fig9_rho", "Fig. 10: contact force ratio rho, bonded A", "A-bonded"),
]


def _embed(png: str) -> str:
    with open(png, "rb") as fh:
        data = base64.b64encode(fh.read()).decode("ascii")
    return f'<img alt="{html.escape(os.path.basename(png))}" src="data:image/png;base64,{data}">'


def _html_table(header, rows, fmt=None) -> str:
    def cell(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return html.escape(str(v))
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def write_report(out: str, summary: dict, figures: dict) -> str:
    """``report.html`` in ``out``: tables, claims with verdicts, figures (embedded)."""
    parts = [f"<h1>granmech: Chang &amp; Misra's study reproduced</h1>"
             f"<p>{html.escape(summary['mode'])} run, {summary['seconds']:.0f} s, granmech "
             f"{html.escape(summary['version'])}, {html.escape(summary['date'])}. Stress and strain compression "
             "positive; 2D quantities per unit thickness; SI units.</p>"]
    parts.append("<h2>Table 1: packings</h2>" + _html_table(
        ["packing", "source", "particles", "contacts (sum of C_n)", "Z", "area (m²) / volume (m³)", "void ratio",
         "rattlers"], summary["table1"]))
    parts.append("<p>Table 1's counts are not all consistent: sum C_n = N Z holds for A only; C has 95 spheres "
                 "(490/5.16), not 25. See docs/conventions.md.</p>")
    parts.append("<h2>Table 3: initial moduli (Pa)</h2>" + _html_table(
        ["case", "modulus", "paper US", "paper sim", "granmech US", "granmech sim", "(US - sim)/sim"],
        summary["table3"]))
    parts.append("<h2>The paper's claims</h2>" + _html_table(
        ["claim", "measured", "verdict", "note"],
        [[c["claim"], c["measured"], c["verdict"], c["note"]] for c in summary["claims"]]))
    parts.append("<h2>Runs</h2>" + _html_table(["case", "method", "status", "increments", "peak stress ratio",
                                                "final axial strain (%)", "case time (s)"], summary["runs"]))
    parts.append("<h2>Figures</h2>")
    for base, title, case in _FIGURE_ORDER:
        cases = [case] if case else list(figures)
        for name in cases:
            png = figures.get(name, {}).get(base)
            if png:
                parts.append(f"<h3>{html.escape(title)} ({html.escape(name)})</h3>{_embed(png)}")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse;margin:1em 0}"
             "td,th{border:1px solid #bbb;padding:3px 6px;font-size:90%}img{max-width:100%}")
    doc = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>granmech reproduction</title>"
           f"<style>{style}</style></head><body>{''.join(parts)}</body></html>")
    path = os.path.join(out, "report.html")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(doc)
    return path


# ---------------------------------------------------------------- driver
def reproduce(out: str, quick: bool = False, particles: int | None = None, seed: int = 0,
              cases=CASES, progress=None) -> dict:
    """Run the whole study into ``out``; returns the summary (also ``summary.json``)."""
    from . import __version__
    from .figures import plot_run
    from .io import write_packing
    from .run_analysis import analyze_run
    from .runs import config_from_dict, run

    require(particles is None or particles >= 8, "--particles must be at least 8")
    say = progress or (lambda message, fraction=None: None)
    t0 = time.time()
    for sub in ("packings", "runs", "figures"):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    infos, moduli, runs, figures, run_rows = {}, {}, {}, {}, []
    for k, case in enumerate(cases):
        frac = k / len(cases)
        t_case = time.time()
        say(f"[{k + 1}/{len(cases)}] {case.name}: generating the packing", frac)
        pre, law, pk, contacts, state, info = _generate(case, seed, particles)
        infos[case.name] = info
        pfile = os.path.join(out, "packings", f"{case.name}.npz")
        write_packing(pfile, pk, contacts, state, {"law": {"name": law.name, **pre.law_parameters(case.law)}})
        moduli[case.name] = _moduli(pk, contacts, state, law)
        run_dir = os.path.join(out, "runs", case.name)
        config = config_from_dict({
            "packing": {"file": os.path.abspath(pfile)},
            "law": {"name": case.law, **pre.law_parameters(case.law)},
            "loading": _loading(case, pre.pressure, quick),
            "solver": {"methods": ["simulation", "uniform-strain"]},
            "output": {"folder": os.path.abspath(run_dir)},
        })

        def run_progress(message, fraction=None, _name=case.name):
            say(f"[{k + 1}/{len(cases)}] {_name}: {message}", frac + (fraction or 0.0) / len(cases))

        statuses = run(config, progress=run_progress, overwrite=True)
        friction_case = os.path.join(out, "runs", f"{case.preset}-frictional", "stages.json")
        if case.law == "bonded" and os.path.exists(friction_case):
            with open(friction_case, encoding="utf-8") as fh:
                analyze_run(run_dir, ratios=json.load(fh)["stress_ratios"])
        else:
            analyze_run(run_dir)
        runs[case.name] = run_dir
        for method in ("simulation", "uniform-strain"):
            curve = _curve(run_dir, method)
            run_rows.append([case.name, method, statuses[method], len(curve["stress_ratio"]),
                             float(curve["stress_ratio"].max()), float(100 * curve["axial_strain"][-1])])
        run_rows[-1].append(time.time() - t_case)
        run_rows[-2].append(time.time() - t_case)
        written = plot_run(run_dir, os.path.join(out, "figures", case.name))
        figures[case.name] = {os.path.splitext(os.path.basename(f))[0]: f for f in written if f.endswith(".png")}
    say("claims, tables and report", 1.0)
    claims = evaluate_claims(runs, moduli)
    table1 = _table1_rows(infos)
    table3 = _table3_rows(moduli)
    _write_csv(os.path.join(out, "table1_packings.csv"),
               ["packing", "source", *TABLE1_KEYS, "rattlers"], table1)
    _write_csv(os.path.join(out, "table3_moduli.csv"),
               ["case", "modulus", "paper_uniform_strain_Pa", "paper_simulation_Pa", "uniform_strain_Pa",
                "simulation_Pa", "relative_difference"], table3)
    _write_csv(os.path.join(out, "claims.csv"), ["claim", "measured", "verdict", "note"],
               [[c["claim"], c["measured"], c["verdict"], c["note"]] for c in claims])
    summary = {"mode": "quick" if quick else "full", "seconds": time.time() - t0, "version": __version__,
               "date": time.strftime("%Y-%m-%d %H:%M:%S"), "particles": particles, "seed": seed,
               "table1": table1, "table3": table3, "claims": claims, "runs": run_rows, "moduli": moduli,
               "packings": infos}
    with open(os.path.join(out, "summary.json"), "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1, default=float)
    summary["report"] = write_report(out, summary, figures)
    return summary


__all__ = ["CASES", "Case", "reproduce", "evaluate_claims", "strain_difference", "write_report", "PAPER_TABLE3"]
