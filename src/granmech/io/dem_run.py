"""A DEM run as a sequence of states: the frames of LAMMPS dump series, streamed.

A run of LAMMPS (or LIGGGHTS) that a user already has is two series of frames:

* the particles: a ``dump custom`` file of many frames (``id``, positions, ``radius`` or
  ``diameter``; the format of :mod:`granmech.io.lammps`), read by
  :func:`particle_frames`, one frame at a time, each sorted by atom id;
* the contacts: a ``dump local`` file of ``compute pair/local`` (with the ids of
  ``compute property/local patom1 patom2``), read by :func:`contact_frames`.  Its
  columns are found by name (LAMMPS's ``dump_modify colname``; :data:`CONTACT_COLUMNS`):
  ``id1 id2`` the two atoms, ``fnx fny fnz`` the normal part of the force on ``id1``
  (pair/local's ``fx fy fz``), ``ftx fty ftz`` its tangential part (pair granular's
  ``p1 p2 p3``), ``dx dy dz`` the separation ``x_1 - x_2`` with its periodic image
  (``p10 p11 p12``).  ``tests/data/lammps_run/in.triaxial`` holds the commands.

An entry of the contact dump is a contact when it has a force or a separation:
``compute pair/local`` lists every pair of the neighbour list within the force cut-off,
touching or not, and pair granular gives a pair that does not touch neither (about half
the entries of the committed run).  Only the two files' own numbers are used, so
nothing is recomputed from a contact law: the stress of a frame (:func:`contact_stress`, Eq. 13) is the sum over the dumped
contacts of the separation times the force, over the box volume -- LAMMPS's pair virial.
Two traps of the LAMMPS side, measured on the committed run (``tests/test_dem_run.py``):
pair/local's ``fx fy fz`` alone (without the tangential ``p1 p2 p3``) give a stress
1.5-3 % off the pressure tensor; and a frame dumped at the end of a running step holds
forces that pair/local recomputed after ``fix deform`` moved the box (1e-4 off the
step's virial) -- a frame dumped after ``run 0 post no`` holds exactly the forces of the
printed pressure (to 1e-16).

Units: SI (forces N, lengths m, stresses Pa, angular velocities rad/s) unless a dump
names its own (``dump_modify units yes`` writes ``ITEM: UNITS``): then lengths, times
and forces are converted from LAMMPS's ``cgs``, ``micro``, ``nano``, ``metal`` or
``real`` (:data:`granmech.io.lammps_box.FORCE_UNITS`); ``lj`` is refused.  A 2D run's
stress is per unit thickness, over the box's area (LAMMPS's 2D volume).

Frames are read one at a time: the files are scanned once for where each frame starts
(:func:`frame_index`), and any frame is read alone (:func:`particle_frame`,
:func:`contact_frame`: what a task on another process needs; :func:`particle_frames`
and :func:`contact_frames` stream them in order, with the checks between frames), its
rows parsed in bulk a chunk at a time, only the columns used kept: a run of any length
and size streams.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..errors import GranmechError
from ..packing import Packing
from .lammps import (_Cursor, _bulk_rows, _frame_head, _frame_starts, _head_lines, _plain_tail, _read_frame_at,
                     _segment, _stray_line, _units_style)
from .lammps_box import FORCE_UNITS, LENGTH_UNITS, TIME_UNITS, _dimension_of, _packing

#: the columns of a contact dump, by role: LAMMPS names them with dump_modify colname
CONTACT_COLUMNS = {"ids": ("id1", "id2"), "normal_force": ("fnx", "fny", "fnz"),
                   "tangential_force": ("ftx", "fty", "ftz"), "separation": ("dx", "dy", "dz")}

#: LIGGGHTS's compute pair/gran/local: its keywords and their widths, in the order of its
#: output whatever the order given (its documentation, doc/compute_pair_gran_local.txt)
LIGGGHTS_KEYWORDS = (("pos", 6), ("vel", 6), ("id", 3), ("force", 3), ("force_normal", 3),
                     ("force_tangential", 3), ("torque", 3))
_COMPUTE_COLUMN = re.compile(r"^c_([^\[\]]+)\[(\d+)\]$")


#: a particle dump's rotation columns, read where present: the rotation vector so far
#: (rad; YADE's ``State.rot()``, as examples/yade_dump.py writes it), the angular
#: velocity (rad per time unit) or, with the mass, the angular momentum (a sphere's
#: moment of inertia 2/5 m r^2, LAMMPS's for atom_style sphere)
ROTATION_COLUMNS = ("rotx", "roty", "rotz")
OMEGA_COLUMNS = ("omegax", "omegay", "omegaz")
ANGMOM_COLUMNS = ("angmomx", "angmomy", "angmomz", "mass")


@dataclass(frozen=True)
class ParticleFrame:
    """One frame of a particle dump: its timestep, the atom ids (sorted) and the packing
    (positions m, radii m, the box as the cell), atom k of the packing being ``ids[k]``;
    where the dump has them (:data:`ROTATION_COLUMNS`, :data:`OMEGA_COLUMNS`,
    :data:`ANGMOM_COLUMNS`), the rotation vector so far (N, 3) rad and the angular
    velocity (N, 3) rad/s, in the same order (else None)."""

    index: int
    timestep: int
    ids: np.ndarray
    packing: Packing
    rotation: np.ndarray | None = None
    omega: np.ndarray | None = None


@dataclass(frozen=True)
class ContactFrame:
    """One frame of a contact dump (C contacts): atom ids ``id1``, ``id2`` (C,), the
    normal and tangential parts of the force on ``id1`` (C, 3) N, the separation
    ``x_1 - x_2`` (C, 3) m, the box's edge vectors as columns (3, 3) m (its ``volume``,
    m^3, and ``area``, m^2: a 2D run's "volume", whatever its z box), and the number of entries of the
    frame (pairs within the neighbour list's cut-off, touching or not: ``entries >= C``)."""

    index: int
    timestep: int
    id1: np.ndarray
    id2: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray
    separation: np.ndarray
    cell: np.ndarray
    entries: int

    @property
    def volume(self) -> float:
        return abs(float(np.linalg.det(self.cell)))

    @property
    def area(self) -> float:
        return abs(float(np.linalg.det(self.cell[:2, :2])))


def _starts(path, what: str):
    try:
        starts, size = _frame_starts(path)
    except OSError as exc:
        raise GranmechError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not starts:
        raise GranmechError(f"{path}: no 'ITEM: TIMESTEP' line: not a LAMMPS {what}")
    return starts, size


def series_files(path) -> list:
    """The files of a dump series: ``path`` itself, or, where it holds a ``*`` (LAMMPS's
    one file per frame: ``dump ... run.*.dump`` writes the timestep there), every file it
    matches, in the order of the numbers the ``*`` stands for."""
    import glob
    import os

    path = os.fspath(path)
    if "*" not in path:
        return [path]
    head, _, tail = path.partition("*")
    numbered = []
    for name in glob.glob(path):
        middle = name[len(head):len(name) - len(tail)] if tail else name[len(head):]
        if not middle.isdigit():
            raise GranmechError(f"{name} matches {path} but its '*' is {middle!r}, not a timestep: give a pattern "
                                "whose * is the number LAMMPS writes")
        numbered.append((int(middle), name))
    if not numbered:
        raise GranmechError(f"no file matches {path}")
    return [name for _, name in sorted(numbered)]


def _frames_of(path, what: str) -> list:
    """(file, frame starts, file size, index in the file, unit style -- its ITEM: UNITS, or
    None) of every frame of a file or of a one-file-per-frame series
    (:func:`series_files`), in order."""
    frames = []
    for name in series_files(path):
        starts, size = _starts(name, what)
        style = _units_style(name, _segment(name, 0, starts[0][0], 1))
        frames += [(name, starts, size, k, style) for k in range(len(starts))]
    return frames


def frame_index(path, what: str = "particles") -> list:
    """Where each frame of a dump (or of a one-file-per-frame series) is, in order: the
    entries :func:`particle_frame` and :func:`contact_frame` take (``what``: the
    ``particles`` or the ``contacts`` dump, for the message of a file that is neither)."""
    return _frames_of(path, "dump (written by dump custom)" if what == "particles" else
                      "dump local (written by dump local)")


def particle_frame(frames: list, k: int, dimension: int | None = None) -> ParticleFrame:
    """Frame ``k`` of a particle dump whose :func:`frame_index` is ``frames``, alone (its
    order and its ids against the other frames are :func:`particle_frames`' checks)."""
    path, starts, size, at, style = frames[k]
    where = f" (frame {k} of {len(frames)})"
    units = None if style is None else LENGTH_UNITS[style]
    step, ids, numbers, coords, radii, box, scaled, unwrapped, has_z, extra = _read_frame_at(
        path, starts[at][0], starts[at + 1][0] if at + 1 < len(starts) else size, starts[at][1], where, units,
        ROTATION_COLUMNS + OMEGA_COLUMNS + ANGMOM_COLUMNS)
    dim = _dimension_of(coords if not scaled else box.origin + coords @ box.cell.T, box, has_z, dimension)
    packing = _packing(path, where, ids, numbers, coords, radii, box, scaled, unwrapped, dim)
    order = np.argsort(ids, kind="stable")
    rotation = np.stack([extra[c] for c in ROTATION_COLUMNS], axis=1)[order] if set(ROTATION_COLUMNS) <= set(extra) \
        else None
    per_time = 1.0 / TIME_UNITS[style or "si"]
    if set(OMEGA_COLUMNS) <= set(extra):
        omega = np.stack([extra[c] for c in OMEGA_COLUMNS], axis=1)[order] * per_time
    elif set(ANGMOM_COLUMNS) <= set(extra):  # (omega = L / (2/5 m r^2), in the file's units, then per second)
        r = radii / (units or 1.0)
        inertia = 0.4 * extra["mass"] * r ** 2
        omega = (np.stack([extra[c] for c in ANGMOM_COLUMNS[:3]], axis=1) / inertia[:, None])[order] * per_time
    else:
        omega = None
    return ParticleFrame(k, step, np.sort(ids), packing, rotation, omega)


def check_sequence(frames: list, before: ParticleFrame, after: ParticleFrame) -> None:
    """Two successive frames of one run: timesteps that increase, the same atom ids (the
    particles are matched by id).  Raises GranmechError (one line, file and line)."""
    path, starts, _, at, _ = frames[after.index]
    where = f" (frame {after.index} of {len(frames)})"
    if after.timestep <= before.timestep:
        raise GranmechError(f"{path}:{starts[at][1]}: timestep {after.timestep} after {before.timestep}{where}: the "
                            "frames are not in the order of the run (two runs appended to one file?)")
    if after.ids.shape != before.ids.shape or not np.array_equal(after.ids, before.ids):
        gone = np.setdiff1d(before.ids, after.ids)
        new = np.setdiff1d(after.ids, before.ids)
        what = (f"atom {gone[0]} of the frame before is missing" if gone.size
                else f"atom {new[0]} is not in the frame before")
        raise GranmechError(f"{path}:{starts[at][1]}: {what}{where}: the particles are matched by id from frame "
                            "to frame, and a run that deletes or inserts atoms cannot be")


def particle_frames(path, dimension: int | None = None) -> Iterator[ParticleFrame]:
    """The frames of a ``dump custom`` file (or of a one-file-per-frame series,
    ``run.*.dump``: :func:`series_files`), in order, one at a time.

    Raises
    ------
    GranmechError
        One line naming the file and line: a frame that cannot be read (see
        :func:`granmech.io.lammps.read_dump`), timesteps that do not increase, or a frame
        whose atom ids are not the frame before's (particles are matched by id).
    """
    frames = frame_index(path, "particles")
    before = None
    for k in range(len(frames)):
        frame = particle_frame(frames, k, dimension)
        if before is not None:
            check_sequence(frames, before, frame)
        before = frame
        yield frame


def contact_frames(path, columns: dict | None = None, liggghts=None) -> Iterator[ContactFrame]:
    """The frames of a ``dump local`` file of contacts (or of a series, ``contacts.*.dump``),
    in order, one at a time (:func:`contact_frame`; timesteps that do not increase are
    refused)."""
    frames = frame_index(path, "contacts")
    last = None
    for k in range(len(frames)):
        frame = contact_frame(frames, k, columns, liggghts)
        if last is not None and frame.timestep <= last.timestep:
            name, starts, _, at, _ = frames[k]
            raise GranmechError(f"{name}:{starts[at][1] + 1}: timestep {frame.timestep} after {last.timestep} (frame "
                                f"{k} of {len(frames)}): the frames are not in the order of the run")
        last = frame
        yield frame


def contact_frame(frames: list, k: int, columns: dict | None = None, liggghts=None) -> ContactFrame:
    """Frame ``k`` of a ``dump local`` file of contacts whose :func:`frame_index` is
    ``frames``.

    ``columns`` maps the roles of :data:`CONTACT_COLUMNS` to the dump's own column names
    (default: those names).  ``liggghts``: the keywords of a LIGGGHTS ``compute
    pair/gran/local`` whose ``c_ID[k]`` columns the dump holds instead (among
    :data:`LIGGGHTS_KEYWORDS`; ``pos`` and ``id`` needed, and ``force`` or
    ``force_normal`` with ``force_tangential``): the separation is that of the two
    positions across the periodic cell (the nearest image), a total ``force`` is split
    along it.  Raises GranmechError (one line, file and line) for a missing column, a
    value that is not a number, or a truncated frame.
    """
    path, starts, size, at, style = frames[k]
    if liggghts is not None:
        liggghts = _liggghts_layout(path, liggghts)
    names = {"ids": ("id:0", "id:1")} if liggghts is not None else {**CONTACT_COLUMNS, **(columns or {})}
    count = len(frames)
    where = f" (frame {k} of {count})"
    start, end, first = starts[at][0], starts[at + 1][0] if at + 1 < len(starts) else size, starts[at][1]
    head = _head_lines(path, start, end, first, "ENTRIES")
    cursor = _Cursor(path, head[0] if head is not None else _segment(path, start, end, first), where)
    step, n, box, number, found = _contact_head(cursor, where, liggghts)
    index = {name: c for c, name in enumerate(found)}
    missing = [c for role in names.values() for c in role if c not in index]
    if missing:
        raise GranmechError(f"{path}:{number}: no column {missing[0]!r} in ITEM: ENTRIES ({' '.join(found)[:100]})"
                            f"{where}; name the columns with dump_modify colname: "
                            f"{' '.join(c for role in names.values() for c in role)} (docs/dem.md)")
    used = sorted({index[c] for role in names.values() for c in role} if liggghts is None else
                  {c for name, c in index.items() if ":" in name})  # (LIGGGHTS: every role's columns)
    bulk = _bulk_rows(path, head[1], end, n, len(found), used) if head is not None else None
    if bulk is not None and _plain_tail(bulk[1]):
        table = bulk[0]
    else:  # (line by line: it says which line is wrong)
        if head is not None:  # (else the cursor holds the whole frame already, past its items)
            cursor = _Cursor(path, _segment(path, start, end, first), where)
            _contact_head(cursor, where, liggghts)
        table = _contact_rows(path, cursor, number, n, len(found), where)[:, used]
    if not np.all(np.isfinite(table)):
        raise GranmechError(f"{path}: NaN or infinite value among the entries{where}")
    index = {name: used.index(c) for name, c in index.items() if c in used}

    def cols(role):
        return table[:, [index[c] for c in names[role]]]

    # compute pair/local lists every pair of the neighbour list within the force
    # cut-off, touching or not: pair granular's single() gives a pair that does not
    # touch no force and no separation (on the committed run, half the entries)
    if liggghts is not None:
        sep, fn, ft = _liggghts_vectors(table, index, liggghts, box)
    else:
        sep, fn, ft = cols("separation"), cols("normal_force"), cols("tangential_force")
    touching = np.any(fn != 0, axis=1) | np.any(ft != 0, axis=1)
    if liggghts is None:  # (LAMMPS: a touching pair has a separation; LIGGGHTS gives every pair's positions)
        touching |= np.any(sep != 0, axis=1)
    ids = cols("ids")
    if not (np.all(ids == np.rint(ids)) and np.abs(ids).max(initial=0) < 2.0 ** 53):
        raise GranmechError(f"{path}: an atom id of the entries is not a whole number{where}")
    ids = ids[touching].astype(np.int64)
    metre, newton = LENGTH_UNITS[style or "si"], FORCE_UNITS[style or "si"]  # (the dump's ITEM: UNITS, else SI)
    return ContactFrame(k, step, ids[:, 0], ids[:, 1], fn[touching] * newton, ft[touching] * newton,
                        sep[touching] * metre, box.cell * metre, n)


def _contact_head(cursor, where: str, liggghts):
    """A contact frame's items before its entries: (timestep, entries, box, the ENTRIES
    line's number, its column names -- LIGGGHTS's renamed by role)."""
    step, n, box, number, found = _frame_head(cursor, "ENTRIES")
    if liggghts is not None:
        found = _liggghts_names(cursor.path, number, found, liggghts, where)
    return step, n, box, number, found


def _contact_rows(path, cursor, number: int, n: int, width: int, where: str) -> np.ndarray:
    """The entries of a contact frame, line by line (n, width)."""
    rows = [text for _, text in cursor.lines[cursor.k:cursor.k + n]]
    if len(rows) < n or any(r.startswith("ITEM:") for r in rows):
        last = cursor.lines[-1][0] if cursor.lines else number
        raise GranmechError(f"{path}:{last}: the frame ends before its {n} entries{where}; the file is "
                            "truncated (a run stopped while writing it?)")
    split = [r.split() for r in rows]
    bad = next((k for k, r in enumerate(split) if len(r) != width), None)
    if bad is not None:
        raise GranmechError(f"{path}:{number + 1 + bad}: an entry of {len(split[bad])} values, ITEM: ENTRIES names "
                            f"{width} columns{where}")
    stray = _stray_line(cursor.lines[cursor.k + n:])
    if stray is not None:
        raise GranmechError(f"{path}:{stray[0]}: more lines than the {n} entries the frame announces (NUMBER OF "
                            f"ENTRIES){where}: {stray[1].strip()[:60]!r}")
    try:
        return np.array(split, dtype=float).reshape(n, width)
    except ValueError:
        raise GranmechError(f"{path}:{number + 1}-{number + n}: an entry is not {width} numbers{where}") from None


def _liggghts_layout(path, keywords) -> tuple:
    words = [keywords] if isinstance(keywords, str) else list(keywords)
    words = [w.strip() for part in words for w in str(part).split(",") if w.strip()]
    known = dict(LIGGGHTS_KEYWORDS)
    bad = [w for w in words if w not in known]
    if bad:
        raise GranmechError(f"{path}: compute pair/gran/local keyword {bad[0]!r} is not one granmech reads "
                            f"({', '.join(known)}; history, contactArea and the others not)")
    chosen = tuple(k for k, _ in LIGGGHTS_KEYWORDS if k in words)
    if not ({"pos", "id"} <= set(chosen) and ("force" in chosen or {"force_normal", "force_tangential"} <= set(chosen))):
        raise GranmechError(f"{path}: compute pair/gran/local needs the keywords pos, id and force (or force_normal "
                            "and force_tangential) for granmech to place the contacts and their forces")
    return chosen


def _liggghts_names(path, number, found: list, keywords: tuple, where: str) -> list:
    """The LIGGGHTS compute's ``c_ID[k]`` columns renamed by role (the others kept)."""
    matches = [(c, _COMPUTE_COLUMN.match(name)) for c, name in enumerate(found)]
    ids = {m.group(1) for _, m in matches if m}
    widths = dict(LIGGGHTS_KEYWORDS)
    need = sum(widths[k] for k in keywords)
    if len(ids) != 1:
        raise GranmechError(f"{path}:{number}: expected the c_ID[1] ... c_ID[{need}] columns of one compute "
                            f"pair/gran/local in ITEM: ENTRIES ({' '.join(found)[:100]}){where}")
    cols = sorted((int(m.group(2)), c) for c, m in matches if m)
    if [k for k, _ in cols] != list(range(1, need + 1)):
        raise GranmechError(f"{path}:{number}: the compute's columns are c_{ids.pop()}[{cols[0][0]}] to "
                            f"[{cols[-1][0]}], but the keywords {' '.join(keywords)} make {need}{where}")
    roles = []
    for k in keywords:
        roles += [f"{k}:{j}" for j in range(widths[k])]
    renamed = list(found)
    for (_, c), role in zip(cols, roles):
        renamed[c] = role
    return renamed


def _liggghts_vectors(table: np.ndarray, index: dict, keywords: tuple, box):
    """(separation, normal, tangential force) of LIGGGHTS columns: the separation of the
    two positions at the nearest periodic image, the forces on the first particle."""
    def block(key, start, width=3):
        return table[:, [index[f"{key}:{j}"] for j in range(start, start + width)]]

    sep = block("pos", 0) - block("pos", 3)
    frac = np.linalg.solve(box.cell, sep.T).T
    frac -= np.round(frac) * np.array(box.periodic, dtype=float)  # (the nearest image across a periodic box)
    sep = frac @ box.cell.T
    if "force_normal" in keywords and "force_tangential" in keywords:
        return sep, block("force_normal", 0), block("force_tangential", 0)
    force = block("force", 0)
    unit = sep / np.maximum(np.linalg.norm(sep, axis=1), 1e-300)[:, None]
    normal = np.einsum("ca,ca->c", force, unit)[:, None] * unit
    return sep, normal, force - normal


def contact_stress(frame: ContactFrame, dim: int = 3) -> np.ndarray:
    """The stress of a frame's contact forces (Eq. 13), Pa, compression positive, (3, 3):
    ``sigma_ab = (1/V) sum_c s_a f_b`` with ``s`` the separation ``x_1 - x_2`` and ``f``
    the whole force on atom 1 (normal and tangential parts) -- LAMMPS's pair virial over
    the volume, ``compute pressure NULL pair``.  ``dim = 2``: ``V`` is the box's area
    (m^2), as LAMMPS's 2D volume is, whatever the thickness of its z box: the stress per
    unit thickness (N/m), granmech's 2D convention (docs/conventions.md)."""
    force = frame.normal_force + frame.tangential_force
    return np.einsum("ca,cb->ab", frame.separation, force) / (frame.area if dim == 2 else frame.volume)


__all__ = ["ANGMOM_COLUMNS", "CONTACT_COLUMNS", "LIGGGHTS_KEYWORDS", "OMEGA_COLUMNS", "ROTATION_COLUMNS", "ContactFrame",
           "ParticleFrame", "check_sequence", "contact_frame", "contact_frames", "contact_stress", "frame_index",
           "particle_frame", "particle_frames", "series_files"]
