"""LAMMPS and LIGGGHTS packings: ``dump custom`` files and ``atom_style sphere`` data files.

Dump files (``.dump``, ``.lammpstrj``)
--------------------------------------
Text written by ``dump custom`` (or ``write_dump ... custom``), one or more frames, each
``ITEM: TIMESTEP``, ``ITEM: NUMBER OF ATOMS``, ``ITEM: BOX BOUNDS ...`` and ``ITEM: ATOMS
<columns>`` followed by one line per atom.  Columns are found by name:

* ``id`` (required; atoms are sorted by it), ``type`` (optional, not used);
* positions, the first complete set of ``x y z`` (wrapped), ``xu yu zu`` (unwrapped),
  ``xs ys zs`` (scaled: fractions of the box) or ``xsu ysu zsu`` (scaled, unwrapped);
* ``radius`` or ``diameter`` (``radius`` wins when both are there).

Other columns (``ix``, ``vx``, ``fx``, ``omegax``, ...) are ignored.  The last frame is
read unless ``frame`` picks another (``0`` the first, ``-1`` the last, as in Python).
``ITEM: UNITS`` (``dump_modify units yes``) and ``ITEM: TIME`` items are understood.

Boxes, from the BOX BOUNDS line (as the LAMMPS documentation, "Triclinic (non-orthogonal)
simulation boxes", defines them):

* orthogonal, ``ITEM: BOX BOUNDS pp pp pp`` and lines ``xlo xhi`` / ``ylo yhi`` /
  ``zlo zhi``: lattice vectors ``a = (xhi - xlo, 0, 0)``, ``b = (0, yhi - ylo, 0)``,
  ``c = (0, 0, zhi - zlo)``, corner ``(xlo, ylo, zlo)``;
* restricted triclinic, ``ITEM: BOX BOUNDS xy xz yz pp pp pp`` and lines
  ``xlo_bound xhi_bound xy`` / ``ylo_bound yhi_bound xz`` / ``zlo_bound zhi_bound yz``
  giving the bounding box of the parallelepiped, from which
  ``xlo = xlo_bound - min(0, xy, xz, xy + xz)``, ``xhi = xhi_bound - max(0, xy, xz, xy + xz)``,
  ``ylo = ylo_bound - min(0, yz)``, ``yhi = yhi_bound - max(0, yz)``, ``zlo, zhi`` as
  written; ``a = (xhi - xlo, 0, 0)``, ``b = (xy, yhi - ylo, 0)``, ``c = (xz, yz, zhi - zlo)``;
* general triclinic (``dump_modify triclinic/general yes``, LAMMPS 2024 and later),
  ``ITEM: BOX BOUNDS abc origin pp pp pp`` and lines ``ax ay az ox`` / ``bx by bz oy`` /
  ``cx cy cz oz``.

Periodicity: ``pp`` is periodic; ``f``, ``s`` and ``m`` faces are not.  A granmech packing
is periodic in every direction or in none, so a box periodic in every direction gives a
periodic cell, a box periodic in none a finite specimen in that box (enlarged to hold
every centre: a shrink-wrapped face moves only when LAMMPS re-neighbours), and a mixed
box (``pp pp fm``, a bed on a floor) is refused.  A BOX BOUNDS line without flags (very
old LAMMPS) is read as periodic.

A periodic restricted triclinic cell whose tilt is more than half the edge it leans along
(``fix deform ... flip no``) is read as the same lattice with the tilt brought within
half (:func:`reduced_tilt`, LAMMPS's own flip): the packing is the same.

Wrapped and scaled coordinates must lie within half a box length of the box (fractional
coordinates in [-0.5, 1.5]; LAMMPS lets atoms leave the box only by a fraction of the
neighbour skin between re-neighbourings): a file whose atoms are farther out has a box
that does not belong to them and is refused.  Unwrapped coordinates may lie anywhere in
a periodic box; granmech wraps them into the cell.

Data files (``.data``)
----------------------
``atom_style sphere`` (LIGGGHTS: ``granular``) data files: the header's ``N atoms``,
``xlo xhi``, ``ylo yhi``, ``zlo zhi`` and optional ``xy xz yz`` (or the general triclinic
``avec``, ``bvec``, ``cvec``, ``abc origin`` lines), and the ``Atoms`` section,
``atom-ID atom-type diameter density x y z [ix iy iz]``.  A data file does not say which
faces are periodic (the input script's ``boundary`` does): it is read as a **periodic**
cell.  Image flags are ignored (a periodic packing is the same whichever image an atom is
written in).  :func:`write_data` writes such a file, for LAMMPS to start from a granmech
packing (``granmech pack -o FILE.data``): in LAMMPS's restricted triclinic form, which
every LAMMPS and LIGGGHTS reads, a general cell rotated into it with the packing (the
rotation in a header comment) and a periodic cell's tilts brought within LAMMPS's limits;
see its notes on the cell.

Units and dimension
-------------------
Lengths are read as metres: LAMMPS granular runs are commonly in ``units si``.  A dump
that names its units (``ITEM: UNITS``) is converted from ``cgs``, ``micro``, ``nano``,
``metal`` or ``real`` lengths; ``lj`` has no length scale and is refused.  Any other file
in other units must be converted first.

LAMMPS writes 2D simulations (``dimension 2``) with a z coordinate and a z box.  A file is
read as **2D** (disks) when its dump has no ``z`` column, or when every atom has the same
z, the z direction is periodic and the box has no z tilt (``xz = yz = 0``, a z edge along
z): the z box is then dropped.  Otherwise it is 3D.  ``dimension=2`` or ``3`` in
:func:`read_dump` / :func:`read_data` overrides the rule (a single layer of spheres meant
as 3D).
"""

from __future__ import annotations

import numpy as np

from ..errors import GranmechError
from ..packing import Packing
from .native import PackingFile
from .lammps_box import (Box, Format, LENGTH_UNITS, POSITION_COLUMNS, _TIMESTEP, _boundary, _check_box,
                         _check_dimension, _decode, _dimension_of, _lammps_box, _num, _numbers, _packing, _positions3,
                         _whole, bounds_from_box, box_from_bounds, is_restricted)
from .lammps_data import read_data, write_data


# ----------------------------------------------------------------------------- dumps
#: bytes read at a time where a dump is scanned for its frames or its rows parsed in bulk
_CHUNK = 1 << 26


def _lines_chunks(fh, limit: float = float("inf")):
    """The bytes of ``fh`` from where it stands, ``limit`` of them at most, in chunks of
    whole lines (:data:`_CHUNK` or so; the last may end without a newline)."""
    carry = b""
    while True:
        block = fh.read(int(min(_CHUNK, limit)))
        limit -= len(block)
        if not block or limit <= 0:
            if carry + block:
                yield carry + block
            return
        chunk = carry + block
        cut = chunk.rfind(b"\n") + 1
        chunk, carry = chunk[:cut], chunk[cut:]
        if chunk:
            yield chunk


def _frame_starts(path) -> list:
    """(byte offset, line number) of every ``ITEM: TIMESTEP`` line, and the file size
    (the file read in chunks of lines: a dump of gigabytes is scanned at the disk's pace)."""
    starts, offset, lines = [], 0, 0
    with open(path, "rb") as fh:
        for chunk in _lines_chunks(fh):
            at, counted = 0, 0
            while (at := chunk.find(_TIMESTEP, at)) >= 0:
                if at == 0 or chunk[at - 1:at] == b"\n":
                    lines += chunk.count(b"\n", counted, at)
                    counted = at
                    starts.append((offset + at, lines + 1))
                at += 1
            lines += chunk.count(b"\n", counted)
            offset += len(chunk)
    return starts, offset


def _head_lines(path, start: int, end: int, first: int, item: str):
    """The lines ``(number, text)`` of a frame from its start to its ``ITEM: <item>`` line,
    and the byte offset after that line; None where it is not within the frame's first
    64 kB (the line-by-line reader then says what is wrong)."""
    with open(path, "rb") as fh:
        fh.seek(start)
        raw = fh.read(min(end - start, 1 << 16))
    head, at = [], 0
    while (stop := raw.find(b"\n", at)) >= 0:
        head.append((first + len(head), _decode(path, first + len(head), raw[at:stop])))
        at = stop + 1
        if head[-1][1].startswith(f"ITEM: {item}"):
            return head, start + at
    return None


def _bulk_rows(path, start: int, end: int, n: int, width: int, keep=None):
    """The ``n`` rows of ``width`` numbers from byte ``start`` (a line start) of a frame
    ending at ``end``, parsed in bulk (numpy's loadtxt, a chunk of lines at a time: the
    memory of the columns ``keep`` kept, not of the text), and the bytes after them:
    ``(table (n, len(keep)), tail)``; None where they are not exactly ``n`` lines of
    ``width`` numbers (the line-by-line reader then says which line is wrong)."""
    import io

    parts, rows, tail, offset = [], 0, b"", start
    with open(path, "rb") as fh:
        fh.seek(start)
        for chunk in _lines_chunks(fh, end - start):
            item = chunk.find(b"ITEM:")
            if item >= 0:  # (the next frame's ITEM: TIME, or a frame cut short)
                fh.seek(offset + item)
                chunk, tail = chunk[:item], fh.read(end - offset - item)
            offset += len(chunk)
            lines = chunk.count(b"\n") + (not chunk.endswith(b"\n") and bool(chunk))
            if lines:
                try:
                    table = np.loadtxt(io.BytesIO(chunk), dtype=float, ndmin=2, comments=None)
                except (ValueError, UnicodeDecodeError):
                    return None
                if table.shape != (lines, width):  # (a blank line, a short or long one)
                    return None
                parts.append(table if keep is None else table[:, keep])
                rows += lines
            if item >= 0:
                break
    if rows != n:
        return None
    return (np.concatenate(parts) if parts else np.zeros((0, width if keep is None else len(keep)))), tail


def _stray_line(lines: list):
    """The first of a frame's lines ``(number, text)`` after its rows that is neither blank
    nor the next frame's ``ITEM: TIME`` / ``ITEM: UNITS`` item with its value, or None."""
    k = 0
    while k < len(lines):
        item = lines[k][1].strip()
        if not item:
            k += 1
        elif item in ("ITEM: TIME", "ITEM: UNITS") and k + 1 < len(lines):
            k += 2
        else:
            return lines[k]
    return None


def _plain_tail(tail: bytes) -> bool:
    """Only the next frame's ``ITEM: TIME`` / ``ITEM: UNITS`` (and blank lines) follow the
    rows (:func:`_stray_line` of the bytes after them)."""
    return _stray_line([(0, text) for text in tail.decode("utf-8", "replace").split("\n")]) is None


def _segment(path, start: int, end: int, first: int) -> list:
    """Lines ``(number, text)`` of the bytes ``start:end`` of a file."""
    with open(path, "rb") as fh:
        fh.seek(start)
        raw = fh.read(end - start)
    pieces = raw.split(b"\n")
    if pieces and pieces[-1] == b"":
        pieces.pop()
    return [(first + k, _decode(path, first + k, piece)) for k, piece in enumerate(pieces)]


class _Cursor:
    """The lines of one frame, read in order, with the file's line numbers."""

    def __init__(self, path, lines, where):
        self.path, self.lines, self.k, self.where = path, lines, 0, where

    def more(self) -> bool:
        return self.k < len(self.lines)

    def next(self, what: str):
        if self.k >= len(self.lines):
            last = self.lines[-1][0] if self.lines else 0
            raise GranmechError(f"{self.path}:{last}: the file ends before {what}{self.where}; it is truncated "
                                "(a run stopped while writing it?): choose an earlier frame")
        line = self.lines[self.k]
        self.k += 1
        return line

    def item(self, name: str) -> tuple[int, str]:
        """Read the line ``ITEM: NAME ...``; returns its number and the text after NAME."""
        number, text = self.next(f"ITEM: {name}")
        head = f"ITEM: {name}"
        if not text.startswith(head):
            raise GranmechError(f"{self.path}:{number}: expected {head!r}, got {text.strip()[:80]!r}{self.where}")
        return number, text[len(head):]


def _units_item(path, lines) -> float | None:
    """Metres per length unit from the ITEM: UNITS / ITEM: TIME items before a frame (or
    None), checking that nothing else stands there."""
    style = _units_style(path, lines)
    return None if style is None else LENGTH_UNITS[style]


def _units_style(path, lines) -> str | None:
    """The unit style of the ITEM: UNITS item before a frame (None without one), checking
    that nothing but ITEM: UNITS / ITEM: TIME stands there."""
    found = None
    k = 0
    while k < len(lines):
        number, text = lines[k]
        if not text.strip():
            k += 1
            continue
        item = text.strip()
        if item not in ("ITEM: UNITS", "ITEM: TIME") or k + 1 >= len(lines):
            raise GranmechError(f"{path}:{number}: not a LAMMPS dump frame: expected 'ITEM: TIMESTEP', got "
                                f"{text.strip()[:80]!r}")
        value_number, value = lines[k + 1]
        if item == "ITEM: UNITS":
            style = value.strip()
            if style not in LENGTH_UNITS:
                raise GranmechError(f"{path}:{value_number}: units {style!r}: granmech reads lengths in metres "
                                    f"and converts only {', '.join(LENGTH_UNITS)} (lj has no length scale); "
                                    "write the dump from a run in units si")
            found = style
        k += 2
    return found


def _read_box(cursor: _Cursor) -> Box:
    path = cursor.path
    number, rest = cursor.item("BOX BOUNDS")
    words = rest.split()
    general = words[:2] == ["abc", "origin"]
    triclinic = words[:3] == ["xy", "xz", "yz"]
    flags = words[2 if general else 3 if triclinic else 0:]
    if len(flags) not in (0, 3):
        raise GranmechError(f"{path}:{number}: garbled BOX BOUNDS line {('ITEM: BOX BOUNDS' + rest)[:80]!r} "
                            "(expected e.g. 'ITEM: BOX BOUNDS pp pp pp' or 'ITEM: BOX BOUNDS xy xz yz pp pp pp')")
    periodic = _boundary(path, number, flags) if flags else (True, True, True)
    width = 4 if general else 3 if triclinic else 2
    what = {2: "'lo hi'", 3: "'lo_bound hi_bound tilt'", 4: "'edge vector (3 numbers) and origin component'"}[width]
    rows = []
    for _ in range(3):
        row_number, text = cursor.next("the three BOX BOUNDS lines")
        rows.append(_numbers(path, row_number, text, width, f"box bounds {what}"))
    rows = np.array(rows)
    if general:
        origin, cell = rows[:, 3].copy(), rows[:, :3].T.copy()
    else:
        origin, cell = box_from_bounds(rows[:, :2], rows[:, 2] if triclinic else None)
    box = Box(origin, cell, periodic, " ".join(flags))
    _check_box(path, number, box)
    return box


def _columns(path, number, names: list):
    """Indices of id, the position columns, radius/diameter; and (scaled, unwrapped,
    has_z, is_diameter)."""
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise GranmechError(f"{path}:{number}: column(s) {', '.join(twice)} appear twice in ITEM: ATOMS")
    index = {name: k for k, name in enumerate(names)}
    shown = " ".join(names)[:120] or "(none)"
    if "id" not in index:
        raise GranmechError(f"{path}:{number}: no id column in ITEM: ATOMS ({shown}); add id to the dump custom "
                            "command")
    # a complete x y z set first; then x y without z (a 2D dump)
    found = [(columns, scaled, unwrapped) for width in (3, 2) for columns, scaled, unwrapped in
             ((c[:width], s, u) for c, s, u in POSITION_COLUMNS) if all(c in index for c in columns)]
    if found:
        columns, scaled, unwrapped = found[0]
        xyz, has_z = [index[c] for c in columns], len(columns) == 3
    else:
        raise GranmechError(f"{path}:{number}: no positions in ITEM: ATOMS ({shown}); add x y z (or xs ys zs, "
                            "xu yu zu) to the dump custom command")
    if "radius" in index:
        size, is_diameter = index["radius"], False
    elif "diameter" in index:
        size, is_diameter = index["diameter"], True
    else:
        raise GranmechError(f"{path}:{number}: no radius or diameter column in ITEM: ATOMS ({shown}); add radius "
                            "to the dump custom command")
    return index["id"], xyz, size, scaled, unwrapped, has_z, is_diameter


def _frame_head(cursor: _Cursor, rows: str = "ATOMS"):
    """A frame's items before its rows (``ATOMS`` of a dump custom, at least one;
    ``ENTRIES`` of a dump local, maybe none): (timestep, number of rows, box, the number
    of the ITEM: <rows> line, its column names)."""
    path = cursor.path
    cursor.item("TIMESTEP")
    number, text = cursor.next("the timestep")
    timestep = _whole(path, number, text, "the timestep")
    cursor.item(f"NUMBER OF {rows}")
    number, text = cursor.next(f"the number of {rows.lower()}")
    n = _whole(path, number, text, f"the number of {rows.lower()}", minimum=1 if rows == "ATOMS" else 0)
    box = _read_box(cursor)
    number, rest = cursor.item(rows)
    return timestep, n, box, number, rest.split()


def _read_frame_at(path, start: int, end: int, first: int, where, units, extra: tuple = ()):
    """:func:`_read_frame` of the frame at bytes ``start:end`` (its first line numbered
    ``first``), its atom lines parsed in bulk (:func:`_bulk_rows`) where they are plain
    numbers, else line by line (which says what is wrong, and where).  ``extra``: other
    columns wanted (e.g. ``omegax omegay omegaz``); those the frame has come back as
    ``{name: (n,) array}`` after the nine values (as written: no unit converted)."""
    head = _head_lines(path, start, end, first, "ATOMS")
    if head is not None:
        cursor = _Cursor(path, head[0], where)
        timestep, n, box, number, names = _frame_head(cursor)
        i_id, xyz, i_size, scaled, unwrapped, has_z, is_diameter = _columns(path, number, names)
        found = [c for c in extra if c in names]
        bulk = _bulk_rows(path, head[1], end, n, len(names), [i_id, *xyz, i_size, *(names.index(c) for c in found)])
        if bulk is not None and _plain_tail(bulk[1]):
            table = bulk[0]
            ids = table[:, 0]
            if (np.all(np.isfinite(table)) and np.all(ids == np.rint(ids)) and np.abs(ids).max() < 2.0 ** 53):
                coords = np.zeros((n, 3))
                coords[:, :len(xyz)] = table[:, 1:len(xyz) + 1]
                numbers = number + 1 + np.arange(n)
                return (*_scaled_units(timestep, ids.astype(np.int64), numbers, coords, table[:, len(xyz) + 1], box,
                                       scaled, unwrapped, has_z, is_diameter, units),
                        {c: table[:, len(xyz) + 2 + k] for k, c in enumerate(found)})
    return _read_frame(path, _segment(path, start, end, first), where, units, extra)


def _scaled_units(timestep, ids, numbers, coords, sizes, box, scaled, unwrapped, has_z, is_diameter, units):
    radii = sizes / 2.0 if is_diameter else sizes
    if units is not None and units != 1.0:
        coords = coords if scaled else coords * units
        radii = radii * units
        box = Box(box.origin * units, box.cell * units, box.periodic, box.boundary)
    return timestep, ids, numbers, coords, radii, box, scaled, unwrapped, has_z


def _read_frame(path, lines, where, units, extra: tuple = ()):
    """Parse one frame's lines into (timestep, ids, line numbers, coords, radii, box,
    scaled, unwrapped, has_z, the ``extra`` columns it has), line by line."""
    cursor = _Cursor(path, lines, where)
    timestep, n, box, number, names = _frame_head(cursor)
    i_id, xyz, i_size, scaled, unwrapped, has_z, is_diameter = _columns(path, number, names)
    found = [c for c in extra if c in names]
    extras = np.zeros((n, len(found)))
    width = len(names)
    rest = [text for _, text in cursor.lines[cursor.k:cursor.k + n]]
    short = next((k for k, text in enumerate(rest) if text.startswith("ITEM:")), len(rest))
    if short < n:  # (checked before allocating: NUMBER OF ATOMS may be garbage)
        last = cursor.lines[cursor.k + short - 1][0]
        raise GranmechError(f"{path}:{last}: the frame ends after {short} of its {n} atoms (NUMBER OF ATOMS)"
                            f"{where}; the file is truncated (a run stopped while writing it?): choose an "
                            "earlier frame")
    ids = np.empty(n, dtype=np.int64)
    numbers = np.empty(n, dtype=np.int64)
    coords = np.zeros((n, 3))
    sizes = np.empty(n)
    wanted = [*xyz, i_size, *(names.index(c) for c in found)]
    for k in range(n):
        number, text = cursor.next("the atoms")
        fields = text.split()
        if len(fields) != width:
            raise GranmechError(f"{path}:{number}: atom line has {len(fields)} values, ITEM: ATOMS names {width} "
                                f"columns{where}")
        try:
            ids[k] = int(fields[i_id])
            values = [float(fields[c]) for c in wanted]
        except (ValueError, OverflowError):
            raise GranmechError(f"{path}:{number}: not a number in the {', '.join(['id', 'position', 'radius', *found])} "
                                f"columns: {text.strip()[:80]!r}{where}") from None
        if not all(np.isfinite(values)):
            raise GranmechError(f"{path}:{number}: NaN or infinite value in the position or radius columns"
                                f"{where}")
        coords[k, :len(xyz)] = values[:len(xyz)]
        sizes[k] = values[len(xyz)]
        extras[k] = values[len(xyz) + 1:]
        numbers[k] = number
    stray = _stray_line(cursor.lines[cursor.k:])  # (only the next frame's ITEM: TIME or blank lines may follow)
    if stray is not None:
        raise GranmechError(f"{path}:{stray[0]}: more lines than the {n} atoms the frame announces (NUMBER OF "
                            f"ATOMS){where}: {stray[1].strip()[:60]!r}")
    return (*_scaled_units(timestep, ids, numbers, coords, sizes, box, scaled, unwrapped, has_z, is_diameter, units),
            {c: extras[:, k] for k, c in enumerate(found)})


def read_dump(path, frame: int | None = None, dimension: int | None = None) -> PackingFile:
    """Read one frame of a LAMMPS/LIGGGHTS ``dump custom`` file.

    Parameters
    ----------
    path : str
    frame : int, optional
        Which frame: 0 the first, -1 (the default) the last; negative counts from the end.
    dimension : {2, 3}, optional
        Override the 2D rule of the module's docstring.

    Returns
    -------
    PackingFile
        The packing (SI units, atoms sorted by id) and metadata ``{"source": "lammps-dump",
        "timestep", "frame", "frames", "boundary"}``; no contact state.

    Raises
    ------
    GranmechError
        For a file that is not a dump, a missing column, a truncated frame, a value that
        is not a number, a box that does not hold the atoms, a mixed periodic box, or a
        frame out of range (the message names the file and line).
    """
    _check_dimension(path, dimension)
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, (int, np.integer))):
        raise GranmechError(f"{path}: the frame must be a whole number, got {frame!r}")
    try:
        starts, size = _frame_starts(path)
        if not starts:
            raise GranmechError(f"{path}: no 'ITEM: TIMESTEP' line: not a LAMMPS dump (written by dump custom)")
        count = len(starts)
        k = count - 1 if frame is None else int(frame)
        if not -count <= k < count:
            raise GranmechError(f"{path}: frame {k} does not exist: the file has {count} frame(s), 0 to {count - 1} "
                                f"(or -{count} to -1 from the end)")
        k %= count
        units = _units_item(path, _segment(path, 0, starts[0][0], 1))
        end = starts[k + 1][0] if k + 1 < count else size
        where = f" (frame {k} of {count})" if count > 1 else ""
        timestep, ids, numbers, coords, radii, box, scaled, unwrapped, has_z, _ = _read_frame_at(
            path, starts[k][0], end, starts[k][1], where, units)
    except OSError as exc:
        raise GranmechError(f"cannot read {path}: {exc.strerror or exc}") from None
    dim = _dimension_of(coords if not scaled else box.origin + coords @ box.cell.T, box, has_z, dimension)
    if dim == 3 and not has_z:
        raise GranmechError(f"{path}: dimension 3 needs a z column")
    packing = _packing(path, where, ids, numbers, coords, radii, box, scaled, unwrapped, dim)
    meta = {"source": "lammps-dump", "timestep": timestep, "frame": k, "frames": count,
            "boundary": box.boundary or "pp pp pp"}
    return PackingFile(packing, metadata=meta)


def write_dump(path, packing: Packing, contacts=None, state=None, metadata=None, timestep: int = 0) -> None:
    """Write a packing as one frame of a ``dump custom`` file: ``id type x y z radius``.

    A restricted cell (see :func:`is_restricted`) is written in LAMMPS's triclinic
    bounding-box form (orthogonal when it has no tilt); any other cell in the general
    triclinic form (``ITEM: BOX BOUNDS abc origin``).  Boundary flags: ``pp`` for a
    periodic packing, ``ff`` for a box (2D: z is ``pp``).  Contacts, state and metadata
    are not written (a dump holds none of them).
    """
    origin, cell = _lammps_box(packing)
    flag = "pp" if packing.periodic else "ff"
    flags = " ".join([flag, flag, flag if packing.dim == 3 else "pp"])
    lines = [f"ITEM: TIMESTEP\n{int(timestep)}\n", f"ITEM: NUMBER OF ATOMS\n{packing.n_particles}\n"]
    if not is_restricted(cell):
        lines.append(f"ITEM: BOX BOUNDS abc origin {flags}\n")
        lines += [" ".join(f"{_num(v)}" for v in (*cell[:, a], origin[a])) + "\n" for a in range(3)]
    elif np.all(np.triu(cell, 1) == 0):
        lines.append(f"ITEM: BOX BOUNDS {flags}\n")
        lines += [f"{_num(origin[a])} {_num(origin[a] + cell[a, a])}\n" for a in range(3)]
    else:
        bounds, tilt = bounds_from_box(origin, cell)
        lines.append(f"ITEM: BOX BOUNDS xy xz yz {flags}\n")
        lines += [f"{_num(bounds[a, 0])} {_num(bounds[a, 1])} {_num(tilt[a])}\n" for a in range(3)]
    lines.append("ITEM: ATOMS id type x y z radius\n")
    pos = _positions3(packing)
    lines += [f"{k + 1} 1 {_num(p[0])} {_num(p[1])} {_num(p[2])} {_num(r)}\n" for k, (p, r) in
              enumerate(zip(pos, packing.radii))]
    with open(path, "w", encoding="utf-8") as fh:
        fh.writelines(lines)


DUMP = Format(read_dump, write_dump, frames=True)

DATA = Format(read_data, write_data, frames=False)
