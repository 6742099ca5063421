"""A large DEM run for analyze-dem's scale measurement, tiled from a real LAMMPS run.

    python benchmarks/tile_dem_run.py RUN_DIR --tile K [--frames F] --out DIR

Reads the first ``F`` frames of ``RUN_DIR/run.dump`` and ``RUN_DIR/contacts.dump`` (the
LAMMPS run of bench_dem.py, columns as tests/data/lammps_run/in.triaxial writes them) and
writes the same frames of the run repeated ``K x K x K`` times across its periodic box:
atom ``id`` of tile ``t`` becomes ``id + t * max_id``, the box is ``K`` times larger
(tilts too), and each contact joins its first atom in tile ``t`` to its second in the
tile its periodic image lies in (so contacts cross the tiles' faces as the original's
cross the box's).  A periodic packing tiled is the same periodic packing: every
per-particle and per-contact quantity is the original's, the stress the same.  Written
with ``%.10g``, every entry kept (the non-touching ones of pair/local too), as LAMMPS
would write a run of ``K^3`` times the particles.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np


def _frames(path: Path, count: int):
    """(timestep, box lines, header, table) of the first ``count`` frames of a dump."""
    lines = path.read_text().splitlines()
    k, out = 0, []
    while k < len(lines) and len(out) < count:
        assert lines[k] == "ITEM: TIMESTEP", lines[k]
        step, n = int(lines[k + 1]), int(lines[k + 3])
        box_head, box = lines[k + 4], [list(map(float, lines[k + 5 + j].split())) for j in range(3)]
        header = lines[k + 8]
        table = np.array([r.split() for r in lines[k + 9:k + 9 + n]], dtype=float)
        out.append((step, box_head, np.array(box), header, table))
        k += 9 + n
    return out


def _cell(box: np.ndarray):
    """Origin and edge vectors (rows a, b, c) of a restricted triclinic bounds block."""
    (xlb, xhb, xy), (ylb, yhb, xz), (zlo, zhi, yz) = box
    xlo, xhi = xlb - min(0, xy, xz, xy + xz), xhb - max(0, xy, xz, xy + xz)
    ylo, yhi = ylb - min(0, yz), yhb - max(0, yz)
    return np.array([xlo, ylo, zlo]), np.array([[xhi - xlo, 0, 0], [xy, yhi - ylo, 0], [xz, yz, zhi - zlo]])


def _bounds(origin, cell) -> str:
    (a, _, _), (xy, b, _), (xz, yz, c) = cell
    xlo, ylo, zlo = origin
    return (f"{xlo + min(0, xy, xz, xy + xz):.17g} {xlo + a + max(0, xy, xz, xy + xz):.17g} {xy:.17g}\n"
            f"{ylo + min(0, yz):.17g} {ylo + b + max(0, yz):.17g} {xz:.17g}\n{zlo:.17g} {zlo + c:.17g} {yz:.17g}\n")


def tile(run: Path, out: Path, k: int, frames: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    atoms, contacts = _frames(run / "run.dump", frames), _frames(run / "contacts.dump", frames)
    tiles = np.array(list(itertools.product(range(k), repeat=3)))[:, ::-1]  # (i, j, l), i fastest
    number = tiles[:, 0] + k * (tiles[:, 1] + k * tiles[:, 2])
    with open(out / "run.dump", "w") as pf, open(out / "contacts.dump", "w") as cf:
        for (step, head, box, header, table), (cstep, chead, cbox, cheader, ctable) in zip(atoms, contacts):
            assert step == cstep
            origin, cell = _cell(box)
            max_id = int(table[:, 0].max())
            n = len(table)
            big = np.repeat(table[None], len(tiles), axis=0)
            big[:, :, 0] += (number * max_id)[:, None]
            big[:, :, 2:5] += (tiles @ cell)[:, None, :]
            pf.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n * len(tiles)}\n{head}\n"
                     f"{_bounds(origin, k * cell)}{header}\n")
            np.savetxt(pf, big.reshape(-1, table.shape[1]), fmt=["%d", "%d"] + ["%.10g"] * (table.shape[1] - 2))
            # the tile of each contact's second atom: its periodic image's (zero for a pair that does not touch)
            where = {int(i): r for r, i in enumerate(table[:, 0])}
            p1 = table[[where[int(i)] for i in ctable[:, 1]], 2:5]
            p2 = table[[where[int(i)] for i in ctable[:, 2]], 2:5]
            sep = ctable[:, 11:14]
            image = np.rint(np.linalg.solve(cell.T, (p1 - sep - p2).T).T).astype(int)
            image[~np.any(sep != 0, axis=1)] = 0
            other = (tiles[:, None, :] + image[None, :, :]) % k
            other = other[..., 0] + k * (other[..., 1] + k * other[..., 2])
            cbig = np.repeat(ctable[None], len(tiles), axis=0)
            cbig[:, :, 1] += (number * max_id)[:, None]
            cbig[:, :, 2] += other * max_id
            cbig = cbig.reshape(-1, ctable.shape[1])
            cbig[:, 0] = np.arange(1, len(cbig) + 1)
            cf.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{len(cbig)}\n{chead}\n"
                     f"{_bounds(origin, k * cell)}{cheader}\n")
            np.savetxt(cf, cbig, fmt=["%d", "%d", "%d"] + ["%.10g"] * (ctable.shape[1] - 3))
            print(f"frame {step}: {n * len(tiles)} atoms, {len(cbig)} entries", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--tile", type=int, required=True)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    tile(args.run, args.out, args.tile, args.frames)


if __name__ == "__main__":
    main()
