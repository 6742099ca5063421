"""Benchmarks of the stiffness estimates between the bounds (issue 14).

Run ``python benchmarks/bench_hypotheses.py [--quick] [--cases c1,c2] [--repeat R]``.

The packings are periodic copies of one generated packing (two-size disks, or
polydisperse spheres, bonded law at the Table 2 pressures), tiled until the contact
count reaches the size of the case: a tiled packing is random within each copy and
in equilibrium, and its cost per contact is that of a generated one.

* ``target``: all five estimates (``uniform-strain``, ``static``, ``particle``,
  ``pair``, ``simulation``) of a 10^4-disk packing, each timed, and their sum.
  Target: < 5 s together.
* ``2d``: each estimate at ~1e4, 1e5 and 1e6 contacts (disks); at 1e6 the local ones
  (``static``, ``particle``, ``pair``) only, beside one evaluation of Eq. 8
  (``uniform-strain``) measured in the same run as the baseline (ratio column).
* ``3d``: the same with spheres at ~1e4 and 1e5 contacts (``--full-3d``: 1e6 too); the
  simulation at 1e4 only (at 1e5 contacts, 2.2e5 unknowns with 3D fill, three runs of it
  had not finished after 10 minutes here).

Every time is the best of ``--repeat`` runs (default 3; 1 at 1e6 contacts) of the
public function of the estimate, contact detection excluded (it is shared by all and
timed once per size: the note column).  One BLAS thread, as the ``granmech`` command.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from conftest import P2D, P3D, bonded_law, radii_for  # noqa: E402
from granmech.contacts import detect_contacts  # noqa: E402
from granmech.generation.compaction import generate_packing  # noqa: E402
from granmech.hypotheses.registry import METHODS  # noqa: E402
from granmech.packing import Packing  # noqa: E402

LOCAL = ("static", "particle", "pair")


def tiled(packing: Packing, copies) -> Packing:
    """``copies`` (one count per cell vector) periodic copies of ``packing`` in one cell."""
    d = packing.dim
    grid = np.stack(np.meshgrid(*[np.arange(k) for k in copies], indexing="ij"), -1).reshape(-1, d)
    offsets = grid @ packing.cell.T
    pos = (packing.positions[None, :, :] + offsets[:, None, :]).reshape(-1, d)
    radii = np.tile(packing.radii, len(grid))
    return Packing.create(pos, radii, packing.cell * np.asarray(copies, dtype=float)[None, :])


def base_packing(dim: int, n: int, seed: int):
    law = bonded_law()
    res = generate_packing(n, dim, radii_for(dim, n, seed), law, P2D if dim == 2 else P3D, seed=seed)
    return res.packing, res.contacts.n_contacts


def sized(base: Packing, per_copy: int, contacts: int):
    """The tiling of ``base`` with about ``contacts`` contacts, its contacts and state."""
    d = base.dim
    k = max(1, round((contacts / per_copy) ** (1.0 / d)))
    copies = [k] * d
    while np.prod(copies) * per_copy < 0.8 * contacts:
        copies[int(np.argmin(copies))] += 1
    pk = tiled(base, copies)
    t0 = time.perf_counter()
    cs = detect_contacts(pk)
    t_detect = time.perf_counter() - t0
    law = bonded_law()
    return pk, cs, law.initial_state(cs, pk.radii), law, t_detect


def best(fn, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def time_methods(pk, cs, st, law, methods, repeat):
    rows = {}
    for name in methods:
        t, res = best(lambda fn=METHODS[name]: fn(pk, cs, st, law), repeat)
        rows[name] = (t, res)
        print(f"    {name:15s} {t:8.3f} s   G_xy {res.moduli['G_xy']:.4g} Pa", flush=True)
    return rows


def case_target(args, bases):
    base = bases[2][0]
    n_copies = max(1, round(10_000 / base.n_particles))
    k = int(np.ceil(np.sqrt(n_copies)))
    pk = tiled(base, (k, int(np.ceil(n_copies / k))))
    cs = detect_contacts(pk)
    law = bonded_law()
    st = law.initial_state(cs, pk.radii)
    print(f"target: {pk.n_particles} disks, {cs.n_contacts} contacts", flush=True)
    rows = time_methods(pk, cs, st, law, METHODS, args.repeat)
    total = sum(t for t, _ in rows.values())
    return [{"case": "target", "size": f"{pk.n_particles} disks / {cs.n_contacts} contacts",
             "method": "all five", "time_s": total, "ratio": float("nan"),
             "note": ", ".join(f"{m} {t:.3f}" for m, (t, _) in rows.items()),
             "target": "< 5 s", "pass": total < 5.0}]


def case_sizes(args, bases, dim, sizes):
    base, per_copy = bases[dim]
    out = []
    for size in sizes:
        pk, cs, st, law, t_detect = sized(base, per_copy, size)
        big = cs.n_contacts > 5e5
        methods = (("uniform-strain",) + LOCAL) if big or (dim == 3 and cs.n_contacts > 5e4) else tuple(METHODS)
        repeat = 1 if big else args.repeat
        print(f"{dim}D: {pk.n_particles} particles, {cs.n_contacts} contacts (detection {t_detect:.2f} s)", flush=True)
        rows = time_methods(pk, cs, st, law, methods, repeat)
        t_us = rows["uniform-strain"][0]
        for name, (t, _) in rows.items():
            out.append({"case": f"{dim}d", "size": f"{cs.n_contacts} contacts", "method": name, "time_s": t,
                        "ratio": t / t_us, "note": f"{pk.n_particles} particles; detection {t_detect:.2f} s",
                        "target": "-", "pass": True})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="1e4 contacts only (a smoke test)")
    p.add_argument("--cases", default="target,2d,3d")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--full-3d", action="store_true", help="3D at 1e6 contacts too")
    args = p.parse_args(argv)
    cases = args.cases.split(",")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", flush=True)
    bases = {}
    for dim, n in ((2, 400), (3, 300)):
        t0 = time.perf_counter()
        bases[dim] = base_packing(dim, n, seed=1)
        print(f"base {dim}D packing: {n} particles, {bases[dim][1]} contacts ({time.perf_counter() - t0:.1f} s)",
              flush=True)
    rows = []
    if "target" in cases:
        rows += case_target(args, bases)
    if "2d" in cases:
        rows += case_sizes(args, bases, 2, [1e4] if args.quick else [1e4, 1e5, 1e6])
    if "3d" in cases:
        sizes = [1e4] if args.quick else ([1e4, 1e5, 1e6] if args.full_3d else [1e4, 1e5])
        rows += case_sizes(args, bases, 3, sizes)
    print()
    print(f"{'case':7s} {'size':28s} {'method':15s} {'time (s)':>9s} {'ratio':>7s}  target  notes")
    for r in rows:
        flag = "" if r["target"] == "-" else (" PASS" if r["pass"] else " FAIL")
        print(f"{r['case']:7s} {r['size']:28s} {r['method']:15s} {r['time_s']:9.3f} {r['ratio']:7.2f}  "
              f"{r['target']}{flag}  {r['note']}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory {peak:.0f} MB")
    return 0 if all(r["pass"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
