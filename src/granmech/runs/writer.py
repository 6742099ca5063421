"""The writer of a method's outputs as its path runs: the history row of every increment
(appended and flushed), its state file where it is kept, the VTK frame, and on a resume
the repair of what a kill left behind (history rows rebuilt from the state files,
strays removed, the VTK series made whole).
"""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from ..contacts import ContactSet
from ..errors import RunError
from ..laws.base import ContactState
from .loading import DriverState
from ..mechanics.assembly import particle_stress
from ..mechanics.system import Increment, SystemState
from .folder import (active_keys, csv_text, increment_path, read_json, record_row, save_state, stored_row,
                     contact_fractions, increment_files, is_checkpoint, load_state)
from .replay import check_replayed, replay_increments


class Writer:
    """Writes each finished increment: VTK frame, state file (the commit), history row.

    On creation it repairs the method folder after an interruption at any moment:
    history rows past the last increment file are dropped (a torn last line too), a
    row the last file holds but the history lacks is appended, VTK frames past it are
    removed, its missing frame is written, and the ``.pvd`` series rebuilt.
    """

    def __init__(self, mdir: str, vtk: bool, every: int, friction_coefficient: float | None = None,
                 progress=None):
        self.mdir = mdir
        self.mu = friction_coefficient
        self.hist = os.path.join(mdir, "history.csv")
        self.vtk = vtk
        self.every = every
        self.fh = None
        self.writer = None
        self.previous = None  # the file this session wrote last (deleted if no checkpoint)
        files = increment_files(mdir)
        self.start = active_keys(*_contacts_of(increment_path(mdir, 0)))
        last = files[-1]
        if last > 0:
            self._repair_history(files, progress)
            self._remove_strays(files)
        if vtk:
            self._repair_vtk(last)

    def row(self, ss: SystemState, rec: Increment, ds: DriverState) -> dict:
        """The history row of an increment."""
        return {"increment": ds.index, "phase": ds.phase, **record_row(rec),
                **contact_fractions(self.start, ss, self.mu)}

    # ------------------------------------------------------------ repair
    def _repair_history(self, files: list[int], progress=None) -> None:
        """Make the history hold exactly one row for every increment 1 .. the last file.

        Kept: the rows that parse, are finite, and -- where the increment has a file --
        equal the row the file records.  Dropped: rows past the last file (their
        increments are computed again), a torn last line, duplicates.  Every increment
        without a kept row (a history cut short, a row edited by hand) is computed again
        from the increment file before it (:func:`replay_increments`, the resume's own code), and
        each replay is checked against the row of the file it reaches, bit for bit;
        a replay that differs stops the resume (:class:`~granmech.errors.RunError`)."""
        last = files[-1]
        ss, _ = load_state(increment_path(self.mdir, last))
        header = list({**stored_row(increment_path(self.mdir, last)), **contact_fractions(self.start, ss, self.mu)})
        rows = []
        if os.path.exists(self.hist):
            with open(self.hist, newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
        if rows and rows[0] and rows[0][0] == "increment":
            self._check_header(rows[0], header)
        numeric = [k for k, name in enumerate(header) if name not in ("phase", "message", "converged")]
        kept = {}
        for r in rows[1:]:
            if len(r) != len(header) or not r[0].isdigit() or not 1 <= int(r[0]) <= last:
                continue
            try:
                if not all(math.isfinite(float(r[k])) for k in numeric):
                    continue
            except ValueError:
                continue
            kept.setdefault(int(r[0]), r)
        for index in files[1:]:  # (an increment with a file: its row is the file's record)
            path = increment_path(self.mdir, index)
            stored = stored_row(path)
            recorded = dict(zip(header, kept[index])) if index in kept else None
            if recorded is None or any(csv_text(stored[k]) != recorded[k] for k in stored):
                ss_k, _ = load_state(path)
                row = {**stored, **contact_fractions(self.start, ss_k, self.mu)}
                kept[index] = [csv_text(row[k]) for k in header]
        missing = [k for k in range(1, last + 1) if k not in kept]
        if missing:
            self._rebuild_rows(files, missing, header, kept, progress)
        tmp = self.hist + ".tmp"
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            csv.writer(fh).writerows([header] + [kept[k] for k in range(1, last + 1)])
        os.replace(tmp, self.hist)

    def _rebuild_rows(self, files: list[int], missing: list[int], header: list, kept: dict, progress) -> None:
        """The rows of ``missing`` increments, computed again from the files before them."""
        if progress is not None:
            progress(f"the history lacks {len(missing)} rows ({_ranges(missing)}): computing them again from the "
                     "increment files")
        wanted = set(missing)
        for start, end in zip(files, files[1:]):
            if not wanted & set(range(start + 1, end + 1)):
                continue
            found = {}

            def keep(ss_k, rec, ds_k):
                if ds_k.index in wanted:
                    row = self.row(ss_k, rec, ds_k)
                    kept[ds_k.index] = [csv_text(row[k]) for k in header]
                if ds_k.index == end:
                    found["end"] = (rec, ds_k)

            _, segment = replay_increments(self.mdir, start, end, keep)
            if "end" not in found:
                raise RunError(f"{os.path.normpath(self.mdir)}: recomputing increments {start + 1}-{end} to repair "
                               "the history did not reach the next increment file")
            rec, ds_k = found["end"]
            check_replayed(self.mdir, end, start, segment, ds_k, rec, stored_row(increment_path(self.mdir, end)))

    def _remove_strays(self, files: list[int]) -> None:
        """Remove the increment files a killed session left that the run does not keep:
        those after the last checkpoint before the last file, other than the last
        itself and the start of a segment (a session's stop criteria start there)."""
        last = files[-1]
        path = os.path.join(self.mdir, "segments.json")
        starts = {s["start"] for s in read_json(path)} if os.path.exists(path) else set()
        floor = max((k for k in files if k < last and (k <= 1 or is_checkpoint(k, self.every))), default=0)
        for k in files:
            if floor < k < last and k > 1 and not is_checkpoint(k, self.every) and k not in starts:
                os.remove(increment_path(self.mdir, k))
        if last > 1 and not is_checkpoint(last, self.every) and last not in starts:
            self.previous = (last, increment_path(self.mdir, last))  # (deleted once the next one is written)

    def _check_header(self, found: list, header: list) -> None:
        """A history of other columns (another version's, or edited) is neither appended
        to nor rewritten."""
        if found != header:
            raise RunError(f"{os.path.normpath(self.hist)} has other columns than this version writes "
                           "(written by another version, or edited): run again with --overwrite")

    def _repair_vtk(self, last: int) -> None:
        vdir = os.path.join(self.mdir, "vtk")
        os.makedirs(vdir, exist_ok=True)
        for name in os.listdir(vdir):
            stem = name.rsplit(".", 1)[0]
            if name.endswith(".tmp") or (stem[-5:].isdigit() and int(stem[-5:]) > last):
                os.remove(os.path.join(vdir, name))
        if last > 0 and not all(os.path.exists(os.path.join(vdir, f"{k}_{last:05d}.vtp"))
                                for k in ("particles", "contacts")):
            ss, _ = load_state(increment_path(self.mdir, last))
            with np.load(increment_path(self.mdir, last), allow_pickle=False) as z:
                disp = z["increment_displacement"] if "increment_displacement" in z.files else None
            self._frame(ss, disp, last)
        self._series()

    # ------------------------------------------------------------ writing
    def __call__(self, ss: SystemState, rec: Increment, ds: DriverState) -> None:
        if self.vtk:
            self._frame(ss, rec.displacement, ds.index)
        path = increment_path(self.mdir, ds.index)
        save_state(path, ss, ds, rec)
        if self.previous is not None and not is_checkpoint(self.previous[0], self.every):
            os.remove(self.previous[1])
        self.previous = (ds.index, path)
        row = self.row(ss, rec, ds)
        if self.fh is None:
            new = not os.path.exists(self.hist) or os.path.getsize(self.hist) == 0
            if not new:
                with open(self.hist, newline="", encoding="utf-8") as fh:
                    self._check_header(next(csv.reader(fh), []), list(row))
            self.fh = open(self.hist, "a", newline="", encoding="utf-8")
            self.writer = csv.writer(self.fh)
            if new:
                self.writer.writerow(list(row))
        self.writer.writerow([csv_text(v) for v in row.values()])
        self.fh.flush()
        if self.vtk:
            self._series()

    def _frame(self, ss: SystemState, displacement, index: int) -> None:
        from ..io import vtk

        vdir = os.path.join(self.mdir, "vtk")
        os.makedirs(vdir, exist_ok=True)
        pk, cs, st = ss.packing, ss.contacts, ss.contact_state
        ps = particle_stress(cs, st.forces(cs.normal), pk.particle_volumes, pk.void_ratio)
        disp = displacement if displacement is not None else np.zeros_like(pk.positions)
        vtk.write_particles(os.path.join(vdir, f"particles_{index:05d}.vtp"), pk.positions, pk.radii, disp,
                            ss.rotation, ps)
        vtk.write_contacts(os.path.join(vdir, f"contacts_{index:05d}.vtp"), pk.positions, cs, st)

    def _series(self) -> None:
        from ..io import vtk

        vdir = os.path.join(self.mdir, "vtk")
        for kind in ("particles", "contacts"):
            frames = sorted(int(f[len(kind) + 1:-4]) for f in os.listdir(vdir)
                            if f.startswith(kind + "_") and f.endswith(".vtp"))
            vtk.write_series(os.path.join(vdir, f"{kind}.pvd"), [(f"{kind}_{k:05d}.vtp", k) for k in frames])

    def close(self):
        if self.fh is not None:
            self.fh.close()
            self.fh = None


def _ranges(indices: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``."""
    out, first = [], None
    for k, value in enumerate(indices):
        if first is None:
            first = value
        if k + 1 == len(indices) or indices[k + 1] != value + 1:
            out.append(f"{first}-{value}" if value > first else str(first))
            first = None
    return ", ".join(out)


def _contacts_of(path: str) -> tuple[ContactSet, ContactState]:
    ss, _ = load_state(path)
    return ss.contacts, ss.contact_state
