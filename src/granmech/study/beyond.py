""""Beyond the paper": the initial moduli of every micromechanical hypothesis
(:mod:`granmech.hypotheses.registry`) on each case and on two more packings (glass
beads; YADE's 100 spheres), their verdicts against the simulation, and the kinematic
hypotheses' stress-strain curves (their report sections too).
"""

from __future__ import annotations

import html
import math
import time

import numpy as np

from ..analysis import rising_branch
from .pages import embed, html_table, sci


# ---------------------------------------------------------------- beyond the paper
#: the hypotheses of :mod:`granmech.hypotheses.registry`, in the report's order (the
#: simulation is the reference of the relative differences)
HYPOTHESES = ("uniform-strain", "static", "particle", "pair", "simulation")

#: glass beads (Hertz-Mindlin) of the extra packings: those of data/yade and
#: examples/triaxial_yade.toml
GLASS_BEADS = {"shear_modulus": 29e9, "poisson_ratio": 0.2, "friction_angle": 15.0}

#: the generated glass-bead packing: spheres, diameter (m), pressure (Pa); with
#: ``particles`` (the testing aid) max(particles, BEADS_MIN) spheres
BEADS_N, BEADS_DIAMETER, BEADS_PRESSURE, BEADS_MIN = 1000, 0.6e-3, 69e3, 60

#: YADE's 100-sphere reference packing, shipped as package data (granmech/data)
YADE_PACKING = "yade_N100_13digits.spheres"

#: the packings of the section's figure (those present)
HYPOTHESES_FIGURE = ("A-frictional", "C-frictional", "beads", "YADE")


def _stiffness_keys(moduli: dict) -> list[str]:
    """The moduli of stiffness type (E_*, G_*; not the Poisson ratios)."""
    return [k for k in moduli if k.startswith(("E_", "G_"))]


def hypotheses_moduli(pk, contacts, state, law) -> dict:
    """The initial moduli of a packing by every hypothesis of :data:`HYPOTHESES`.

    Returns
    -------
    dict, method -> record
        ``{"moduli": {...}, "voigt": [[...]], "relative_difference": {...}, "seconds": t}``
        (relative difference ``(est - sim) / sim`` per modulus, when the simulation has
        moduli) or, for a method that raised :class:`GranmechError` (``static`` with
        sliding contacts, a mechanism), ``{"error": "<its first line>", "seconds": t}``.
    """
    from ..errors import GranmechError
    from ..hypotheses.registry import estimate_moduli

    out = {}
    for method in HYPOTHESES:
        t = time.time()
        try:
            res = estimate_moduli(pk, contacts, state, law, method)
        except GranmechError as exc:
            out[method] = {"error": (str(exc).strip().splitlines() or [type(exc).__name__])[0]}
        else:
            out[method] = {"moduli": {k: float(v) for k, v in res.moduli.items()},
                           "voigt": np.asarray(res.voigt, dtype=float).tolist()}
        out[method]["seconds"] = time.time() - t
    sim = out["simulation"].get("moduli")
    for rec in out.values():
        if sim and "moduli" in rec:
            rec["relative_difference"] = {k: (v - sim[k]) / sim[k] for k, v in rec["moduli"].items()
                                          if k in sim and sim[k] != 0}
    return out


def _all_failed(reason: str) -> dict:
    return {m: {"error": reason, "seconds": 0.0} for m in HYPOTHESES}


def yade_packing_path():
    """A context manager giving the path of the shipped YADE packing (importlib.resources)."""
    from importlib.resources import as_file, files

    return as_file(files("granmech").joinpath("data", YADE_PACKING))


def _beyond_packings(particles: int | None, seed: int, say) -> tuple[dict, dict]:
    """The section's extra packings: (hypotheses, packing descriptions) by name.

    ``beads``: a generated Hertz-Mindlin packing of glass beads (:data:`BEADS_N` spheres
    of :data:`BEADS_DIAMETER` at :data:`BEADS_PRESSURE`; max(particles, BEADS_MIN) with
    ``particles``); ``YADE``: YADE's 100-sphere packing (data/yade, shipped as package
    data), the law's initial state of its overlaps.  A packing that cannot be made or read
    has every method's record an error, not a failed study.
    """
    from ..contacts import detect_contacts
    from ..errors import GranmechError
    from ..generation.compaction import carry_state, generate_packing, make_radii
    from ..io import read_packing
    from ..laws import make_law
    from ..packing import Packing

    law = make_law("hertz-mindlin", **GLASS_BEADS)
    hyp, info = {}, {}
    n = BEADS_N if particles is None else max(int(particles), BEADS_MIN)
    say(f"beyond the paper: generating {n} glass beads at {BEADS_PRESSURE / 1e3:g} kPa", 1.0)
    t = time.time()
    try:
        res = generate_packing(n, 3, make_radii(n, 3, BEADS_DIAMETER), law, BEADS_PRESSURE, seed=seed)
        pk = res.packing
        pk = Packing.create(pk.positions, pk.radii, pk.cell, pk.periodic, pk.origin, wrap=True)
        contacts = detect_contacts(pk)
        state = carry_state(law, contacts, pk.radii, res)
        generated = time.time() - t
        hyp["beads"] = hypotheses_moduli(pk, contacts, state, law)
        info["beads"] = {"n_particles": int(pk.n_particles), "n_contacts": int(contacts.n_contacts),
                         "generation_seconds": generated}
    except GranmechError as exc:
        hyp["beads"] = _all_failed(f"the packing was not generated: {exc}".splitlines()[0])
        info["beads"] = {"n_particles": n, "n_contacts": 0, "generation_seconds": time.time() - t}
    info["beads"]["description"] = (
        f"{info['beads']['n_particles']} glass beads generated by granmech (one size, diameter "
        f"{1e3 * BEADS_DIAMETER:g} mm, Hertz-Mindlin G = {GLASS_BEADS['shear_modulus'] / 1e9:g} GPa, "
        f"ν = {GLASS_BEADS['poisson_ratio']:g}, friction {GLASS_BEADS['friction_angle']:g}°, isotropic "
        f"{BEADS_PRESSURE / 1e3:g} kPa, seed {seed}; generated in {info['beads']['generation_seconds']:.0f} s)")
    say("beyond the paper: YADE's 100-sphere packing", 1.0)
    try:
        with yade_packing_path() as path:
            pk = read_packing(str(path)).packing
        contacts = detect_contacts(pk)
        state = law.initial_state(contacts, pk.radii)
        hyp["YADE"] = hypotheses_moduli(pk, contacts, state, law)
        info["YADE"] = {"n_particles": int(pk.n_particles), "n_contacts": int(contacts.n_contacts)}
    except (GranmechError, OSError) as exc:
        hyp["YADE"] = _all_failed(f"the YADE packing was not read: {exc}".splitlines()[0])
        info["YADE"] = {"n_particles": 100, "n_contacts": 0}
    info["YADE"]["description"] = (
        f"YADE's reference packing ({info['YADE']['n_particles']} glass spheres of 0.6 mm, {YADE_PACKING}, "
        "Hertz-Mindlin as examples/triaxial_yade.toml, the law's initial state of its overlaps)")
    return hyp, info


def _hypotheses_rows(hypotheses: dict) -> list[list]:
    """hypotheses_moduli.csv: case, method, modulus (stiffness type), value_Pa,
    relative_difference_to_simulation, error (a method that raised has one row, its reason)."""
    rows = []
    for case, methods in hypotheses.items():
        for method in HYPOTHESES:
            rec = methods.get(method, {"error": "not computed"})
            if "moduli" not in rec:
                rows.append([case, method, "", "", "", rec.get("error", "")])
                continue
            rel = rec.get("relative_difference", {})
            for key in _stiffness_keys(rec["moduli"]):
                rows.append([case, method, key, rec["moduli"][key], rel.get(key, ""), ""])
    return rows


def hypotheses_verdicts(hypotheses: dict) -> dict:
    """Per packing, what the numbers say of the estimates (computed, for the report).

    Returns
    -------
    dict, packing -> {"closest": method or None, "mean_abs": {method: mean |(est - sim)/sim|
    over the stiffness moduli}, "above_sim": {method: [moduli above the simulation]},
    "above_us": {method: [moduli above uniform strain]}, "errors": {method: reason}}
    """
    tol = 1e-9
    out = {}
    for name, methods in hypotheses.items():
        sim = methods.get("simulation", {}).get("moduli")
        us = methods.get("uniform-strain", {}).get("moduli")
        v = {"closest": None, "mean_abs": {}, "above_sim": {}, "below_sim": {}, "above_us": {}, "errors": {},
             "max_rel": {}}
        for method in HYPOTHESES:
            rec = methods.get(method, {})
            if "error" in rec:
                v["errors"][method] = rec["error"]
        if sim:
            keys = _stiffness_keys(sim)
            for method in HYPOTHESES[:-1]:
                rec = methods.get(method, {})
                rel = rec.get("relative_difference")
                if not rel:
                    continue
                vals = [rel[k] for k in keys if k in rel]
                v["mean_abs"][method] = float(np.mean(np.abs(vals)))
                v["max_rel"][method] = float(np.max(vals))
                v["above_sim"][method] = [k for k in keys if rec["moduli"][k] > sim[k] * (1 + tol)]
                v["below_sim"][method] = [k for k in keys if rec["moduli"][k] < sim[k] * (1 - tol)]
                if us:
                    v["above_us"][method] = [k for k in keys if rec["moduli"][k] > us[k] * (1 + tol)]
            if v["mean_abs"]:
                v["closest"] = min(v["mean_abs"], key=v["mean_abs"].get)
        out[name] = v
    return out


def _hypotheses_sentences(hypotheses: dict, names: dict) -> list[str]:
    """Plain sentences (HTML-escaped) from :func:`hypotheses_verdicts`: the closest
    hypothesis per packing, and where each estimate leaves the bounds."""
    verdicts = hypotheses_verdicts(hypotheses)
    out = []
    for name, v in verdicts.items():
        label = html.escape(names.get(name, name))
        if v["closest"] is None:
            reason = v["errors"].get("simulation", "no estimate was computed")
            out.append(f"<b>{label}</b>: no comparison (the simulation's moduli: {html.escape(reason)}).")
            continue
        ranked = sorted(v["mean_abs"], key=v["mean_abs"].get)
        parts = [f"<b>{label}</b>: closest to the simulation is <b>{html.escape(v['closest'])}</b> "
                 f"(mean |(est − sim)/sim| {100 * v['mean_abs'][v['closest']]:.1f}% over the Young's and shear "
                 "moduli), then " + ", ".join(f"{html.escape(m)} ({100 * v['mean_abs'][m]:.1f}%)"
                                              for m in ranked[1:]) + "."]
        n = len(_stiffness_keys(hypotheses[name]["simulation"]["moduli"]))
        inside = []
        for m in ("particle", "pair"):
            if m not in v["mean_abs"]:
                continue
            outside = sorted(set(v["below_sim"][m]) | set(v["above_us"].get(m, [])))
            if outside:
                parts.append(f"{m} leaves the bounds in {', '.join(outside)}.")
            else:
                inside.append(m)
        if inside:
            parts.append(f"{' and '.join(inside)} {'lie' if len(inside) > 1 else 'lies'} between the simulation "
                         f"and uniform strain in all {n} moduli.")
        if "static" in v["mean_abs"]:
            above = v["above_sim"]["static"]
            if above:
                parts.append(f"static lies above the simulation in {len(above)} of {n} moduli (up to "
                             f"{100 * v['max_rel']['static']:+.1f}%): it is not a lower bound on this packing "
                             "(its forces are not statically admissible there).")
            else:
                parts.append(f"static lies below the simulation in all {n} moduli: a lower bound here.")
            if v["above_us"].get("static"):
                parts.append(f"static is even above uniform strain in {', '.join(v['above_us']['static'])}.")
        if "uniform-strain" in v["mean_abs"]:
            parts.append(f"uniform strain overestimates by {100 * v['mean_abs']['uniform-strain']:.1f}% on "
                         "average.")
        for m, reason in v["errors"].items():
            parts.append(f"{m} was not computed: {html.escape(reason)}.")
        out.append(" ".join(parts))
    counts = {}
    for v in verdicts.values():
        if v["closest"]:
            counts[v["closest"]] = counts.get(v["closest"], 0) + 1
    if counts:
        best = max(counts, key=counts.get)
        out.append(f"Over the {sum(counts.values())} packings compared, <b>{html.escape(best)}</b> is the closest "
                   f"on {counts[best]}.")
    return out


#: the case whose loading path is also run by the kinematic hypotheses (the report's
#: stress-strain curves "beyond the paper"), and those hypotheses (docs/hypotheses.md)
KINEMATIC_CASE = "A-frictional"

KINEMATIC_METHODS = ("particle", "pair")


def kinematic_stress_ratio(failure: float) -> float:
    """The stress ratio the kinematic hypotheses are loaded to: 25 % past the
    simulation's failure ratio ``failure`` (rounded up to 0.05; at most 10), far
    enough to show that they harden on where the simulation fails."""
    return min(10.0, math.ceil(1.25 * failure / 0.05) * 0.05)


def kinematic_curves(curves: dict, statuses: dict) -> dict:
    """The kinematic hypotheses' curves against the simulation's (measured, for the report).

    ``curves`` maps ``simulation``, ``uniform-strain`` and :data:`KINEMATIC_METHODS` to
    their stress-strain tables (:func:`_curve`) on the same packing and loading, and
    ``statuses`` each method to the status its path ended with.  At stress ratios
    from 1.25 in steps of 0.25 up to the simulation's largest (its failure, the last
    level), each method's axial strain (interpolated on its rising branch) and its
    relative difference to the simulation's, ``(eps - eps_sim) / eps_sim``.

    Returns
    -------
    dict
        ``levels`` (stress ratios), ``strain`` and ``gap`` (method -> list per level;
        None where a method's curve does not reach the level), ``closest`` (per level,
        the method of smallest ``|gap|``), ``ends`` (method -> stress_ratio,
        axial_strain and status where its path ended) and ``failure`` (the
        simulation's largest stress ratio).
    """
    failure = float(curves["simulation"]["stress_ratio"].max())
    levels = [float(x) for x in np.arange(1.25, failure - 1e-9, 0.25)] + [failure]

    def strain_at(c, level):
        ratio, strain = rising_branch(c["stress_ratio"], c["axial_strain"])
        return None if level > ratio[-1] + 1e-12 else float(np.interp(level, ratio, strain))

    strain = {m: [strain_at(c, x) for x in levels] for m, c in curves.items()}
    gap = {m: [None if e is None or s is None or s <= 0 else (e - s) / s for e, s in zip(strain[m],
                                                                                       strain["simulation"])]
           for m in curves if m != "simulation"}
    closest = []
    for k in range(len(levels)):
        known = {m: abs(g[k]) for m, g in gap.items() if g[k] is not None}
        closest.append(min(known, key=known.get) if known else None)
    ends = {m: {"stress_ratio": float(c["stress_ratio"].max()), "axial_strain": float(c["axial_strain"][-1]),
                "status": statuses[m]} for m, c in curves.items()}
    return {"levels": levels, "strain": strain, "gap": gap, "closest": closest, "ends": ends, "failure": failure}


def _kinematic_html(kin: dict | None, figure: str | None) -> str:
    """The report's stress-strain curves of the kinematic hypotheses on packing A frictional."""
    if not kin:
        return ""
    methods = [m for m in ("uniform-strain", *KINEMATIC_METHODS) if m in kin["gap"]]
    failed = kin["ends"]["simulation"]["status"].startswith("failure")
    top_word = "failure" if failed else "largest"  # (a simulation stopped by a cap did not fail)
    head = ["stress ratio", "simulation ε_axial (%)", *(f"({m} − sim)/sim" for m in methods), "closest"]
    rows = []
    for k, level in enumerate(kin["levels"]):
        sim = kin["strain"]["simulation"][k]
        cells = [f"{level:.3g}" + (f" ({top_word})" if k == len(kin["levels"]) - 1 else ""),
                 "—" if sim is None else f"{100 * sim:.3g}"]
        cells += ["—" if kin["gap"][m][k] is None else f"{100 * kin['gap'][m][k]:+.0f}%" for m in methods]
        cells.append(kin["closest"][k] or "—")
        rows.append(cells)
    gaps = {m: [g for g in kin["gap"][m] if g is not None] for m in methods}
    counts = {m: kin["closest"].count(m) for m in methods}
    best = max(counts, key=counts.get)
    ends = kin["ends"]
    sentences = [
        f"Closest to the simulation: <b>{html.escape(best)}</b>, at {counts[best]} of the {len(kin['levels'])} "
        "stress ratios; every kinematic hypothesis is stiffer than the simulation (negative differences: less "
        "axial strain at the same stress ratio)" if all(g < 0 for v in gaps.values() for g in v) else
        f"Closest to the simulation: <b>{html.escape(best)}</b>, at {counts[best]} of the {len(kin['levels'])} "
        "stress ratios.",
        "The gap grows with the stress ratio: " + "; ".join(
            f"{html.escape(m)} {100 * v[0]:+.0f}% at {kin['levels'][0]:.3g} to {100 * v[-1]:+.0f}% at the "
            f"simulation's {top_word} stress ratio" for m, v in gaps.items() if v) + ".",
        ("Where they fail: the simulation fails at a stress ratio of " if failed else
         f"Where they fail: the simulation did not fail ({html.escape(ends['simulation']['status'])}); its largest "
         "stress ratio is ")
        + f"{kin['failure']:.3g} ({100 * ends['simulation']['axial_strain']:.3g}% axial strain); "
        + "; ".join(f"{html.escape(m)} reaches {ends[m]['stress_ratio']:.3g} at "
                    f"{100 * ends[m]['axial_strain']:.3g}% ({html.escape(ends[m]['status'])})" for m in methods)
        + (". A kinematic field prescribed from the affine motion, locally relaxed, cannot form the "
           "rearrangements that make the packing fail: none has a peak where the simulation has one." if failed
           else "."),
    ]
    parts = ["<h3>Stress-strain curves of the kinematic hypotheses (packing A frictional)</h3>",
             "<p>The same packing and stress-controlled biaxial loading as Fig. 2 of A-frictional, with each "
             "increment's particle motion given by the hypothesis (uniform strain plus the particle or pair "
             "fluctuation field of the increment's start tangent, solved exactly; runs/A-frictional-hypotheses). "
             "Axial strain at equal stress ratio, relative to the simulation's:</p>",
             html_table(head, rows),
             "<ul>" + "".join(f"<li>{s}</li>" for s in sentences) + "</ul>"]
    if figure:
        parts.append(embed(figure))
    return "".join(parts)


def _hypotheses_html(summary: dict, figure: str | None) -> str:
    """The report's section "Beyond the paper: other micromechanical hypotheses"."""
    hyp = summary.get("hypotheses") or {}
    if not hyp:
        return ""
    extra = summary.get("hypotheses_packings") or {}
    names = {name: f"{name} ({info['n_particles']} spheres)" for name, info in extra.items()}
    estimates = HYPOTHESES[:-1]
    head = ["packing", "modulus", "simulation (Pa)", *(f"({m} − sim)/sim" for m in estimates)]
    rows = []
    for name, methods in hyp.items():
        sim = methods.get("simulation", {}).get("moduli")
        if not sim:
            rows.append([names.get(name, name), "—", "not computed"] + ["—"] * len(estimates))
            continue
        for key in _stiffness_keys(sim):
            cells = [html.escape(names.get(name, name)), key, sci(sim[key])]
            for m in estimates:
                rel = methods.get(m, {}).get("relative_difference", {})
                cells.append(f"{100 * rel[key]:+.1f}%" if key in rel else "n/a")
            rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    table = ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"
             + "".join(r if isinstance(r, str) else "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r)
                       + "</tr>" for r in rows) + "</table>")
    described = "".join(f"<li><b>{html.escape(names.get(n, n))}</b>: {html.escape(i['description'])}</li>"
                        for n, i in extra.items())
    cost = summary.get("hypotheses_seconds")
    parts = [
        "<h2>Beyond the paper: other micromechanical hypotheses</h2>",
        ("<p>The paper compares two kinematic hypotheses: uniform strain and the full simulation. granmech has "
         "three more, on the same tangent stiffness at the packing's initial state (docs/hypotheses.md): "
         "<b>static</b> (the dual: contact forces from the stress through the fabric), <b>particle</b> (each "
         "particle relaxes alone, its neighbours affine) and <b>pair</b> (each contacting pair relaxes, the rest "
         "affine), the local solutions combined by Rayleigh-Ritz. In the energy sense C<sub>sim</sub> ≤ "
         "C<sub>particle</sub>, C<sub>pair</sub> ≤ C<sub>us</sub> and C<sub>static</sub> ≤ C<sub>us</sub>; "
         "C<sub>static</sub> ≤ C<sub>sim</sub> only where the static forces are statically admissible. A method "
         "that cannot be applied (static with sliding contacts) is named with its reason. The packings: the "
         "study's six cases (their initial states, as in Table 3) and two more:</p>"),
        f"<ul>{described}</ul>",
        "<p>Initial moduli of stiffness type (Young's E and shear G; the Poisson ratios are in summary.json); "
        "hypotheses_moduli.csv holds every value"
        + (f"; the section took {cost:.0f} s" if cost is not None else "") + ".</p>",
        table,
        "<ul>" + "".join(f"<li>{s}</li>" for s in _hypotheses_sentences(hyp, names)) + "</ul>",
    ]
    if figure:
        parts.append("<h3>Relative difference of each hypothesis to the simulation</h3>" + embed(figure))
    return "".join(parts)
