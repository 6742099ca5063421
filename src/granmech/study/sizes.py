"""The study at several packing sizes (``granmech reproduce --sizes paper,1000``): one
study per size, each claim's verdicts side by side (``report.html``, ``sizes.csv``,
``sizes.json``).
"""

from __future__ import annotations

import html
import json
import os
import re
import time


from ..errors import require
from ..generation.presets import STUDY_MIN_PARTICLES, STUDY_MIN_SIZES
from .reproduce import reproduce
from .report import _write_csv
from .pages import VERDICT_CLASS, quote_cells, write_html


# ---------------------------------------------------------------- sizes
#: ``--sizes``: the keyword of the presets' own numbers of particles
PAPER_SIZE = "paper"


def parse_sizes(text: str) -> list[int | None]:
    """``--sizes`` as a list: ``"paper,1000"`` -> ``[None, 1000]`` (None: the presets'
    own numbers); at least :data:`~granmech.generation.presets.STUDY_MIN_SIZES` distinct sizes, each
    ``paper`` or a whole number of at least the smaller of
    :data:`~granmech.generation.presets.STUDY_MIN_PARTICLES`."""
    from ..errors import GranmechError

    least = min(STUDY_MIN_PARTICLES.values())
    sizes = []
    for item in (t.strip() for t in str(text).split(",")):
        if item.lower() == PAPER_SIZE:
            size = None
        elif re.fullmatch(r"[0-9]+", item) and int(item) >= least:
            size = int(item)
        else:
            raise GranmechError(f"--sizes takes a comma-separated list of '{PAPER_SIZE}' and whole numbers of "
                                f"particles of at least {least} (e.g. --sizes paper,1000), got {item!r}")
        if size in sizes:
            raise GranmechError(f"--sizes names {item!r} twice")
        sizes.append(size)
    require(len(sizes) >= STUDY_MIN_SIZES, f"--sizes needs at least {STUDY_MIN_SIZES} sizes to compare (e.g. --sizes "
                                           "paper,1000); for one, use --particles")
    return sizes


def size_label(size: int | None) -> str:
    """The name of a size in the report and its folder: ``paper`` or ``n1000``."""
    return PAPER_SIZE if size is None else f"n{size}"


def reproduce_sizes(out: str, sizes, quick: bool = False, seed: int = 0, progress=None,
                    engine: str = "auto", resume: bool = False, overwrite: bool = False) -> dict:
    """The study at several packing sizes, and one report of each claim's verdicts side by side.

    Each size runs :func:`reproduce` into ``out/<label>/`` (``paper``: the presets' own
    numbers of particles; ``n1000``: 1000 particles in every packing) with its own
    full report; ``out/report.html`` puts, per claim, the verdict and the measured
    figures at every size in one table, with the verdict counts per size, and
    ``out/sizes.csv`` holds the same (one row per claim and size).

    Returns the comparison summary (also ``out/sizes.json``).  ``resume`` and
    ``overwrite``: the folder's contract of :func:`reproduce` (a resume continues each
    size's study, keeping its finished cases).
    """
    from ..version import __version__
    from ..runtime.folders import claim
    from ..runtime.locking import folder_lock

    require(len(sizes) >= STUDY_MIN_SIZES, f"reproduce_sizes needs at least {STUDY_MIN_SIZES} sizes")
    say = progress or (lambda message, fraction=None: None)
    t0 = time.time()
    labels = [size_label(size) for size in sizes]
    with folder_lock(out, "study"):
        claim(out, "study at several sizes", {"sizes": labels, "quick": bool(quick), "seed": int(seed),
                                              "engine": engine, "version": __version__},
              (*labels, "sizes.csv", "sizes.json", "report.html"), resume=resume, overwrite=overwrite)
        return _sizes_study(out, sizes, quick, seed, say, engine, t0, resume)


def _sizes_study(out: str, sizes, quick: bool, seed: int, say, engine: str, t0: float, resume: bool) -> dict:
    """:func:`reproduce_sizes` in its claimed, locked folder."""
    from ..version import __version__
    from ..runtime.folders import sub_flags

    studies = {}
    for k, size in enumerate(sizes):
        label = size_label(size)

        def scaled(message, fraction=None, k=k, label=label):
            say(f"{label}: {message}", (k + (fraction or 0.0)) / len(sizes))

        folder = os.path.join(out, label)
        again, replace_it = sub_flags(folder, resume)
        summary = reproduce(folder, quick=quick, particles=size, seed=seed, progress=scaled, engine=engine,
                            resume=again, overwrite=replace_it)
        studies[label] = summary
    labels = list(studies)
    rows = []
    for label, summary in studies.items():
        for c in summary["claims"]:
            rows.append([c["key"], c["packing"], label, c["verdict"], c["measured"], c["rule"]])
    _write_csv(os.path.join(out, "sizes.csv"), ["key", "packing", "size", "verdict", "measured", "rule"], rows)
    comparison = {"sizes": labels, "seconds": time.time() - t0, "version": __version__, "seed": seed,
                  "mode": "quick" if quick else "full", "engine": engine,
                  "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                  "particles": {label: {name: info["n_particles"] for name, info in s["packings"].items()}
                                for label, s in studies.items()},
                  "verdict_counts": {label: s["verdict_counts"] for label, s in studies.items()},
                  "claims": _size_rows(studies),
                  "reports": {label: os.path.join(label, "report.html") for label in labels}}
    with open(os.path.join(out, "sizes.json"), "w", encoding="utf-8") as fh:
        json.dump(comparison, fh, indent=1, default=float)
    comparison["report"] = _write_sizes_report(out, comparison)
    return comparison


def by_statement(claim_lists: dict) -> list[tuple[dict, dict]]:
    """The claims of several studies grouped per statement (key, packing), in the order
    the statements first appear: ``[(first claim, {label: claim}), ...]``.

    ``claim_lists``: {label (a size, a seed, ...): list of claim records}."""
    order, groups = [], {}
    for label, claims in claim_lists.items():
        for c in claims:
            ident = (c["key"], c["packing"])
            if ident not in groups:
                order.append(ident)
                groups[ident] = (c, {})
            groups[ident][1][label] = c
    return [groups[ident] for ident in order]


def _size_rows(studies: dict) -> list[dict]:
    """One record per claim (key, packing) in the first study's order: its quote, group
    and, per size, verdict and measured figures; ``changed`` where the verdicts differ."""
    out = []
    for first, per in by_statement({label: s["claims"] for label, s in studies.items()}):
        rec = {k: first[k] for k in ("key", "packing", "quote", "group", "where")}
        rec["verdicts"] = {label: c["verdict"] for label, c in per.items()}
        rec["measured"] = {label: c["measured"] for label, c in per.items()}
        rec["changed"] = len(set(rec["verdicts"].values())) > 1 or len(per) < len(studies)
        out.append(rec)
    return out


def side_by_side_rows(records: list[dict], labels: list[str], cell) -> list[str]:
    """The rows of a table of statements by column (sizes, seeds): the ≠ mark of
    ``record["changed"]``, the quote cells, and per label ``cell(record, label)`` ->
    (verdict, note text) or None (a dash)."""
    rows = []
    for c in records:
        cells = []
        for label in labels:
            got = cell(c, label)
            if got is None:
                cells.append("<td>—</td>")
                continue
            verdict, note = got
            cells.append(f"<td class='measured'><span class='{VERDICT_CLASS.get(verdict, '')}'>"
                         f"{html.escape(verdict)}</span><div class='note'>{html.escape(note) or '—'}</div></td>")
        rows.append(f"<tr><td class='changed'>{'≠' if c['changed'] else ''}</td>{quote_cells(c)}"
                    f"{''.join(cells)}</tr>")
    return rows


def _write_sizes_report(out: str, comparison: dict) -> str:
    """``out/report.html`` of :func:`reproduce_sizes`."""
    labels = comparison["sizes"]
    sizes = "; ".join(f"<a href='{html.escape(comparison['reports'][label])}'>{html.escape(label)}</a>: "
                      + ", ".join(f"{html.escape(n)} {p}" for n, p in comparison["particles"][label].items())
                      for label in labels)
    counts = "".join(
        f"<tr><td>{html.escape(label)}</td>" + "".join(
            f"<td class='{VERDICT_CLASS[v]}'>{n}</td>" for v, n in comparison["verdict_counts"][label].items())
        + "</tr>" for label in labels)
    verdict_names = list(next(iter(comparison["verdict_counts"].values())))
    changed = [c for c in comparison["claims"] if c["changed"]]
    parts = [
        "<h1>granmech: the paper's claims at several packing sizes</h1>",
        f"<p>{html.escape(comparison['mode'])} runs, {comparison['seconds']:.0f} s, granmech "
        f"{html.escape(comparison['version'])}, {html.escape(comparison['date'])}, seed {comparison['seed']}. The "
        "whole study (every case, run, analysis and claim of the single-size report) at each size, each with "
        f"its full report: {sizes} particles per case.</p>",
        "<h2>Verdicts per size</h2><table><tr><th>size</th>"
        + "".join(f"<th>{html.escape(v)}</th>" for v in verdict_names) + f"</tr>{counts}</table>",
        f"<p><b>{len(changed)}</b> of {len(comparison['claims'])} statements change their verdict with the size "
        "(marked ≠ below): a verdict at the paper's size that does not survive at a representative size is more "
        "likely a property of that packing than of the material.</p>",
        "<h2>Each statement at each size</h2><table class='claims'><tr><th class='changed'></th><th class='quote'>"
        "the paper says"
        "</th><th class='packing'>packing</th>"
        + "".join(f"<th>{html.escape(label)}</th>" for label in labels) + "</tr>",
    ]
    parts += side_by_side_rows(comparison["claims"], labels, lambda c, label: None if label not in c["verdicts"]
                               else (c["verdicts"][label], c["measured"][label]))
    parts.append("</table>")
    return write_html(os.path.join(out, "report.html"), "granmech: claims by packing size", parts)
