"""Per-particle cost of ``granmech pack`` (issue 24, item 5): peak memory and time.

Each size runs in a fresh subprocess that imports granmech, generates one small packing
first (numba's compiled kernels loaded, the caches warm), reads its peak resident set
(``VmHWM`` of ``/proc/self/status``) as the baseline, then generates the measured
packing as ``granmech pack`` does (the frictionless protocol, or ``--protocol``; one-size spheres, 3D
d = 0.6 mm at 69 kPa, G = 29 GPa, nu = 0.2; two-size disks, 2D d = 12.7 mm and 1/1.4 of
it at 17.25 kPa, G = 2.1 GPa, nu = 0.1; 15 degrees) and prints, as one JSON line, the
peak resident set above the baseline and the process CPU time (user + sys) of the
generation.  The fit is ``bytes = a n^beta`` and ``cpu_s = c n^alpha`` through the two
largest sizes: :data:`granmech.generation.compaction.GENERATION_COST`.  About 10 minutes of CPU
(frictional, 500 and 2000: 5 minutes; a seed whose packing fails gives way to the next).

    python benchmarks/bench_generation_cost.py                   # 500, 2000, 8000, 2D and 3D
    python benchmarks/bench_generation_cost.py --sizes 500,2000 --dims 3
    python benchmarks/bench_generation_cost.py --sizes 500,2000 --protocol frictional
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
import numpy as np
from granmech.generation.compaction import generate_packing, make_radii
from granmech.laws import HertzMindlin
from granmech.runtime.threads import one_blas_thread

dim, n, seed, protocol = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
d, p, law = ((0.6e-3, 69e3, HertzMindlin(29e9, 0.2, 15.0)) if dim == 3
             else (12.7e-3, 17.25e3, HertzMindlin(2.1e9, 0.1, 15.0)))

def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) * 1024

def radii(n):  # 2D: two sizes (ratio 1/1.4, half each), which do not order into a crystal
    return make_radii(n, 2, d, 1.0 / 1.4, 0.5) if dim == 2 else make_radii(n, 3, d)

generate_packing(60, dim, radii(60), law, p, seed=1)
base = hwm()
cpu0 = time.process_time()
t0 = time.perf_counter()
res = generate_packing(n, dim, radii(n), law, p, seed=seed, protocol=protocol)
print(json.dumps({"dim": dim, "n": n, "seed": seed, "protocol": protocol, "peak_bytes": hwm() - base, "base_bytes": base,
                  "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - t0,
                  "fire_steps": res.info.get("fire_steps")}))
"""


def measure(dim: int, n: int, seed: int, protocol: str = "frictionless") -> dict:
    """One generation in a fresh process; a seed whose packing fails gives way to the next."""
    for s in range(seed, seed + 3):
        out = subprocess.run([sys.executable, "-c", CHILD, str(dim), str(n), str(s), protocol], capture_output=True,
                             text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
        if out.returncode == 0:
            return json.loads(out.stdout.strip().splitlines()[-1])
        print(f"# dim {dim}, n {n}, seed {s} failed: {out.stderr.strip().splitlines()[-1]}", flush=True)
    raise SystemExit(f"no packing of {n} particles in {dim}D")


def fit(rows: list[dict]) -> dict:
    """The power laws ``a n^beta`` (bytes) and ``c n^alpha`` (CPU s) through the two
    largest sizes (GENERATION_COST's form)."""
    rows = sorted(rows, key=lambda r: r["n"])
    if len(rows) < 2:
        return {}
    (n1, b1, t1), (n2, b2, t2) = ((r["n"], r["peak_bytes"], r["cpu_s"]) for r in rows[-2:])
    beta = math.log(b2 / b1) / math.log(n2 / n1)
    alpha = math.log(t2 / t1) / math.log(n2 / n1)
    return {"a": b2 / n2**beta, "beta": beta, "c": t2 / n2**alpha, "alpha": alpha}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="500,2000,8000")
    ap.add_argument("--dims", default="3,2")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--protocol", default="frictionless", choices=("frictionless", "frictional"))
    args = ap.parse_args()
    for dim in (int(x) for x in args.dims.split(",")):
        rows = []
        for n in (int(x) for x in args.sizes.split(",")):
            row = measure(dim, n, args.seed, args.protocol)
            rows.append(row)
            print(json.dumps(row), flush=True)
        print(json.dumps({"dim": dim, **fit(rows)}), flush=True)


if __name__ == "__main__":
    main()
