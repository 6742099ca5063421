"""Plain-text sphere lists as written by YADE's ``SpherePack.save``.

3D: one sphere a line, ``x y z r`` or ``x y z r clumpId``; an optional first line
``##PERIODIC:: Lx Ly Lz`` gives an orthogonal periodic cell with its corner at the
origin.  2D (granmech's analogue for disks): ``x y r`` and ``##PERIODIC:: Lx Ly``.

The dimension comes from the header when there is one (2 or 3 lengths), otherwise
from the number of columns: 3 -> disks, 4 or 5 -> spheres.  A file without header is
a non-periodic specimen whose box is the bounding box of the particles.
The state files of YADE scripts that write the cell as a comment (``# hSize`` and the 9
entries of YADE's ``Cell.hSize`` row-major, its columns the cell's base vectors, as the
reference scripts of ``shared/yade-bench`` do) are periodic in that cell.
Other lines starting with ``#`` are comments.
"""

from __future__ import annotations

import numpy as np

from ..errors import GranmechError
from ..packing import Packing
from .native import PackingFile

HEADER = "##PERIODIC::"
#: a comment line holding YADE's Cell.hSize (row-major 3x3, columns = base vectors)
HSIZE = "# hSize"


def _parse(path, lines: list[str]):
    """The lines of a YADE sphere list: (the ##PERIODIC:: lengths or None, the hSize cell
    or None, the rows of numbers); a garbled header or row is a one-line error."""
    lengths = None
    hsize = None
    rows = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text:
            continue
        if text.startswith(HEADER):
            try:
                lengths = np.array([float(v) for v in text[len(HEADER):].split()])
            except ValueError:
                raise GranmechError(f"{path}:{number}: garbled {HEADER} header: {text!r}") from None
            if lengths.size not in (2, 3) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
                raise GranmechError(f"{path}:{number}: {HEADER} needs 2 or 3 positive lengths, got {text!r}")
            continue
        if text.startswith(HSIZE):
            values = []
            for v in text[len(HSIZE):].split():
                try:
                    values.append(float(v))
                except ValueError:
                    continue  # words of the comment (e.g. "(row-major, columns = cell base vectors)")
            if len(values) != 9 or not np.all(np.isfinite(values)):
                raise GranmechError(f"{path}:{number}: the hSize line needs 9 finite numbers (YADE's Cell.hSize, "
                                    f"row-major), got {len(values)}")
            hsize = np.array(values).reshape(3, 3)
            if not abs(np.linalg.det(hsize)) > 0:
                raise GranmechError(f"{path}:{number}: the cell hSize is singular (no volume)")
            continue
        if text.startswith("#"):
            continue
        try:
            rows.append([float(v) for v in text.split()])
        except ValueError:
            raise GranmechError(f"{path}:{number}: not a list of numbers: {text!r}") from None
    return lengths, hsize, rows


def read(path) -> PackingFile:
    try:
        with open(path, "r", encoding="utf-8-sig") as fh:  # -sig: a leading BOM is not data
            lines = fh.read().splitlines()
    except UnicodeDecodeError as exc:
        raise GranmechError(f"{path} is not a UTF-8 text file (byte {exc.start} is {exc.object[exc.start]:#04x}); "
                            "a YADE sphere list is text: x y z r per line") from None
    except OSError as exc:
        raise GranmechError(f"cannot read {path}: {exc.strerror or exc}") from None
    lengths, hsize, rows = _parse(path, lines)
    if not rows:
        raise GranmechError(f"{path}: no particles found")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise GranmechError(f"{path}: lines have different numbers of columns {sorted(widths)}")
    width = widths.pop()
    if lengths is not None and hsize is not None:
        raise GranmechError(f"{path}: both a {HEADER} header and an hSize line: which cell is it?")
    if hsize is not None:
        dim = 3
    elif lengths is not None:
        dim = lengths.size
    elif width == 3:
        dim = 2
    elif width in (4, 5):
        dim = 3
    else:
        raise GranmechError(f"{path}: expected 3 (x y r) or 4-5 (x y z r [clump]) columns, got {width}")
    if width not in (dim + 1, dim + 2):
        raise GranmechError(f"{path}: {dim}D file needs {dim + 1} or {dim + 2} columns, got {width}")
    data = np.array(rows)
    if not np.all(np.isfinite(data)):
        raise GranmechError(f"{path}: contains NaN or infinite values")
    pos, radii = data[:, :dim], data[:, dim]
    if np.any(radii <= 0):
        k = int(np.argmin(radii))
        raise GranmechError(f"{path}: radii must be positive (particle {k} has r = {radii[k]:g} m)")
    try:
        if hsize is not None:
            packing = Packing.create(pos, radii, hsize, periodic=True)
        elif lengths is not None:
            packing = Packing.create(pos, radii, np.diag(lengths), periodic=True)
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                lo = (pos - radii[:, None]).min(axis=0)
                hi = (pos + radii[:, None]).max(axis=0)
                box = hi - lo
            if not (np.all(np.isfinite(box)) and np.all(box > 0) and np.isfinite(np.prod(box))):
                raise GranmechError(f"bounding box of the particles is not a finite volume: {box.tolist()} m")
            packing = Packing.create(pos, radii, np.diag(box), periodic=False, origin=lo)
    except GranmechError as exc:
        raise GranmechError(f"{path}: {exc}") from None
    if not np.all(np.isfinite(packing.positions)):
        raise GranmechError(f"{path}: positions cannot be wrapped into the periodic cell (too far from it "
                            "for floating point)")
    return PackingFile(packing, metadata={"source": "yade-text"})


def write(path, packing: Packing, contacts=None, state=None, metadata=None) -> None:
    if packing.periodic and not np.allclose(packing.cell, np.diag(np.diag(packing.cell))):
        raise GranmechError("YADE text files hold only orthogonal periodic cells; save as .npz")
    with open(path, "w", encoding="utf-8") as fh:
        if packing.periodic:
            fh.write(HEADER + " " + " ".join(f"{v:.16g}" for v in np.diag(packing.cell)) + "\n")
        pos = packing.positions - (packing.origin if packing.periodic else 0.0)
        for p, r in zip(pos, packing.radii):
            fh.write(" ".join(f"{v:.16g}" for v in p) + f" {r:.16g}\n")
