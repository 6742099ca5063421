"""Any increment of a run, recomputed exactly from the checkpoint before it
(:func:`materialize`: the same code as ``--resume``, each replayed increment checked
against its history row), the solver and path rebuilt from ``config.json``.
"""

from __future__ import annotations

import csv
import os
from dataclasses import replace

from .config import make_run_solver
from ..errors import RunError, require
from ..laws import RotationalSprings, make_law
from .loading import CompressionPath, DriverState, run_path
from ..mechanics.system import Increment
from ..runtime.threads import environment, environment_differences, one_blas_thread
from .folder import csv_text, increment_path, read_json, record_row, save_state, increment_files, load_state


# ---------------------------------------------------------------- materialise
@one_blas_thread()
def materialize(mdir: str, index: int) -> str:
    """The increment file of ``index``, recomputed from the checkpoint before it if the
    run did not keep it; returns its path.

    The replay is the resume: the driver state and system state of the checkpoint,
    the run's ``config.json`` and the stop criteria in force (``segments.json``), run
    to ``index``.  The recomputed increment must equal its history row, bit for bit;
    otherwise :class:`~granmech.errors.RunError`, which names what differs between the
    environment the segment records and this one (BLAS threads, versions), if
    anything does.  The file is then kept.
    """
    path = increment_path(mdir, index)
    if os.path.exists(path):
        return path
    files = [k for k in increment_files(mdir) if k < index]
    require(bool(files), f"{mdir}: no increment file before {index} to recompute it from")
    rows = {int(r["increment"]): r for r in history_rows(mdir)}
    require(index in rows, f"{mdir}: the run has no increment {index}")
    found = {}

    def keep(ss_k, rec, ds_k):
        if ds_k.index == index:
            found["state"] = (ss_k, rec, ds_k)

    start, segment = replay_increments(mdir, files[-1], index, keep)
    if "state" not in found:
        raise RunError(f"{mdir}: recomputing increment {index} from {start} did not reach it")
    ss_k, rec, ds_k = found["state"]
    check_replayed(mdir, index, start, segment, ds_k, rec, rows[index])
    save_state(path, ss_k, ds_k, rec)
    return path


def replay_increments(mdir: str, start: int, index: int, on_increment) -> tuple[int, dict]:
    """Run a method again from its increment file ``start`` to increment ``index``,
    calling ``on_increment(ss, rec, ds)`` for each, as the run did: its
    ``config.json``, and the stop criteria of the segment ``start`` lies in (a segment
    starts at an increment file, so ``start`` .. ``index`` between two files lies in
    one).  Returns ``(start, segment)``."""
    run_dir, method = os.path.split(os.path.normpath(mdir))
    solver, path_cfg = solver_and_path(read_json(os.path.join(run_dir, "config.json")), method)
    segments = read_json(os.path.join(mdir, "segments.json"))
    segment = [s for s in segments if s["start"] <= start][-1]
    path_cfg = replace(path_cfg, **{**segment["stop"], "max_increments": index})
    ss, ds = load_state(increment_path(mdir, start))
    run_path(solver, ss, path_cfg, ds, on_increment=on_increment)
    return start, segment


def check_replayed(mdir: str, index: int, start: int, segment: dict, ds_k: DriverState, rec: Increment,
                    stored: dict) -> None:
    """Refuse a replayed increment that differs from what the run recorded of it
    (``stored``: its history row, or the row its increment file keeps), naming what
    differs between the environment the segment records and this one, if anything."""
    row = {"increment": str(ds_k.index), "phase": ds_k.phase,
           **{k: csv_text(v) for k, v in record_row(rec).items()}}
    differ = [k for k, v in row.items() if csv_text(stored.get(k)) != v]
    if not differ:
        return
    head = (f"{mdir}: increment {index} recomputed from {start} differs from the run's record of it in "
            f"{', '.join(differ[:4])}{', ...' if len(differ) > 4 else ''}")
    if "environment" not in segment:
        raise RunError(f"{head}; the run folder was changed or comes from another version (it records "
                       "no environment to compare)")
    changed = environment_differences(segment["environment"], environment())
    if changed:
        raise RunError(f"{head}: the run computed it with {'; '.join(changed)}, and a replay is bit for bit "
                       "only in the run's environment")
    raise RunError(f"{head}, in the environment the run records (BLAS threads, versions): the run folder "
                   "was changed, or granmech's code was")


def solver_and_path(stored: dict, method: str):
    """The solver and path of a method from a run's ``config.json`` (no packing needed)."""
    law_cfg = dict(stored.get("law", {}))
    law = make_law(law_cfg.pop("name"), **law_cfg)
    rot = stored.get("rotational", {})
    springs = RotationalSprings(float(rot.get("torsional", 0.0)), float(rot.get("rolling", 0.0)))
    # (a run folder written before solver.inertial_number existed ran at 1e-4)
    solver = make_run_solver({"inertial_number": 1e-4, **stored.get("solver", {})}, law, method, springs)
    return solver, CompressionPath(**{k: (float(v) if v in ("inf", "-inf") else v)
                                      for k, v in stored["loading"].items()})


def history_rows(mdir: str) -> list[dict]:
    with open(os.path.join(mdir, "history.csv"), newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
