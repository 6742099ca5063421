"""Ensembles: a grid of packings x seeds, their Table 1 quantities and moduli, with error bars.

``granmech sweep SWEEP.toml`` runs every case of a sweep file -- one packing generated
(or read), its Table 1 quantities (:func:`granmech.study.report_info.packing_info`), its
moduli by the chosen methods and, optionally, a loading path -- as one task each on
``dask.distributed``, then writes one row per case and, per grid point, the mean, the
sample standard deviation and the Student-t 95 % confidence interval over the seeds.
The file format and the outputs are described in ``docs/sweep.md``;
:func:`describe_sweep_schema` writes its key tables from the declarations below.

The parts, each usable alone:

* :func:`load_sweep` / :func:`sweep_from_dict` -- check a sweep file and resolve every
  case's full configuration (a JSON-able dict) before anything runs;
* :func:`run_case` -- the task: a pure function of one case's configuration that never
  raises (a failure is returned as data with its one-line message);
* the backends of :mod:`granmech.runtime.backends`: :class:`SerialBackend` (in this
  process, one case after another) and :class:`DaskBackend` (a ``LocalCluster`` of
  processes, or a scheduler's address), each with one method ``map_unordered(fn, tasks,
  lost)``; Dask is imported only inside the latter;
* :func:`run_sweep` -- the bookkeeping: one JSON file per finished case, written
  atomically (the commit point; ``resume`` skips it), then the tables and figures
  rebuilt from those files;
* :func:`mean_ci95`, :func:`summarize`, :func:`fit_power_law` -- the statistics.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import re
import time
from dataclasses import dataclass

from ..runs.config import SCHEMA as RUN_SCHEMA
from ..runs.schema import REQUIRED, Key, show_value
from ..runtime.csvfiles import write_rows
from ..errors import GranmechError
from ..runtime.locking import folder_lock
from ..runtime.progress import clock
from .sweep_file import BASE_KEYS, OUTPUT_KEYS, Sweep
from ..runtime.backends import SerialBackend
from .tasks import lost_result, run_case
from .statistics import _is_number, fit_power_law, summarize


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did: ``total`` cases, ``computed`` this time, ``skipped``
    (finished before), ``failed`` (recorded as errors), the ``seconds`` it took and the
    files it wrote."""

    total: int
    computed: int
    skipped: int
    failed: int
    seconds: float
    files: tuple
    first_error: str = ""


def _atomic_json(path: str, value) -> None:
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(value, fh, indent=1, default=str)  # (default: a TOML date of sweep.json)
    os.replace(tmp, path)


def _read_records(cases_dir: str) -> dict:
    """{case id: record} of the case files in ``cases_dir`` (temporary files ignored)."""
    records = {}
    if not os.path.isdir(cases_dir):
        return records
    for name in sorted(os.listdir(cases_dir)):
        if not (name.startswith("case-") and name.endswith(".json")):
            continue
        path = os.path.join(cases_dir, name)
        try:
            with open(path, encoding="utf-8") as fh:
                records[name[:-5]] = json.load(fh)
        except ValueError:
            raise GranmechError(f"{os.path.normpath(path)} is damaged (not valid JSON): delete it and resume (the "
                                "case is computed again)") from None
    return records


def _changed(stored: dict, new: dict, prefix: str = "") -> list[str]:
    if not (isinstance(stored, dict) and isinstance(new, dict)):
        return [prefix.rstrip(".") or "config"] if stored != new else []
    out = []
    for key in sorted(set(stored) | set(new), key=str):
        out += _changed(stored.get(key), new.get(key), f"{prefix}{key}.")
    return out


def _check_resume(sweep: Sweep, records: dict) -> None:
    """Refuse a resume that would keep a finished case computed with another configuration."""
    for case in sweep.cases:
        record = records.get(case.id)
        if record is None or record.get("config") == case.config:
            continue
        point = ", ".join(f"{k} = {show_value(v)}" for k, v in case.coordinates.items()) or "the only case"
        keys = ", ".join(_changed(record.get("config"), case.config)[:4])
        raise GranmechError(f"--resume: the sweep file changed the configuration of a finished case ({point}) in "
                            f"{keys}; restore it, or give [output] another folder to start afresh")


def _done(record: dict | None) -> bool:
    return record is not None and record.get("status") in ("ok", "error")


def run_sweep(sweep: Sweep, backend=None, resume: bool = False, progress=None) -> SweepOutcome:
    """Run every case of ``sweep`` not finished yet; write the case files, the tables
    and the figures into ``sweep.folder``.

    Parameters
    ----------
    sweep : Sweep
    backend : SerialBackend or DaskBackend, optional
        Where the tasks run (default: this process, one case after another).
    resume : bool
        Skip the cases whose result is in ``folder/cases/`` (those whose task did not
        come back run again); without it, a folder that holds case files is refused.
    progress : callable, optional
        ``progress(message, fraction)`` after each case: cases done/total, failures,
        elapsed time and the estimated time left.

    Raises
    ------
    GranmechError
        A folder with a sweep in it and no ``resume``, or a resume whose sweep file
        changes a finished case's configuration, or a folder another process works in
        (:func:`granmech.runtime.locking.folder_lock`).
    """
    if os.path.exists(sweep.folder) and not os.path.isdir(sweep.folder):
        raise GranmechError(f"output.folder {os.path.normpath(sweep.folder)} is a file, not a folder")
    with folder_lock(sweep.folder, "sweep"):
        return _run_sweep(sweep, backend, resume, progress)


def _run_sweep(sweep: Sweep, backend, resume: bool, progress) -> SweepOutcome:
    """:func:`run_sweep`, with the sweep folder locked."""
    backend = backend or SerialBackend()
    t0 = time.perf_counter()
    cases_dir = os.path.join(sweep.folder, "cases")
    records = _read_records(cases_dir)
    if records and not resume:
        raise GranmechError(f"{os.path.normpath(sweep.folder)} holds a sweep already ({len(records)} case files): "
                            "add --resume to continue it, or give [output] another folder")
    if resume:
        _check_resume(sweep, records)
    try:
        os.makedirs(cases_dir, exist_ok=True)
        _atomic_json(os.path.join(sweep.folder, "sweep.json"), sweep.source)
    except OSError as exc:
        raise GranmechError(f"cannot write the sweep folder {os.path.normpath(sweep.folder)}: "
                            f"{exc.strerror or exc}") from None
    todo = [case for case in sweep.cases if not _done(records.get(case.id))]
    skipped = len(sweep.cases) - len(todo)
    failed = sum(1 for c in sweep.cases if records.get(c.id, {}).get("status") == "error")
    total, computed = len(sweep.cases), 0
    try:
        for index, result in backend.map_unordered(run_case, [case.task for case in todo], lost_result):
            case = todo[index]
            record = {"case": case.id, "coordinates": case.coordinates, "config": case.config, **result}
            _atomic_json(os.path.join(cases_dir, f"{case.id}.json"), record)
            records[case.id] = record
            computed += 1
            failed += result["status"] != "ok"
            if progress is not None:
                elapsed = time.perf_counter() - t0
                eta = elapsed / computed * (len(todo) - computed)
                progress(f"sweep: {skipped + computed}/{total} cases done, {failed} failed, elapsed "
                         f"{clock(elapsed)}, ETA {clock(eta)}", (skipped + computed) / max(total, 1))
    finally:
        files = write_outputs(sweep, records)
    errors = [records[c.id]["error"] for c in sweep.cases if records.get(c.id, {}).get("status") not in (None, "ok")]
    return SweepOutcome(total, computed, skipped, len(errors), time.perf_counter() - t0, tuple(files),
                        errors[0] if errors else "")


def result_rows(sweep: Sweep, records: dict) -> list[dict]:
    """results.csv's rows, in the sweep's case order (cases without a record left out):
    the grid keys, ``seed`` (of generated packings), ``status``, ``error``, the values, ``wall_s``, ``version``,
    ``case`` and ``config`` (JSON)."""
    rows = []
    for case in sweep.cases:
        record = records.get(case.id)
        if record is None:
            continue
        row = {k: case.coordinates[k] for k in sweep.grid_keys}
        if sweep.seeded:
            row["seed"] = case.coordinates.get("seed")
        row.update(status=record["status"], error=record["error"])
        row.update(record["values"])
        row.update(wall_s=record["wall_s"], version=record["version"], case=case.id,
                   config=json.dumps(case.config, sort_keys=True))
        rows.append(row)
    return rows


def _columns(rows: list[dict], tail=("wall_s", "version", "case", "config")) -> list[str]:
    """Every column of the rows, in first-seen order, the ``tail`` columns last."""
    seen = {}
    for row in rows:
        for key in row:
            if key not in tail:
                seen.setdefault(key, None)
    return [*seen, *tail] if rows else []


def _write_csv(path: str, rows: list[dict], columns: list[str]) -> None:
    """``rows`` (dicts) as a CSV table of ``columns``, written atomically; a missing
    value (a key absent, None or NaN) is an empty cell (:mod:`granmech.runtime.csvfiles`)."""
    write_rows(path, columns, ([row.get(c) for c in columns] for row in rows), atomic=True)


def _write_parquet(path: str, rows: list[dict], columns: list[str]) -> bool:
    """results.parquet, when pyarrow is importable (numbers typed, text as strings)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    table = {}
    for column in columns:
        values = [row.get(column) for row in rows]
        present = [v for v in values if v is not None]
        if present and all(_is_number(v) for v in present):
            kind = pa.int64() if all(isinstance(v, numbers.Integral) for v in present) else pa.float64()
        elif present and all(isinstance(v, bool) for v in present):
            kind = pa.bool_()
        else:
            kind, values = pa.string(), [None if v is None else str(v) for v in values]
        table[column] = pa.array(values, type=kind)
    tmp = f"{path}.{os.getpid()}.tmp"
    pq.write_table(pa.table(table), tmp)
    os.replace(tmp, path)
    return True


def write_outputs(sweep: Sweep, records: dict) -> list[str]:
    """Rebuild results.csv (and .parquet), summary.csv, the figures and fits from the
    case records; returns the paths written."""
    rows = result_rows(sweep, records)
    written = []
    if not rows:
        return written
    columns = _columns(rows)
    path = os.path.join(sweep.folder, "results.csv")
    _write_csv(path, rows, columns)
    written.append(path)
    if _write_parquet(os.path.join(sweep.folder, "results.parquet"), rows, columns):
        written.append(os.path.join(sweep.folder, "results.parquet"))
    summary = summarize(rows, sweep.grid_keys)
    path = os.path.join(sweep.folder, "summary.csv")
    _write_csv(path, summary, _columns(summary, tail=()))
    written.append(path)
    if sweep.plots:
        written += write_figures(sweep, rows, summary)
    return written


def _series(sweep: Sweep) -> list[str]:
    """The grid keys that split a figure into series (all but x)."""
    return [k for k in sweep.grid_keys if k != sweep.x]


def _fits(sweep: Sweep, rows: list[dict]) -> list[dict]:
    ok = [r for r in rows if r["status"] == "ok"]
    split = _series(sweep)
    out = []
    for figure in sweep.plots:
        for measure in figure:
            groups: dict = {}
            for r in ok:
                groups.setdefault(tuple(r[k] for k in split), []).append(r)
            for label, members in groups.items():
                fit = fit_power_law([r[sweep.x] for r in members], [r.get(measure, math.nan) for r in members])
                out.append({"measure": measure, "series": ", ".join(f"{k} = {v}" for k, v in zip(split, label)),
                            **fit})
    return out


def _slug(names) -> str:
    return "__".join(re.sub(r"[^A-Za-z0-9_.-]+", "_", n.replace("/", "_over_")) for n in names)


def _unit(measure: str) -> str:
    name = measure.rsplit(":", 1)[-1]
    if measure.count(":") == 1 and name[:2] in ("E_", "G_") or name in ("K", "G"):
        return " (Pa)"
    return {"mean_stress": " (Pa)", "area_or_volume": " (m^2 or m^3)", "wall_s": " (s)"}.get(name, "")


def write_figures(sweep: Sweep, rows: list[dict], summary: list[dict]) -> list[str]:
    """One PNG per ``output.plot`` entry: the grid points' means with 95 % error bars
    against ``output.x``, the fitted power laws and the reference one; fits.csv and
    fits.json with ``output.fit``."""
    import numpy as np
    from matplotlib.figure import Figure  # (saved by the Agg canvas, without pyplot: no global state)

    fits = _fits(sweep, rows) if sweep.fit else []
    written = []
    folder = os.path.join(sweep.folder, "figures")
    os.makedirs(folder, exist_ok=True)
    split = _series(sweep)
    parts = sweep.x.split(".")
    x_key = RUN_SCHEMA[parts[1]][parts[2]] if parts[0] == "run" else BASE_KEYS[sweep.x]
    numeric = all(_is_number(s[sweep.x]) for s in summary)
    categories = list(dict.fromkeys(s[sweep.x] for s in summary))
    for figure in sweep.plots:
        fig = Figure(figsize=(6.4, 4.6))
        ax = fig.subplots()
        first = None
        for measure in figure:
            groups: dict = {}
            for s in summary:
                groups.setdefault(tuple(s[k] for k in split), []).append(s)
            for label, members in groups.items():
                pts = [(s[sweep.x], s.get(f"{measure}:mean", math.nan), s.get(f"{measure}:ci95_low", math.nan),
                        s.get(f"{measure}:ci95_high", math.nan)) for s in members if s["count"]]
                pts = [p for p in pts if math.isfinite(p[1])]
                if not pts:
                    continue
                xs = [p[0] if numeric else categories.index(p[0]) for p in pts]
                ys = [p[1] for p in pts]
                err = [[p[1] - p[2] if math.isfinite(p[2]) else 0.0 for p in pts],
                       [p[3] - p[1] if math.isfinite(p[3]) else 0.0 for p in pts]]
                name = measure + (f" ({', '.join(f'{k} = {v}' for k, v in zip(split, label))})" if split else "")
                line = ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, linestyle="none", label=name)
                first = first or (xs[0], ys[0])
                fit = next((f for f in fits if f["measure"] == measure
                            and f["series"] == ", ".join(f"{k} = {v}" for k, v in zip(split, label))), None)
                if fit is not None and math.isfinite(fit["exponent"]):
                    grid = np.geomspace(min(xs), max(xs), 50)
                    ax.plot(grid, fit["prefactor"] * grid ** fit["exponent"], "--",
                            color=line.lines[0].get_color(),
                            label=f"{name}: fitted exponent {fit['exponent']:.3f} [{fit['ci95_low']:.3f}, "
                                  f"{fit['ci95_high']:.3f}]")
        if sweep.reference_exponent is not None and first is not None and numeric:
            xs = sorted(s[sweep.x] for s in summary)
            grid = np.geomspace(xs[0], xs[-1], 50) if sweep.log_x else np.linspace(xs[0], xs[-1], 50)
            e = sweep.reference_exponent
            ax.plot(grid, first[1] * (grid / first[0]) ** e, ":", color="0.3",
                    label=sweep.reference_label or f"reference: x^{e:.4g}")
        ax.set_xscale("log" if sweep.log_x else "linear")
        ax.set_yscale("log" if sweep.log_y else "linear")
        if not numeric:
            ax.set_xticks(range(len(categories)), [str(c) for c in categories])
        ax.set_xlabel(sweep.x + (f" ({x_key.unit})" if x_key.unit else ""))
        ax.set_ylabel(", ".join(figure) + _unit(figure[0]))
        ax.set_title("mean and 95 % confidence interval over the seeds", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(folder, _slug(figure) + ".png")
        fig.savefig(path, dpi=120)
        written.append(path)
    if sweep.fit:
        path = os.path.join(sweep.folder, "fits.csv")
        _write_csv(path, fits, ["measure", "series", "exponent", "ci95_low", "ci95_high", "prefactor", "n"])
        _atomic_json(os.path.join(sweep.folder, "fits.json"), fits)
        written += [path, os.path.join(sweep.folder, "fits.json")]
    return written


def describe_sweep_schema() -> str:
    """The keys of ``[base]`` and ``[output]`` as Markdown tables (docs/sweep.md)."""
    def allowed(key: Key) -> str:
        if key.kind in ("choice", "methods"):
            return ", ".join(f'"{c}"' for c in key.choices)
        if key.range is not None:
            return str(key.range)
        return {"boolean": "true, false", "measures": "column names", "grid key": "a swept key"}.get(
            key.kind, "non-empty")

    def default(key: Key) -> str:
        if key.default is REQUIRED:
            return "required"
        if key.default is None or key.default == ():
            return "—"
        return show_value(list(key.default) if isinstance(key.default, tuple) else key.default)

    kinds = {"choice": "string", "path": "string", "methods": "list of strings", "grid key": "string",
             "label": "string", "measures": "list of strings (or of lists)"}
    lines = []
    for title, keys in (("[base]", BASE_KEYS), ("[output]", OUTPUT_KEYS)):
        lines += [f"Keys of `{title}`:", "", "| key | type | range | unit | default | description |",
                  "|---|---|---|---|---|---|"]
        for key in keys.values():
            doc = (f"({key.law} law) " if key.law else "") + key.doc
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in (
                f"`{key.name}`", kinds.get(key.kind, key.kind), allowed(key), key.unit or "—", default(key),
                doc)) + " |")
        lines.append("")
    return "\n".join(lines)
