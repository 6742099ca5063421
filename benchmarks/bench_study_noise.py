"""The study's verdicts as measurements (issue 23): an ensemble over seeds, and how much
its verdicts hang on round-off.

Runs ``reproduce --quick --seeds 0-7`` (``--seeds``) on ``--workers`` Dask workers, then
the same ensemble with every load step x (1 + 1e-13) (``--perturb``), and prints, per
statement, the two ensemble verdicts (and the per-seed verdicts that changed), the
wall time of each ensemble, and the count of ensemble verdicts that moved.  BLAS
threads are pinned by the library (``granmech.runtime.threads``), so 1 vs 2 threads is not a
question any more; ``--threads-check`` also reruns one seed's study with
OPENBLAS_NUM_THREADS=2 in a subprocess and compares its claims.

    python benchmarks/bench_study_noise.py --out /tmp/noise --seeds 0-7 --workers 2

Results: benchmarks/README.md, "The study as an ensemble (issue 23)".
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def main(argv=None) -> int:
    from granmech.ensembles.seeds import parse_seeds, reproduce_seeds

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", default="0-7")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--particles", type=int, default=None)
    p.add_argument("--perturb", type=float, default=1e-13)
    p.add_argument("--threads-check", action="store_true")
    a = p.parse_args(argv)
    seeds = parse_seeds(a.seeds)
    runs = {}
    for name, scale in (("base", 1.0), ("perturbed", 1.0 + a.perturb)):
        t0 = time.time()
        runs[name] = reproduce_seeds(os.path.join(a.out, name), seeds, quick=True, particles=a.particles,
                                     workers=a.workers, resume=True, load_step_scale=scale)
        print(f"{name}: {time.time() - t0:.0f} s (ensemble {runs[name]['seconds']:.0f} s)", flush=True)
    base = {(c["key"], c["packing"]): c for c in runs["base"]["claims"]}
    moved = 0
    for c in runs["perturbed"]["claims"]:
        b = base[(c["key"], c["packing"])]
        seeds_moved = [s for s in b["verdicts"] if b["verdicts"][s] != c["verdicts"].get(s)]
        moved += b["verdict"] != c["verdict"]
        print(f"{'≠' if b['verdict'] != c['verdict'] else ' '} {c['key']} ({c['packing']}): {b['verdict']} -> "
              f"{c['verdict']}; seeds whose verdict moved: {seeds_moved or 'none'}")
    print(f"ensemble verdicts moved by the load step x (1 + {a.perturb:g}): {moved} of {len(base)}")
    if a.threads_check:
        folder = os.path.join(a.out, "threads2")
        env = dict(os.environ, OPENBLAS_NUM_THREADS="2")
        code = ("import sys; from granmech.study.reproduce import reproduce; "
                f"reproduce({folder!r}, quick=True, particles={a.particles!r}, seed={seeds[0]})")
        subprocess.run([sys.executable, "-c", code], env=env, check=True)
        with open(os.path.join(folder, "summary.json"), encoding="utf-8") as fh:
            two = {(c["key"], c["packing"]): c for c in json.load(fh)["claims"]}
        with open(os.path.join(a.out, "base", f"seed{seeds[0]}", "summary.json"), encoding="utf-8") as fh:
            one = {(c["key"], c["packing"]): c for c in json.load(fh)["claims"]}
        differ = [k for k in one if one[k]["measured"] != two[k]["measured"]]
        print(f"seed {seeds[0]} with OPENBLAS_NUM_THREADS=2: {len(differ)} of {len(one)} claims' measured figures "
              f"differ from the base run's")
    return 0


if __name__ == "__main__":
    sys.exit(main())
