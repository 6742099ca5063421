"""The study's tables and its ``report.html``: Table 1 and Table 3 beside the paper's
numbers, the claims with their verdicts, the run limits, all in one self-contained
page (figures embedded as PNG).
"""

from __future__ import annotations

import html
import os


from ..generation.presets import STUDY_MIN_PARTICLES
from .measurements import CLAIM_GROUPS, PAPER_TABLE3, verdict_counts
from .pages import VERDICT_CLASS, cell, embed, html_table, quote_cells, sci, write_html
from .beyond import _hypotheses_html, _kinematic_html


# ---------------------------------------------------------------- tables
def _write_csv(path: str, header: list[str], rows: list[list]) -> None:
    """A table of the study; a missing value (None, NaN) is an empty cell (:mod:`granmech.runtime.csvfiles`)."""
    from ..runtime.csvfiles import write_rows

    write_rows(path, header, rows)


TABLE1_KEYS = ("n_particles", "n_contacts", "coordination_number", "area_or_volume", "void_ratio")


def _diameters(preset: str) -> str:
    from ..generation.presets import get_preset

    pre = get_preset(preset)
    if pre.size_ratio and pre.size_ratio != 1.0:
        # size_ratio is small / large (presets: B's 12.7 mm and 12.7/1.4 = 9.07 mm)
        return f"{pre.diameter:g} and {pre.diameter * pre.size_ratio:.3g}"
    return f"{pre.diameter:g}"


def _table1_rows(infos: dict) -> list[list]:
    """Table 1: per packing the paper's row (claims.PAPER, as printed) and ours per case
    (diameter in m; rattlers counted)."""
    from .claims.statements import PAPER

    rows = []
    for preset in ("A", "B", "C"):
        paper = PAPER["table1"][preset]
        rows.append([preset, "paper", f"{paper['diameter']:g}"] + [paper[k] for k in TABLE1_KEYS] + ["", ""])
        for name, info in infos.items():
            if name.startswith(preset + "-"):
                rows.append([preset, "granmech " + name.split("-", 1)[1], _diameters(preset)]
                            + [info[k] for k in TABLE1_KEYS] + [info["rattlers"], info.get("mean_stress") or ""])
    return rows


def _table3_rows(moduli: dict) -> list[list]:
    """Table 3 (Pa): per case and modulus the paper's values (packing C, frictional),
    ours, and the relative differences (US - sim)/sim of both."""
    from .claims.statements import table3_relative_differences

    paper_rel = table3_relative_differences()
    rows = []
    for name, m in moduli.items():
        for k in ("E_xx", "E_yy", "E_zz", "G_xy"):
            if k not in m["uniform-strain"]:
                continue
            us, sim = m["uniform-strain"][k], m["simulation"][k]
            paper = PAPER_TABLE3.get(k) if name == "C-frictional" else None
            rows.append([name, k, paper[0] if paper else "", paper[1] if paper else "", us, sim, (us - sim) / sim,
                         paper_rel[k] if paper else ""])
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


def _table1_html(summary: dict) -> str:
    from .claims.statements import PAPER

    head = ["packing", "source", "particle diameter (m)", "particles", "contacts N = Σ C_n",
            "coordination number", "area (m²) / volume (m³)", "void ratio", "rattlers", "mean stress (Pa)"]
    rows = []
    for r in summary["table1"]:
        if r[1] == "paper":
            p = PAPER["table1"][r[0]]
            unit = "m²" if p["dim"] == 2 else "m³"
            size = f"{1e3 * p['diameter']:g} mm ({p['n_particles']})"
            cells = [r[0], "paper (as printed)", size, str(p["n_particles"]), f"{p['n_contacts']:,}",
                     f"{p['coordination_number']:g}", sci(p["area_or_volume"], unit), f"{p['void_ratio']:g}", "", ""]
            rows.append("<tr class='paper'>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
        else:
            rows.append("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>")
    return ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>" + "".join(rows)
            + "</table>")


def _order_html(summary: dict) -> str:
    """Order of each generated packing (granmech.order): random or crystalline."""
    from ..order import PSI6_CRYSTALLINE, Q6_CRYSTALLINE, crystalline_flag

    rows, flags = [], []
    for name, info in summary["packings"].items():
        o = info.get("order") or {}
        if not o:
            continue
        if "psi6" in o:
            measures = (f"|ψ<sub>6</sub>| = {o['psi6']:.3f}; largest 5° bin of the normal angle mod 60°: "
                        f"{100 * o['max_normal_bin_fraction']:.1f} % of the contacts")
        else:
            measures = f"Q<sub>6</sub> = {o['q6']:.3f} (FCC 0.575)"
        flag = crystalline_flag(o)
        flags += [name] if flag else []
        rows.append(f"<tr><td>{html.escape(name)}</td><td>{html.escape(str(info.get('protocol', '')))}</td>"
                    f"<td>{measures}</td><td>{o['random_bond_scale']:.3f}</td>"
                    f"<td class='{'v-fails' if flag else 'v-holds'}'>{html.escape(flag or 'random')}</td></tr>")
    if not rows:
        return ""
    warning = (f"<p class='v-fails'><b>Partly crystalline: {html.escape(', '.join(flags))}.</b> Their verdicts describe "
               "an ordered packing, not the random solid of the paper.</p>" if flags else "")
    return ("<p>Order of the packings (force-carrying contacts; a single triangular crystal has |ψ<sub>6</sub>| "
            "= 1 and one bin of 100 %, uniformly spread normals a bin of 8.3 %; 1/√C is the scale of |ψ<sub>6</sub>| "
            f"for C random bonds; flagged partly crystalline at |ψ<sub>6</sub>| ≥ {PSI6_CRYSTALLINE:g} or "
            f"Q<sub>6</sub> ≥ {Q6_CRYSTALLINE:.3g}, half the crystal's). Generation protocols: docs/conventions.md, "
            "Packings.</p>" + warning + "<table><tr><th>case</th>"
            "<th>protocol</th><th>order</th><th>1/√C</th><th>flag</th></tr>" + "".join(rows) + "</table>")


def _table3_html(summary: dict) -> str:
    from .claims.statements import PAPER

    head = ["case", "modulus", "paper: uniform strain (kPa)", "paper: simulation (kPa)", "paper: (US - sim)/sim",
            "granmech: uniform strain (kPa)", "granmech: simulation (kPa)", "granmech: (US - sim)/sim"]
    rows = []
    for r in summary["table3"]:
        name, k, _, _, us, sim, rel, paper_rel = r
        if paper_rel != "":
            p_us, p_sim = PAPER["table3"][k]
            paper = [sci(p_us, "kPa"), sci(p_sim, "kPa"), f"{100 * paper_rel:+.1f}%"]
        else:
            paper = ["", "", ""]
        cells = [html.escape(name), k] + paper + [sci(us / 1e3), sci(sim / 1e3), f"{100 * rel:+.1f}%"]
        rows.append(f"<tr{' class=paper' if paper_rel != '' else ''}>" + "".join(f"<td>{c}</td>" for c in cells)
                    + "</tr>")
    return ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>" + "".join(rows)
            + "</table>")


def _claims_html(claims: list[dict]) -> str:
    counts = verdict_counts(claims)
    parts = ["<p class='counts'>" + " ".join(
        f"<span class='{VERDICT_CLASS[v]}'>{n} {html.escape(v)}</span>" for v, n in counts.items())
        + f" &mdash; {len(claims)} statements in all.</p>",
        ("<p>Each statement is the paper's own words; the rule says how we read it (thresholds in it), "
        "<em>measured</em> the figures the verdict used. A statement the paper makes of several packings is "
        "judged per packing. The paper's own tables (last group) are checked on the printed numbers.</p>")]
    for title, _ in CLAIM_GROUPS:
        rows = [c for c in claims if c["group"] == title]
        if not rows:
            continue
        parts.append(f"<h3>{html.escape(title)}</h3><table class='claims'><tr><th class='verdict'>verdict</th>"
                     "<th class='quote'>the paper says</th><th class='packing'>packing</th>"
                     "<th class='measured'>measured</th><th class='rule'>rule</th></tr>")
        for c in rows:
            note = f"<div class='note'>{html.escape(c['note'])}</div>" if c["note"] else ""
            parts.append(
                f"<tr><td class='verdict {VERDICT_CLASS[c['verdict']]}'>{html.escape(c['verdict'])}</td>"
                f"{quote_cells(c)}"
                f"<td class='measured'>{html.escape(c['measured']) or '&mdash;'}{note}</td>"
                f"<td class='rule'>{html.escape(c['rule'])}</td></tr>")
        parts.append("</table>")
    return "".join(parts)


def _stop_phrase(case: str, method: str, status: str, loading: dict) -> str:
    """Where and why one method's run stopped, in plain words."""
    if status.startswith("failure"):
        return f"ran to failure: {status}"
    if "bonded" in case:
        return f"{status} (the bonded loading ends at stress ratio {loading['max_stress_ratio']:g}, as in the paper)"
    caps = (f"stress ratio {loading['max_stress_ratio']:g}, axial strain {100 * loading['max_axial_strain']:g}%, "
            f"{loading['max_increments']} increments")
    if method != "simulation":  # uniform strain and the kinematic hypotheses
        return f"did not fail within the loading's caps ({caps}): {status}"
    return (f"stopped before failure at a cap of the loading ({caps}): {status}; its stage 4 is the largest stress "
            "ratio reached, not failure")


def _limits_html(summary: dict) -> str:
    quick = summary["mode"] == "quick"
    lim = summary["limits"]
    sizes = ", ".join(f"{name} {info['n_particles']}" for name, info in summary["packings"].items())
    given = (f"<code>--particles {summary['particles']}</code> replaced every preset's number (at least "
             f"{STUDY_MIN_PARTICLES[3]} spheres in 3D, {STUDY_MIN_PARTICLES[2]} disks in 2D)"
             if summary["particles"] is not None
             else "the presets' numbers (Table 1; packing C with 95 spheres, see below)")
    items = [
        f"<li><b>Packing sizes</b>: {given}: {html.escape(sizes)} particles.</li>",
        ("<li><b>Packings</b>: generated by granmech, not the paper's: random positions, FIRE relaxation with a "
        "barostat, Newton to static equilibrium at the confining stress (docs/conventions.md, Packings); one "
        "packing per letter, loaded with both laws. <b>Packing A has a 10 % spread of diameters</b> (uniform, "
        "relative standard deviation 0.1, mean 12.7 mm), where the paper's disks are one-size: one-size disks "
        "quenched without friction order into one hexagonal crystal, and compacted with their friction they are "
        "random but loose and marginal (e about 0.25, Z about 3: the bonded network on them is at its rigidity "
        "threshold); the spread is the smallest tried that keeps every seed random (order measures below). "
        "Contacts, coordination numbers and void ratios differ from Table 1 (above): no random packing of disks "
        "is as dense as Table 1's A (e 0.117, Z 5.12, the values of a nearly hexagonal packing); Table 1 itself "
        "is not self-consistent (claim table1_contacts_consistent).</li>"),
        (f"<li><b>Increments</b>: {'<code>--quick</code>: coarse' if quick else 'the full study:'} bonded "
        f"{lim['bonded_steps']} stress increments to the top stress ratio; frictional stress increments of "
        f"{100 * lim['frictional_increment']:g}% of the confining stress until the packing fails (caps: stress "
        f"ratio {lim['max_stress_ratio']:g}, axial strain {100 * lim['max_axial_strain']:g}%).</li>"),
        ("<li><b>Solver</b>: our computer simulation is quasi-static and implicit: each stress increment is solved "
        "to static equilibrium of every particle (Newton on the global stiffness, with sliding, contact loss and "
        "new contacts iterated to convergence). The paper's simulation is also statical (after Serrano and "
        "Rodriguez-Ortiz, Appendix I), but its iteration, tolerances and increment sizes are not given, so "
        "curves near failure cannot be expected to match.</li>"),
        ("<li><b>Stages 1-4</b> are read off our simulation curves (1: isotropic; 3: the onset of dilation; 2: "
        "midway; 4: failure); a curve that does not dilate has no stage 3, one that does not fail no stage 4, "
        "and the claims that need them are not tested.</li>"),
        "<li>The 2D quantities are per unit thickness; rattlers are left out of the particle statistics.</li>",
        _engine_item(summary),
    ]
    early = [f"{r[0]} ({r[1]}): {r[2]}" for r in summary["runs"]
             if "frictional" in r[0] and r[1] == "simulation" and not str(r[2]).startswith("failure")]
    if early:
        items.append("<li><b>Frictional runs that stopped before failure</b> (at a cap of the loading, so their "
                     "stage 4 is the largest stress ratio reached, not failure): " + html.escape("; ".join(early))
                     + (". <code>--quick</code> caps the axial strain at "
                        f"{100 * lim['max_axial_strain']:g}% to keep the study to a few minutes; the full study "
                        "goes further." if quick else ".") + "</li>")
    return "<h2>Limits of this reproduction</h2><ul>" + "".join(items) + "</ul>"


def _runs_html(summary: dict) -> str:
    rows = []
    for r in summary["runs"]:
        rows.append([r[0], r[1], r[7] if len(r) > 7 else r[2], r[3], r[4], r[5], r[6]])
    return ("<h2>Runs: where each stopped and why</h2>" + html_table(
        ["case", "method", "where it stopped and why", "increments", "peak stress ratio", "final axial strain (%)",
         "case time (s)"], rows))


def write_report(out: str, summary: dict, figures: dict) -> str:
    """``report.html`` in ``out``: tables, claims with verdicts, limits, runs, figures (embedded)."""
    parts = [(f"<h1>granmech: Chang &amp; Misra's study reproduced</h1>"
             f"<p>{html.escape(summary['mode'])} run, {summary['seconds']:.0f} s, granmech "
             f"{html.escape(summary['version'])}, {html.escape(summary['date'])}. Stress and strain compression "
             "positive; 2D quantities per unit thickness; SI units unless stated.</p>")]
    parts.append("<h2>Table 1: packings</h2><p>The paper's rows as printed, ours beside them.</p>"
                 + _table1_html(summary) + _order_html(summary))
    parts.append("<p>Table 1's counts are not all consistent: N = Σ C_n = (particles) × Z holds for A only "
                 "(276 × 5.12 = 1,413); B has 278 × 5.17 = 1,437, not 2,094; C has 490 / 5.16 = 95 spheres, not "
                 "25. Our packing C has 95 spheres. See docs/conventions.md.</p>")
    parts.append("<h2>Table 3: initial moduli</h2><p>The paper's Table 3 (packing C, frictional; kPa, as printed) "
                 "beside ours, and the initial moduli of every case.</p>" + _table3_html(summary))
    rel = summary["table3_paper_relative"]
    parts.append("<p>The paper's own (US - sim)/sim for packing C, from the printed values: "
                 + ", ".join(f"{k} {100 * v:+.1f}%" for k, v in rel.items())
                 + ". With one tangent stiffness the simulation's moduli (a Schur complement) are never stiffer "
                 "than the uniform strain ones, so the paper's negative differences cannot come from one state; "
                 "an independent code (YADE) gives relaxed moduli 20-33% below the uniform strain ones of its own "
                 "Hertz-Mindlin packing (tests/test_simulation.py), as we find.</p>")
    parts.append("<h2>The paper's statements</h2>" + _claims_html(summary["claims"]))
    parts.append(_limits_html(summary))
    parts.append(_runs_html(summary))
    beyond = os.path.join(out, "figures", "beyond", "hypotheses_moduli.png")
    parts.append(_hypotheses_html(summary, beyond if os.path.exists(beyond) else None))
    kinematic = os.path.join(out, "figures", "beyond", "kinematic_curves.png")
    parts.append(_kinematic_html(summary.get("kinematic_curves"), kinematic if os.path.exists(kinematic) else None))
    parts.append("<h2>Figures</h2>")
    for base, title, case in _FIGURE_ORDER:
        cases = [case] if case else list(figures)
        for name in cases:
            png = figures.get(name, {}).get(base)
            if png:
                parts.append(f"<h3>{html.escape(title)} ({html.escape(name)})</h3>{embed(png)}")
    return write_html(os.path.join(out, "report.html"), "granmech reproduction", parts)


def _engine_item(summary: dict) -> str:
    """The report's line on which engine produced each simulation curve."""
    by = {}
    for name, eng in summary["engines"].items():
        by.setdefault(eng, []).append(name)
    words = {"newton": "Newton (the paper's static method: every increment in exact equilibrium of every "
                       "particle)",
             "relaxation": "the relaxation engine (matrix-free damped dynamics: every recorded state "
                           "relaxed to an unbalanced-force ratio of at most 1e-4 and its stress-controlled "
                           "components to 1e-4 of their targets; not exact equilibria)"}
    parts = [f"{html.escape(', '.join(names))}: {words[eng]}" for eng, names in sorted(by.items())]
    why = (" Chosen per case (<code>--engine auto</code>): Newton cannot carry the random, loose frictional "
           "packings past the first slip events (its rearrangement search finds no equilibrium: the packing "
           "\"flows\" at a stress ratio near 1 for packing A), where the relaxation engine follows the "
           "quasi-static path." if summary["engine"] == "auto" else "")
    return ("<li><b>Engine of the simulation curves</b>: " + "; ".join(parts) + "; the uniform strain curves are "
            "exact." + why + "</li>")
