"""granmech analyze-dem on a LAMMPS triaxial run of 1000 spheres, 50 frames (issue 27's
target: analysed in at most 60 s here).

    pip install lammps mpich
    LD_LIBRARY_PATH=<venv>/lib python benchmarks/bench_dem.py [--particles 1000] [--frames 50]
        [--steps 1000] [--work /tmp/granmech_bench_dem] [--tile K --tile-frames 3] [--workers N]

Makes the run once in ``--work`` (a granmech packing of ``--particles`` spheres at 69 kPa
written as a LAMMPS data file, then tests/data/lammps_run/in.triaxial with ``--frames``
frames of ``--steps`` steps each: a shorter, faster test than the committed run's), then
times ``granmech analyze-dem`` on it in a child process and prints its wall time, its
CPU time, its peak resident memory (ru_maxrss) and the dumps' sizes.  With ``--tile K``
the run's first ``--tile-frames`` frames are tiled K x K x K times across its periodic box
first (benchmarks/tile_dem_run.py: K = 5 gives 1.25e5 spheres, K = 10 10^6), and that is
timed; ``--workers N`` runs analyze-dem's frames on a local Dask cluster.  Nothing is
asserted.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INPUT = ROOT / "tests" / "data" / "lammps_run" / "in.triaxial"


def make_run(work: Path, particles: int, frames: int, steps: int) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import generate, hm_law
    from granmech.io import write_packing
    from granmech.io.lammps_box import restricted

    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = generate(3, particles, hm_law(3), 5)
    write_packing(str(work / "packing.data"), restricted(res.packing)[0])
    print(f"packing of {particles} spheres: {time.perf_counter() - t0:.1f} s")
    text = INPUT.read_text().replace("variable        k loop 10", f"variable        k loop {frames}")
    text = text.replace("run             25000", f"run             {steps}")
    (work / "in.triaxial").write_text(text)
    from lammps import lammps

    t0 = time.perf_counter()
    os.chdir(work)
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none"])
    lmp.file("in.triaxial")
    lmp.close()
    print(f"LAMMPS, {frames} frames of {steps} steps: {time.perf_counter() - t0:.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--work", default="/tmp/granmech_bench_dem")
    ap.add_argument("--tile", type=int)
    ap.add_argument("--tile-frames", type=int, default=3)
    ap.add_argument("--workers", type=int)
    args = ap.parse_args()
    work = Path(args.work) / f"n{args.particles}_f{args.frames}_s{args.steps}"
    if not (work / "contacts.dump").exists():
        make_run(work, args.particles, args.frames, args.steps)
    if args.tile:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from tile_dem_run import tile

        tiled = work / f"tile{args.tile}_f{args.tile_frames}"
        if not (tiled / "contacts.dump").exists():
            tile(work, tiled, args.tile, args.tile_frames)
        work, args.particles, args.frames = tiled, args.particles * args.tile ** 3, args.tile_frames
    out = work / ("analysis" if args.workers is None else f"analysis_w{args.workers}")
    command = [sys.executable, "-m", "granmech.cli", "analyze-dem", str(work / "run.dump"), "--contacts",
               str(work / "contacts.dump"), "--out", str(out), "--shear-modulus", "29e9", "--poisson-ratio", "0.2",
               "--friction-angle", "15", "--quiet", *(["--workers", str(args.workers)] if args.workers else [])]
    t0 = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(proc.stdout.strip() or proc.stderr.strip())
    sizes = {name: (work / name).stat().st_size / 1e6 for name in ("run.dump", "contacts.dump")}
    print(f"analyze-dem: {wall:.1f} s wall, {usage.ru_utime + usage.ru_stime:.1f} s CPU, peak RSS "
          f"{usage.ru_maxrss / 1024:.0f} MB; dumps {sizes['run.dump']:.1f} + {sizes['contacts.dump']:.1f} MB "
          f"({args.particles} spheres, {args.frames} frames)")


if __name__ == "__main__":
    main()
