"""The study as an ensemble over seeds: ``granmech reproduce --seeds 0-7``.

One packing is one draw: a verdict that another seed turns over says more about that
packing than about the paper.  :func:`reproduce_seeds` runs the whole study
(:func:`granmech.study.reproduce.reproduce`) once per seed, each into ``DIR/seed<k>/`` with its
own report, on the sweep's backends (:class:`granmech.runtime.backends.DaskBackend`: a
``LocalCluster`` of ``--workers`` processes by default, or the scheduler at
``--scheduler``; :class:`~granmech.runtime.backends.SerialBackend` for one worker), and writes

* ``DIR/ensemble.csv`` -- per statement: the verdict of each seed, their frequencies,
  the deciding figure's mean and 95 % interval over the seeds (Student t,
  :func:`granmech.ensembles.sweep.mean_ci95`), its threshold, the ensemble verdict;
* ``DIR/ensemble.json`` -- the same as data, with the settings;
* ``DIR/report.html`` -- the table and a figure of each statement's deciding figure per
  seed against its threshold (``DIR/figures/ensemble.png``).

The ensemble verdict (:func:`ensemble_verdict`, :data:`AGREEMENT`): a statement
**holds** when at least 80 % of the seeds hold *and* the 95 % interval of its deciding
figure over the seeds lies on the holding side of its threshold; it **does not hold**
when at least 80 % do not hold and the interval lies on the other side; a statement
on which 80 % of the seeds give one other verdict (partly, not tested) gets it; anything
else is **undetermined**, and the report names the figure that keeps it so.

``--resume`` keeps every seed whose ``summary.json`` was written by the same settings
(mode, particles, engine, granmech version) and runs only the others.
"""

from __future__ import annotations

import html
import json
import math
import os
import re
import time

import numpy as np

from ..errors import GranmechError, require
from ..runtime.interrupts import raise_if_interrupt
from .tasks import lost_result

#: share of the seeds that must agree for an ensemble verdict
AGREEMENT = 0.8
#: the fewest and the most seeds one ensemble runs (``--seeds``)
MIN_SEEDS, MAX_SEEDS = 2, 256
#: resolution (dots per inch) of the report's figures; at most ~1100 px wide, they are
#: shown at their own size (figures.REPORT_WIDTH_PX) and no text is below 10 px
FIGURE_DPI = 110


def parse_seeds(text: str) -> list[int]:
    """``--seeds`` as a list: ``"0-7"`` -> 0..7, ``"0,3,5-6"`` -> [0, 3, 5, 6]; at least
    :data:`MIN_SEEDS` distinct whole numbers, at most :data:`MAX_SEEDS`."""
    from ..generation.compaction import MAX_SEED

    seeds: list[int] = []
    for item in (t.strip() for t in str(text).split(",")):
        m = re.fullmatch(r"([0-9]+)(?:-([0-9]+))?", item)
        if not m:
            raise GranmechError(f"--seeds takes whole numbers and ranges, e.g. 0-7 or 0,2,5-6; got {item!r}")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise GranmechError(f"--seeds: the range {item!r} runs backwards")
        if hi > MAX_SEED:
            raise GranmechError(f"--seeds: {hi} is above the largest seed {MAX_SEED}")
        if hi - lo + 1 + len(seeds) > MAX_SEEDS:
            raise GranmechError(f"--seeds names more than {MAX_SEEDS} seeds")
        for s in range(lo, hi + 1):
            if s in seeds:
                raise GranmechError(f"--seeds names {s} twice")
            seeds.append(s)
    require(len(seeds) >= MIN_SEEDS, f"--seeds needs at least {MIN_SEEDS} seeds for an ensemble (e.g. --seeds 0-7); "
                                     "for one, use --seed")
    return seeds


def seed_folder(out: str, seed: int) -> str:
    return os.path.join(out, f"seed{seed}")


def _settings(quick: bool, particles: int | None, engine: str, load_step_scale: float = 1.0) -> dict:
    from ..version import __version__

    return {"mode": "quick" if quick else "full", "particles": particles, "engine": engine, "version": __version__,
            "load_step_scale": float(load_step_scale)}


def _backend(workers: int | None, scheduler: str | None, out: str):
    """The sweep's backend of the tasks: this process for one local worker, else Dask
    (a local cluster of ``workers``, default the usable cores, at most one per core:
    :mod:`granmech.runtime.parallel`; or ``scheduler``), Dask's warnings recorded in
    ``out/dask.log``."""
    from ..runtime.backends import DaskBackend, SerialBackend

    if scheduler is None and workers == 1:
        return SerialBackend()
    return DaskBackend(scheduler, workers, log=os.path.join(out, "dask.log"))


def _finished(folder: str, settings: dict) -> dict | None:
    """The summary of a seed's study if it finished with these settings, else None."""
    path = os.path.join(folder, "summary.json")
    if not os.path.exists(path):
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            summary = json.load(fh)
    except (OSError, ValueError):
        return None
    defaults = {"load_step_scale": 1.0}  # (a summary written before the key existed)
    same = all(summary.get(k, defaults.get(k)) == v for k, v in settings.items())
    return summary if same and os.path.exists(os.path.join(folder, "report.html")) else None


def _seed_task(task: dict) -> dict:
    """One seed's study (a Dask task: top-level, plain-data argument and result)."""
    from ..study.reproduce import reproduce

    t0 = time.time()
    try:
        reproduce(task["out"], quick=task["quick"], particles=task["particles"], seed=task["seed"],
                  engine=task["engine"], load_step_scale=task.get("load_step_scale", 1.0),
                  resume=task.get("resume", False), overwrite=task.get("overwrite", True))
    except Exception as exc:  # noqa: BLE001 -- one seed's failure is recorded, the others go on
        raise_if_interrupt(exc)  # (Ctrl-C inside compiled code: not this case's failure)
        return {"seed": task["seed"], "status": "failed", "error": f"{type(exc).__name__}: {exc}"[:300],
                "seconds": time.time() - t0}
    return {"seed": task["seed"], "status": "ok", "seconds": time.time() - t0}


def ensemble_verdict(verdicts: list[str], figures: list[float], threshold: float, holds_above: bool) -> tuple[str, str]:
    """The ensemble verdict of one statement and the reason in words.

    Parameters
    ----------
    verdicts : list of str
        The statement's verdict at each seed.
    figures : list of float
        Its deciding figure at each seed (NaN where it has none).
    threshold : float
        Where the figure flips the verdict (NaN: no figure rule; frequencies alone).
    holds_above : bool
        The holding side of the threshold.
    """
    from ..study.claims.statements import FAILS, HOLDS, UNDETERMINED, VERDICTS
    from .statistics import mean_ci95

    n = len(verdicts)
    # the most frequent verdict; a tie broken by the order of VERDICTS (not by hashing)
    ranked = sorted(set(verdicts), key=lambda v: (-verdicts.count(v), VERDICTS.index(v) if v in VERDICTS else 99))
    top = ranked[0]
    share = verdicts.count(top) / n
    f = np.asarray(figures, dtype=float)
    f = f[np.isfinite(f)]
    interval = None
    if f.size >= 2 and np.isfinite(threshold):
        mean, _, lo, hi = mean_ci95(f)
        interval = (mean, lo, hi)
    if share < AGREEMENT:
        tied = [v for v in ranked if verdicts.count(v) == verdicts.count(top)]
        return UNDETERMINED, (f"{verdicts.count(top)} of {n} seeds agree ({', '.join(tied)}"
                              f"{': a tie' if len(tied) > 1 else ''}): below {AGREEMENT:.0%}")
    if top in (HOLDS, FAILS) and interval is not None:
        mean, lo, hi = interval
        above = lo > threshold
        below = hi < threshold
        clears = (above if holds_above else below) if top == HOLDS else (below if holds_above else above)
        if not clears:
            return UNDETERMINED, (f"{share:.0%} of the seeds {top}, but the 95% interval of the deciding figure "
                                  f"[{lo:.3g}, {hi:.3g}] does not clear its threshold {threshold:.3g}")
    return top, f"{verdicts.count(top)} of {n} seeds"


def summarize(summaries: dict[int, dict]) -> list[dict]:
    """Per statement (key, packing), in the first seed's order: each seed's verdict and
    deciding figure, the frequencies, the figure's mean and 95 % interval, the ensemble
    verdict (:func:`ensemble_verdict`)."""
    from ..study.sizes import by_statement
    from .statistics import mean_ci95

    out = []
    for first, per in by_statement({seed: summary["claims"] for seed, summary in summaries.items()}):
        r = {k: first[k] for k in ("key", "packing", "quote", "group", "where", "rule")}
        r.update(threshold=first.get("threshold", math.nan), holds_above=first.get("holds_above", True),
                 verdicts={seed: c["verdict"] for seed, c in per.items()},
                 figures={seed: float(c.get("figure", math.nan)) for seed, c in per.items()})
        verdicts = list(r["verdicts"].values())
        figures = list(r["figures"].values())
        r["frequencies"] = {v: verdicts.count(v) for v in sorted(set(verdicts))}
        finite = [x for x in figures if np.isfinite(x)]
        r["figure_mean"], _, r["figure_lo"], r["figure_hi"] = mean_ci95(finite) if finite else (math.nan,) * 4
        r["verdict"], r["reason"] = ensemble_verdict(verdicts, figures, float(r["threshold"]), bool(r["holds_above"]))
        out.append(r)
    return out


def reproduce_seeds(out: str, seeds: list[int], quick: bool = False, particles: int | None = None,
                    engine: str = "auto", workers: int | None = None, scheduler: str | None = None,
                    resume: bool = False, progress=None, load_step_scale: float = 1.0,
                    at_paper_z: bool = False, overwrite: bool = False) -> dict:
    """The study once per seed (``out/seed<k>/``) and the ensemble report; returns the
    ensemble summary (also ``out/ensemble.json``).  See the module docstring;
    ``load_step_scale``: :func:`granmech.study.reproduce.reproduce`'s round-off probe;
    ``at_paper_z``: also the Z study of :func:`paper_z` (``out/paper_z/``, the report's
    section "At the paper's Z").  ``resume`` / ``overwrite``: the folder's contract of
    :func:`granmech.study.reproduce.reproduce` (a resume keeps every finished seed and
    continues the others' studies, keeping their finished cases; it may add seeds)."""
    from ..runtime.folders import claim
    from ..runtime.locking import folder_lock

    require(len(seeds) >= MIN_SEEDS, f"an ensemble needs at least {MIN_SEEDS} seeds")
    settings = _settings(quick, particles, engine, load_step_scale)
    with folder_lock(out, "ensemble"):
        present = os.listdir(out)
        ours = (*sorted({f"seed{s}" for s in seeds} | {n for n in present if re.fullmatch(r"seed[0-9]+", n)}),
                *ENSEMBLE_FILES)
        claim(out, "ensemble", {**settings, "paper_z": bool(at_paper_z)}, ours, resume=resume, overwrite=overwrite)
        return _ensemble(out, seeds, quick, particles, engine, workers, scheduler, resume, progress, load_step_scale,
                         at_paper_z, settings)


#: What an ensemble writes at the top of its folder besides its seeds' studies
ENSEMBLE_FILES = ("paper_z", "figures", "ensemble.json", "ensemble.csv", "report.html", "dask.log")


def _ensemble(out: str, seeds: list[int], quick: bool, particles: int | None, engine: str, workers, scheduler,
              resume: bool, progress, load_step_scale: float, at_paper_z: bool, settings: dict) -> dict:
    """:func:`reproduce_seeds` in its claimed, locked folder."""
    from ..runtime.folders import sub_flags
    from ..runtime.progress import clock

    say = progress or (lambda message, fraction=None: None)
    t0 = time.time()
    summaries, tasks = {}, []
    for seed in seeds:
        folder = seed_folder(out, seed)
        kept = _finished(folder, settings) if resume else None
        if kept is not None:
            summaries[seed] = kept
        else:
            again, replace_it = sub_flags(folder, resume)
            tasks.append({"out": folder, "quick": quick, "particles": particles, "seed": seed, "engine": engine,
                          "load_step_scale": float(load_step_scale), "resume": again, "overwrite": replace_it})
    if tasks:
        backend = _backend(workers, scheduler, out)
        say(f"{len(summaries)} of {len(seeds)} seeds kept; running {len(tasks)} on {backend.workers} worker(s)", 0.0)
        failed = {}
        for k, (_, result) in enumerate(backend.map_unordered(_seed_task, tasks, lost_result), start=1):
            seed = result.get("seed")
            if result["status"] != "ok":
                failed[seed] = result.get("error", "")
            else:
                summaries[seed] = _finished(seed_folder(out, seed), settings)
                if summaries[seed] is None:  # (a study that ended without its summary or report)
                    failed[seed] = "its study ended without summary.json and report.html of these settings"
            say(f"seed {seed}: {result['status']} ({clock(result.get('seconds', math.nan))}); {k} of {len(tasks)} "
                f"done", k / len(tasks))
        if failed:
            seed, error = next(iter(failed.items()))
            raise GranmechError(f"{len(failed)} of {len(seeds)} seeds failed (seed {seed}: {error}); the finished "
                                "ones are kept: fix the cause and rerun with --resume")
    summaries = {s: summaries[s] for s in seeds if summaries.get(s) is not None}
    claims = summarize(summaries)
    flagged = {s: [name for name, info in summary["packings"].items() if _flag(info)] for s, summary in summaries.items()}
    result = {**settings, "seeds": seeds, "seconds": time.time() - t0, "agreement": AGREEMENT,
              "date": time.strftime("%Y-%m-%d %H:%M:%S"), "claims": claims,
              "coordination_numbers": {s: {name: info["coordination_number"] for name, info in summary["packings"].items()}
                                       for s, summary in summaries.items()},
              "crystalline": {s: names for s, names in flagged.items() if names},
              "seed_seconds": {s: summary.get("seconds") for s, summary in summaries.items()}}
    if at_paper_z:
        say("the Z study of packing C", None)
        result["paper_z"] = paper_z(os.path.join(out, "paper_z"), seeds, quick=quick, particles=particles,
                                    engine=engine, workers=workers, scheduler=scheduler, resume=resume,
                                    progress=progress)
    _write_tables(out, result)
    figure = _figure(out, result)
    with open(os.path.join(out, "ensemble.json"), "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=1, default=float)
    result["report"] = _write_report(out, result, figure)
    return result


def reproduce_seeds_sizes(out: str, sizes, seeds: list[int], quick: bool = False, engine: str = "auto",
                          workers: int | None = None, scheduler: str | None = None, resume: bool = False,
                          progress=None, overwrite: bool = False) -> dict:
    """The ensemble at several sizes (``--sizes paper,1000 --seeds 0-3``): one ensemble
    per size in ``out/<label>/`` (:func:`reproduce_seeds`) and ``out/report.html`` with
    each statement's ensemble verdict and deciding figure per size side by side."""
    from ..version import __version__
    from ..runtime.folders import claim
    from ..runtime.locking import folder_lock
    from ..generation.presets import STUDY_MIN_SIZES
    from ..study.sizes import size_label

    require(len(sizes) >= STUDY_MIN_SIZES, f"--sizes needs at least {STUDY_MIN_SIZES} sizes")
    labels = [size_label(size) for size in sizes]
    with folder_lock(out, "ensemble"):
        claim(out, "ensemble at several sizes", {"sizes": labels, "quick": bool(quick), "engine": engine,
                                                 "version": __version__},
              (*labels, "sizes_ensemble.json", "report.html"), resume=resume, overwrite=overwrite)
        return _sizes_ensemble(out, sizes, seeds, quick, engine, workers, scheduler, resume, progress)


def _sizes_ensemble(out: str, sizes, seeds, quick: bool, engine: str, workers, scheduler, resume: bool,
                    progress) -> dict:
    """:func:`reproduce_seeds_sizes` in its claimed, locked folder."""
    from ..runtime.folders import sub_flags
    from ..study.sizes import size_label

    say = progress or (lambda message, fraction=None: None)
    t0 = time.time()
    results = {}
    for k, size in enumerate(sizes):
        label = size_label(size)

        def scaled(message, fraction=None, k=k, label=label):
            say(f"{label}: {message}", None if fraction is None else (k + fraction) / len(sizes))

        again, replace_it = sub_flags(os.path.join(out, label), resume)
        results[label] = reproduce_seeds(os.path.join(out, label), seeds, quick=quick, particles=size, engine=engine,
                                         workers=workers, scheduler=scheduler, resume=again, progress=scaled,
                                         overwrite=replace_it)
    from ..study.sizes import by_statement

    labels = list(results)
    claims = []
    for first, per in by_statement({label: r["claims"] for label, r in results.items()}):
        r = {k: first[k] for k in ("key", "packing", "quote", "where")}
        r["by_size"] = {label: {k: c[k] for k in ("verdict", "reason", "figure_mean", "figure_lo", "figure_hi",
                                                  "threshold", "frequencies")} for label, c in per.items()}
        r["changed"] = len({v["verdict"] for v in r["by_size"].values()}) > 1 or len(per) < len(labels)
        claims.append(r)
    comparison = {"sizes": labels, "seeds": seeds, "seconds": time.time() - t0, "claims": claims,
                  "seconds_by_size": {label: r["seconds"] for label, r in results.items()},
                  "reports": {label: os.path.join(label, "report.html") for label in labels}}
    with open(os.path.join(out, "sizes_ensemble.json"), "w", encoding="utf-8") as fh:
        json.dump(comparison, fh, indent=1, default=float)
    comparison["report"] = _write_sizes_report(out, comparison)
    return comparison


def _write_sizes_report(out: str, comparison: dict) -> str:
    from ..study.pages import write_html
    from ..study.sizes import side_by_side_rows

    labels = comparison["sizes"]
    changed = sum(c["changed"] for c in comparison["claims"])
    parts = ["<h1>granmech: the ensemble's verdicts at several packing sizes</h1>",
             f"<p>Seeds {', '.join(map(str, comparison['seeds']))} at each size; "
             + "; ".join(f"<a href='{html.escape(comparison['reports'][label])}'>{html.escape(label)}</a> "
                         f"{comparison['seconds_by_size'][label]:.0f} s" for label in labels)
             + f". <b>{changed}</b> of {len(comparison['claims'])} statements change their ensemble verdict with "
             "the size (marked ≠).</p>",
             "<table class='claims'><tr><th class='changed'></th><th class='quote'>the paper says</th>"
             "<th class='packing'>packing</th>" + "".join(f"<th>{html.escape(label)}</th>" for label in labels)
             + "</tr>"]
    def cell(c, label):
        v = c["by_size"].get(label)
        if v is None:
            return None
        fig = (f"{v['figure_mean']:.3g} [{v['figure_lo']:.3g}, {v['figure_hi']:.3g}]; "
               if np.isfinite(v["figure_mean"]) else "")
        return v["verdict"], fig + v["reason"]

    parts += side_by_side_rows(comparison["claims"], labels, cell)
    parts.append("</table>")
    return write_html(os.path.join(out, "report.html"), "granmech: the ensemble at several sizes", parts)


# ---------------------------------------------------------------- at the paper's Z
#: How each packing's coordination number is spanned (benchmarks/README.md,
#: "Coordination number against the packing protocol" and "The study as an
#: ensemble"), the cases run at each value, the claims read at the paper's Z and the
#: case whose Z (Table 1's count, at the isotropic state of the run) is the abscissa:
#:
#: * C: friction during compaction (deg), Z over all particles 6.0 (0) to 4.6 (15),
#:   random at every angle, the paper's 5.16 inside;
#: * A, B bonded: the bonding pressure (a multiple of the confining pressure at which
#:   the bonded springs are compacted, i.e. the cement forms), Z 4.5 (x1) to 5.1 (x5),
#:   random; the run's confinement then unloads it to the paper's pressure.
PAPER_Z_PROTOCOLS = {
    "C": {"protocol": "compaction friction (deg)", "values": (0.0, 2.0, 5.0, 8.0, 15.0),
          "cases": (("C", "hertz-mindlin"), ("C", "bonded")), "z_case": "C-frictional",
          "claims": ("frictional_low_high_C", "table3_within_10pct", "bonded_within_10pct")},
    "A": {"protocol": "bonding pressure (x the confining pressure)", "values": (1.0, 2.0, 3.0, 5.0, 7.0),
          "cases": (("A", "bonded"),), "z_case": "A-bonded", "claims": ("bonded_within_10pct",)},
    "B": {"protocol": "bonding pressure (x the confining pressure)", "values": (1.0, 2.0, 3.0, 5.0, 7.0),
          "cases": (("B", "bonded"),), "z_case": "B-bonded", "claims": ("bonded_within_10pct",)},
}
#: why the frictional packings A and B are not in the Z study (benchmarks/bench_paper_z.py)
PAPER_Z_2D = ("No random packing of disks with the paper's frictional contacts reaches A's Z of 5.12 or B's 5.17: "
              "frictionless compaction gives Z 3.8-3.9 (4.02-4.04 without rattlers) whatever the size mix, a "
              "thousand times the confining pressure 4.6, friction during compaction less; only one-size disks "
              "without friction reach Z 5.38 (e 0.124, close to Table 1's A), and they are one hexagonal crystal. "
              "The frictional A and B claims are therefore judged at Z of about 4 only; their bonded networks "
              "are judged at the paper's Z through the bonding pressure.")


def _z_task(task: dict) -> dict:
    """One point of the Z study: one packing made by its protocol at ``task["value"]``,
    its cases by both methods (a Dask task)."""
    from ..study.reproduce import Case, reproduce

    t0 = time.time()
    spec = PAPER_Z_PROTOCOLS[task["packing"]]
    letter = task["packing"]
    try:
        summary = reproduce(task["out"], quick=task["quick"], particles=task["particles"], seed=task["seed"],
                            cases=tuple(Case(p, law) for p, law in spec["cases"]), engine=task["engine"],
                            compaction_friction={letter: task["value"]} if letter == "C" else None,
                            bonding_pressure={letter: task["value"]} if letter != "C" else None, beyond=False,
                            resume=task.get("resume", False), overwrite=task.get("overwrite", True))
    except Exception as exc:  # noqa: BLE001 -- one point's failure is recorded, the others go on
        raise_if_interrupt(exc)  # (Ctrl-C inside compiled code: not this case's failure)
        return {**task, "status": "failed", "error": f"{type(exc).__name__}: {exc}"[:300], "seconds": time.time() - t0}
    info = summary["packings"][spec["z_case"]]
    claims = {c["key"]: {k: c[k] for k in ("verdict", "figure", "threshold", "holds_above", "measured")}
              for c in summary["claims"] if c["key"] in spec["claims"]}
    return {**task, "status": "ok", "seconds": time.time() - t0, "z": info["coordination_number"],
            "z_mechanical": info["mechanical_coordination_number"], "void_ratio": info["void_ratio"],
            "flag": _flag(info), "claims": claims}


def read_at(z: list[float], y: list[float], z0: float) -> tuple[float, float]:
    """The least-squares line of ``y`` on ``z`` read at ``z0``: (value, half width of the
    95 % interval of the line there, sqrt(s^2 (1/n + (z0 - mean z)^2 / Sxx)) x 1.96)."""
    from ..uncertainty import Z95

    zs, ys = np.asarray(z, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(zs) & np.isfinite(ys)
    zs, ys = zs[ok], ys[ok]
    if zs.size < 3 or np.ptp(zs) == 0:
        return math.nan, math.nan
    dz = zs - zs.mean()
    sxx = float(dz @ dz)
    slope = float(dz @ (ys - ys.mean())) / sxx
    resid = ys - ys.mean() - slope * dz
    s2 = float(resid @ resid) / (zs.size - 2)
    value = float(ys.mean() + slope * (z0 - zs.mean()))
    return value, Z95 * math.sqrt(s2 * (1.0 / zs.size + (z0 - zs.mean()) ** 2 / sxx))


def _verdict_at(value: float, half: float, threshold: float, holds_above: bool) -> str:
    from ..study.claims.statements import FAILS, HOLDS, UNDETERMINED

    if not (np.isfinite(value) and np.isfinite(half)):
        return UNDETERMINED
    if value - half > threshold:
        return HOLDS if holds_above else FAILS
    if value + half < threshold:
        return FAILS if holds_above else HOLDS
    return UNDETERMINED


def _point_record(folder: str) -> str:
    """The record of one point of the Z study: ``<packing>/<value>/seed<k>.json``."""
    return os.path.normpath(folder) + ".json"


def paper_z(out: str, seeds: list[int], quick: bool = False, particles: int | None = None, engine: str = "auto",
            workers: int | None = None, scheduler: str | None = None, resume: bool = False, progress=None,
            packings=("C", "A", "B"), values: dict | None = None) -> dict:
    """The claims as functions of the coordination number, read at the paper's.

    For each packing of ``packings`` and each value of its protocol
    (:data:`PAPER_Z_PROTOCOLS`; ``values`` = {packing: values} replaces them) and
    seed, one study of its cases into ``out/<packing>/<value>/seed<k>/``; per claim the
    deciding figure against Z fitted by a line over every point and read at the
    paper's Z (Table 1) with its 95 % interval, and the verdict there: the side of the
    threshold that interval lies on (undetermined where it straddles it).  A point whose
    packing cannot be brought to equilibrium is reported and left out.  Returns the
    result (also ``out/paper_z.json``)."""
    from ..study.claims.statements import PAPER
    from ..runtime.folders import sub_flags

    say = progress or (lambda message, fraction=None: None)
    os.makedirs(out, exist_ok=True)
    tasks, points = [], []
    for letter in packings:
        for value in (values or {}).get(letter, PAPER_Z_PROTOCOLS[letter]["values"]):
            for seed in seeds:
                folder = os.path.join(out, letter, f"{value:g}", f"seed{seed}")
                record = _point_record(folder)  # (beside the point's study: not a file of the study's)
                if resume and os.path.exists(record):
                    with open(record, encoding="utf-8") as fh:
                        points.append(json.load(fh))
                    continue
                again, replace_it = sub_flags(folder, resume)
                tasks.append({"out": folder, "quick": quick, "particles": particles, "seed": seed, "engine": engine,
                              "packing": letter, "value": float(value), "resume": again, "overwrite": replace_it})
    if tasks:
        backend = _backend(workers, scheduler, out)
        for k, (_, result) in enumerate(backend.map_unordered(_z_task, tasks, lost_result), start=1):
            if result.get("status") == "lost":  # the worker died: not the point's failure, rerun it
                raise GranmechError(f"a task of the Z study did not come back ({result.get('error', '')}); rerun "
                                    "with --resume")
            os.makedirs(result["out"], exist_ok=True)
            with open(_point_record(result["out"]), "w", encoding="utf-8") as fh:
                json.dump(result, fh, indent=1, default=float)
            points.append(result)
            say(f"Z study: {result['packing']} at {result['value']:g}, seed {result['seed']}: "
                + (f"Z {result['z']:.2f}" if result["status"] == "ok" else "failed") + f"; {k} of {len(tasks)}",
                k / len(tasks))
    by_packing = {}
    for letter in packings:
        mine = [p for p in points if p["packing"] == letter]
        ok = [p for p in mine if p.get("status") == "ok"]
        z0 = PAPER["table1"][letter]["coordination_number"]
        zs = [p["z"] for p in ok]
        claims = []
        for key in PAPER_Z_PROTOCOLS[letter]["claims"]:
            ys = [p["claims"].get(key, {}).get("figure", math.nan) for p in ok]
            ref = next((p["claims"][key] for p in ok if key in p["claims"]), None)
            if ref is None:
                continue
            value, half = read_at(zs, ys, z0)
            threshold, holds_above = float(ref["threshold"]), bool(ref["holds_above"])
            claims.append({"key": key, "figures": ys, "value": value, "half_width": half, "threshold": threshold,
                           "holds_above": holds_above, "verdict": _verdict_at(value, half, threshold, holds_above),
                           "verdicts": [p["claims"].get(key, {}).get("verdict") for p in ok]})
        by_packing[letter] = {
            "paper_z": z0, "protocol": PAPER_Z_PROTOCOLS[letter]["protocol"], "z_case": PAPER_Z_PROTOCOLS[letter]["z_case"],
            "points": [{k: p[k] for k in ("value", "seed", "z", "z_mechanical", "void_ratio", "flag")} for p in ok],
            "failed": [{k: p.get(k) for k in ("value", "seed", "error")} for p in mine if p.get("status") != "ok"],
            "claims": claims, "z_range": [min(zs), max(zs)] if zs else [math.nan, math.nan]}
    result = {"seeds": list(seeds), "packings": by_packing, "two_d": PAPER_Z_2D}
    with open(os.path.join(out, "paper_z.json"), "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=1, default=float)
    result["figure"] = _z_figure(out, result)
    return result


def _z_figure(out: str, result: dict) -> str | None:
    """Each claim's deciding figure against Z, per packing, with the line and its value
    at the paper's Z."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(letter, r, c) for letter, r in result["packings"].items() for c in r["claims"]]
    if not panels:
        return None
    cols = min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    for ax, (letter, r, c) in zip(axes.ravel(), panels):
        zs = np.array([p["z"] for p in r["points"]])
        ys = np.array(c["figures"], dtype=float)
        ax.plot(zs, ys, "o", markersize=4)
        ok = np.isfinite(ys)
        if ok.sum() >= 2 and np.ptp(zs[ok]) > 0:
            grid = np.linspace(zs.min(), zs.max(), 50)
            ax.plot(grid, np.polyval(np.polyfit(zs[ok], ys[ok], 1), grid), color="C1", linewidth=1)
        ax.axhline(c["threshold"], color="0.4", linestyle="--", linewidth=0.8)
        ax.axvline(r["paper_z"], color="C3", linewidth=0.8)
        if np.isfinite(c["value"]):
            ax.errorbar([r["paper_z"]], [c["value"]], yerr=[c["half_width"]], color="C3", capsize=3)
        ax.set_xlabel(f"Z of {r['z_case']} (Table 1's count)", fontsize="small")
        ax.set_title(f"{letter}: {c['key']}\n{c['verdict']} at Z = {r['paper_z']:g}", fontsize="small")
    return _save_png(fig, out, "paper_z")


def _save_png(fig, out: str, name: str) -> str:
    """``out/figures/<name>.png`` of a finished figure (closed); returns its path."""
    import matplotlib.pyplot as plt

    title_lines = fig.get_suptitle().count("\n") + 1 if fig.get_suptitle() else 0
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - (0.1 + 0.22 * title_lines) / fig.get_figheight()))
    os.makedirs(os.path.join(out, "figures"), exist_ok=True)
    path = os.path.join(out, "figures", f"{name}.png")
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)
    return path


def paper_z_html(result: dict) -> str:
    """The report's section "At the paper's Z": per packing, one sentence per claim."""
    from ..study.pages import VERDICT_CLASS, embed

    parts = ["<h2>At the paper's Z</h2>",
             "<p>Each packing's coordination number is spanned by a declared protocol (docs/conventions.md, \"At "
             "the paper's Z\"); each claim's deciding figure is fitted by a line in Z over every packing and read "
             "at the paper's Z (Table 1) with the 95 % interval of the line: the verdict is the side of the "
             "threshold that interval lies on.</p>"]
    for letter, r in result["packings"].items():
        sentences = " ".join(
            f"At the paper's Z = {r['paper_z']:g}, <code>{html.escape(c['key'])}</code> "
            + {"holds": "holds", "does not hold": "does not hold"}.get(c["verdict"], "is undetermined")
            + f" (deciding figure {c['value']:.3g} ± {c['half_width']:.2g} against {c['threshold']:.3g})."
            for c in r["claims"]) or "No point of this packing reached equilibrium."
        lo, hi = r["z_range"]
        inside = lo <= r["paper_z"] <= hi
        claims = "".join(
            f"<tr><td><code>{html.escape(c['key'])}</code></td><td>{c['value']:.3g} ± {c['half_width']:.2g}</td>"
            f"<td>{'>' if c['holds_above'] else '<'} {c['threshold']:.3g}</td>"
            f"<td class='verdict {VERDICT_CLASS.get(c['verdict'], '')}'>{html.escape(c['verdict'])}</td></tr>"
            for c in r["claims"])
        rows = "".join(
            f"<tr><td>{p['value']:g}</td><td>{p['seed']}</td><td>{p['z']:.3f}</td><td>{p['z_mechanical']:.3f}</td>"
            f"<td>{p['void_ratio']:.3f}</td><td>{html.escape(p['flag'] or 'random')}</td></tr>"
            for p in sorted(r["points"], key=lambda p: (p["value"], p["seed"])))
        parts += [f"<h3>Packing {letter}: {html.escape(r['protocol'])}</h3>",
                  f"<p><b>{sentences}</b> Z spanned: {lo:.2f} to {hi:.2f}"
                  + ("" if inside else " — the paper's Z lies outside: the line is extrapolated") + ".</p>",
                  f"<table><tr><th>claim</th><th>deciding figure at the paper's Z</th><th>holds</th><th>verdict</th>"
                  f"</tr>{claims}</table>",
                  f"<table><tr><th>{html.escape(r['protocol'])}</th><th>seed</th><th>Z</th><th>Z without rattlers"
                  f"</th><th>void ratio</th><th>order</th></tr>{rows}</table>"]
        if r["failed"]:
            parts.append("<p>Left out (no equilibrium): " + "; ".join(
                f"{p['value']:g}, seed {p['seed']}: {html.escape(str(p['error']))}" for p in r["failed"]) + "</p>")
    parts.append(f"<p><b>Packings A and B with frictional contacts.</b> {html.escape(result['two_d'])}</p>")
    if result.get("figure"):
        parts.append(embed(result["figure"]))
    return "".join(parts)


def _flag(info: dict) -> str | None:
    from ..order import crystalline_flag

    return crystalline_flag(info.get("order") or {})


def _write_tables(out: str, result: dict) -> None:
    """ensemble.csv; a missing value (a seed without the statement, no deciding figure)
    is an empty cell (:mod:`granmech.runtime.csvfiles`)."""
    from ..runtime.csvfiles import write_rows

    seeds = result["seeds"]
    write_rows(os.path.join(out, "ensemble.csv"),
               ["key", "packing", "ensemble_verdict", "reason", "figure_mean", "figure_ci95_low", "figure_ci95_high",
                "threshold", "holds_above"] + [f"verdict_seed{s}" for s in seeds] + [f"figure_seed{s}" for s in seeds],
               ([c["key"], c["packing"], c["verdict"], c["reason"], c["figure_mean"], c["figure_lo"], c["figure_hi"],
                 c["threshold"], c["holds_above"]] + [c["verdicts"].get(s) for s in seeds]
                + [c["figures"].get(s) for s in seeds] for c in result["claims"]))


def _figure(out: str, result: dict) -> str | None:
    """Each statement's deciding figure per seed against its threshold (one panel each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [c for c in result["claims"] if np.isfinite(c["threshold"])
            and any(np.isfinite(v) for v in c["figures"].values())]
    if not rows:
        return None
    cols = 3
    nrows = math.ceil(len(rows) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.4 * nrows), squeeze=False)
    colours = {"holds": "#2e7d32", "partly": "#b58900", "does not hold": "#c62828", "undetermined": "#6c5200",
               "not tested": "#777777", "packing difference": "#1c3d5a"}
    for ax, c in zip(axes.ravel(), rows):
        seeds = list(c["figures"])
        ys = [c["figures"][s] for s in seeds]
        ax.scatter(range(len(seeds)), ys, c=[colours.get(c["verdicts"][s], "k") for s in seeds], s=18, zorder=3)
        ax.axhline(c["threshold"], color="0.4", linestyle="--", linewidth=0.8)
        if np.isfinite(c["figure_lo"]):
            ax.axhspan(c["figure_lo"], c["figure_hi"], color="C0", alpha=0.15)
        ax.set_xticks(range(len(seeds)), [str(s) for s in seeds], fontsize="small")
        ax.set_title(f"{c['key']}\n{c['packing']}: {c['verdict']}", fontsize="small")
        ax.tick_params(labelsize="small")
    for ax in axes.ravel()[len(rows):]:
        ax.axis("off")
    fig.suptitle("Deciding figure per seed (colour: the seed's verdict; dashed: threshold;\nband: 95 % interval of "
                 "the mean over seeds)", fontsize="medium")
    return _save_png(fig, out, "ensemble")


def _write_report(out: str, result: dict, figure: str | None) -> str:
    from ..study.claims.statements import PACKING_DIFFERENCE
    from ..study.pages import VERDICT_CLASS, embed, quote_cells, write_html

    seeds = result["seeds"]
    counts: dict[str, int] = {}
    for c in result["claims"]:
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    z = result["coordination_numbers"]
    zrows = "".join(
        f"<tr><td>{html.escape(name)}</td>" + "".join(f"<td>{z[s][name]:.3f}</td>" for s in seeds) + "</tr>"
        for name in next(iter(z.values())))
    crystalline = result["crystalline"]
    parts = [
        "<h1>granmech: the paper's claims over an ensemble of packings</h1>",
        f"<p>{html.escape(result['mode'])} studies, seeds {', '.join(map(str, seeds))}, "
        f"{result['seconds']:.0f} s, granmech {html.escape(result['version'])}, {html.escape(result['date'])}; "
        "each seed's own report: " + ", ".join(f"<a href='seed{s}/report.html'>seed {s}</a>" for s in seeds) + ".</p>",
        f"<p><b>Ensemble rule.</b> A statement holds when at least {AGREEMENT:.0%} of the seeds hold and the 95 % "
        "interval of its deciding figure over the seeds lies on the holding side of its threshold; it does not hold "
        f"when at least {AGREEMENT:.0%} do not and the interval lies on the other side; {AGREEMENT:.0%} agreement on "
        "another verdict gives that verdict; anything else is <i>undetermined</i>, and the reason names what keeps "
        "it so. Within each seed a verdict is already judged against its bootstrap noise "
        "(docs/conventions.md, \"Verdicts are measurements\").</p>",
        "<p class='counts'>" + " ".join(f"<span class='{VERDICT_CLASS.get(v, '')}'>{n} {html.escape(v)}</span>"
                                        for v, n in sorted(counts.items())) + "</p>",
    ]
    if crystalline:
        parts.append("<p class='v-fails'><b>Partly crystalline packings</b> (order.crystalline_flag): "
                     + "; ".join(f"seed {s}: {html.escape(', '.join(n))}" for s, n in crystalline.items())
                     + ". Their verdicts describe an ordered packing.</p>")
    parts.append("<h2>Coordination number of each packing (Table 1's count; the paper: A 5.12, B 5.17, C 5.16)"
                 "</h2><table><tr><th>case</th>" + "".join(f"<th>seed {s}</th>" for s in seeds) + f"</tr>{zrows}"
                 "</table>")
    parts.append("<h2>Each statement over the seeds</h2><table class='claims'><tr><th class='verdict'>ensemble"
                 "</th><th class='quote'>the paper says</th><th class='packing'>packing</th><th>seeds</th>"
                 "<th>deciding figure: mean [95 %] (threshold)</th><th class='rule'>reason</th></tr>")
    for c in result["claims"]:
        cells = " ".join(f"<span class='{VERDICT_CLASS.get(c['verdicts'][s], '')}' title='seed {s}'>"
                         f"{html.escape(c['verdicts'][s][:4])}</span>" for s in seeds)
        fig_text = "—"
        if np.isfinite(c["figure_mean"]):
            fig_text = f"{c['figure_mean']:.3g} [{c['figure_lo']:.3g}, {c['figure_hi']:.3g}]"
            if c["verdict"] == PACKING_DIFFERENCE:
                fig_text += f" (the paper: {c['threshold']:.3g})"
            elif np.isfinite(c["threshold"]):
                fig_text += f" ({'>' if c['holds_above'] else '<'} {c['threshold']:.3g} holds)"
        parts.append(f"<tr><td class='verdict {VERDICT_CLASS.get(c['verdict'], '')}'>{html.escape(c['verdict'])}"
                     f"</td>{quote_cells(c)}<td>{cells}</td><td>{html.escape(fig_text)}</td>"
                     f"<td class='rule'>{html.escape(c['reason'])}</td></tr>")
    parts.append("</table>")
    if figure:
        parts.append("<h2>Deciding figures per seed</h2>" + embed(figure))
    if result.get("paper_z"):
        parts.append(paper_z_html(result["paper_z"]))
    else:
        parts.append("<h2>At the paper's Z</h2><p>Not run (<code>--paper-z</code>). " + html.escape(PAPER_Z_2D)
                     + "</p>")
    return write_html(os.path.join(out, "report.html"), "granmech: the claims over seeds", parts)


__all__ = ["AGREEMENT", "PAPER_Z_PROTOCOLS", "ensemble_verdict", "paper_z", "parse_seeds", "read_at", "reproduce_seeds",
           "reproduce_seeds_sizes", "summarize"]
