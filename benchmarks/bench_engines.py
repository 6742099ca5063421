"""The two engines of the simulation method, side by side (issue 13).

Not a test: prints timings and the engines' results on the same paths.

    python benchmarks/bench_engines.py                 # yade + updates (about 1-2 minutes)
    python benchmarks/bench_engines.py --cases preset-a   # frictional preset A to failure, both engines (~6 min)
    python benchmarks/bench_engines.py --cases large --n 1000 --strain 0.002

Cases
-----
yade      the shared 100-sphere YADE packing (data/yade), triaxial to ``--strain`` (5 %) with
          the lateral 69 kPa held, strain increments of 1e-3, relaxation engine; the
          baseline is Newton on the same path for ``--newton-budget`` seconds (how far it
          gets).  Stress ratio and volumetric strain at 0.1, 0.5, 1, 2 and 5 % for both.
updates   contact updates per second per core of the relaxation step loop (one
          compiled step, all pairs of the Verlet list and the active contacts counted
          separately) on generated Hertz-Mindlin sphere packings of ``--sizes`` spheres.
preset-a  preset A (276 Hertz-Mindlin disks) biaxial under stress control to failure,
          both engines: failure ratios and the curves.
large     a generated ``--n``-sphere glass-bead packing at 69 kPa, triaxial to ``--strain``.
"""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import numpy as np

from granmech.contacts import detect_contacts
from granmech.generation import generate_packing, make_radii
from granmech.io import read_packing
from granmech.laws import HertzMindlin, make_law
from granmech.loading import CompressionPath, run_path
from granmech.mechanics import relaxation
from granmech.mechanics.relaxation import RelaxationSolver
from granmech.mechanics.system import IncrementSolver, start_state

DATA = Path(__file__).resolve().parents[1] / "data" / "yade"
GLASS = HertzMindlin(29e9, 0.2, 15.0)


def _curve(recs):
    return np.array([[r.strain[-1, -1], r.stress_ratio, r.volumetric_strain] for r in recs if r.strain[-1, -1] > 0])


def _at(curve, strain, window=5e-4):
    near = np.abs(curve[:, 0] - strain) <= window
    if not near.any():
        return float("nan"), float("nan")
    return float(curve[near, 1].mean()), float(curve[near, 2].mean())


def yade(args):
    pf = read_packing(str(DATA / "yade_N100_13digits.spheres"))
    cs = detect_contacts(pf.packing)
    ss = start_state(pf.packing, cs, GLASS.initial_state(cs, pf.packing.radii))
    path = CompressionPath(69e3, control="strain", increment=1e-3, max_axial_strain=args.strain, max_increments=10**5)
    eng = RelaxationSolver(GLASS)
    run_path(eng, ss, CompressionPath(69e3, control="strain", increment=1e-3, max_axial_strain=1e-3))  # compile
    t = time.perf_counter()
    _, ds, recs = run_path(eng, ss, path)
    t_relax = time.perf_counter() - t
    steps = sum(r.iterations for r in recs)
    print(f"yade relaxation: {ds.status}, {t_relax:.2f} s, {len(recs)} increments, {steps} steps "
          f"({t_relax / steps * 1e6:.1f} us/step)")
    newton = IncrementSolver(GLASS, "simulation")
    deadline = time.perf_counter() + args.newton_budget
    n_recs = []

    def stop_at_deadline(s, r, d):
        n_recs.append(r)
        if time.perf_counter() > deadline:
            raise TimeoutError

    npath = CompressionPath(69e3, control="strain", increment=2e-5, initial_fraction=0.05, min_fraction=0.01,
                            max_axial_strain=args.strain, max_increments=10**5)
    try:
        run_path(newton, ss, npath, on_increment=stop_at_deadline)
    except TimeoutError:
        pass
    cn, cr = _curve(n_recs), _curve(recs)
    reach = cn[-1, 0] if len(cn) else 0.0
    print(f"yade newton: {args.newton_budget:.0f} s reach axial strain {reach:.4%} "
          f"({len(n_recs)} increments); relaxation / newton time for that strain: "
          f"{t_relax * reach / args.strain / args.newton_budget:.3f} (linear estimate)")
    for e in (1e-3, 5e-3, 1e-2, 2e-2, 5e-2):
        rr, vr = _at(cr, e)
        rn, vn = _at(cn, e)
        print(f"  at {e:.1%}: ratio relaxation {rr:.3f} newton {rn:.3f}; volumetric {vr:.4%} / {vn:.4%}")


def updates(args):
    for n in args.sizes:
        res = generate_packing(n, 3, make_radii(n, 3, 0.6e-3), GLASS, 69e3, seed=0)
        ss = start_state(res.packing, res.contacts, res.state)
        eng = RelaxationSolver(GLASS)
        pk = ss.packing
        pairs = eng._pairs(pk, None, eng._history_of(ss), 2.6 * pk.radii.max())
        i, j, shift, ft, fn, sliding, active, ov_old, l_old = pairs
        kind, p = GLASS.kernel_parameters(3)
        force, torque, sig = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((3, 3))
        dtheta, turn, work = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((6, 3))
        x = pk.positions.copy()
        call = (kind, p, x, pk.radii, pk.cell.copy(), i, j, shift, False, active, ov_old, l_old, ft, fn, sliding,
                dtheta, turn, force, torque, sig, work)
        relaxation._forces(*call)
        reps = max(10, int(2e6 / len(i)))
        t = time.perf_counter()
        for _ in range(reps):
            relaxation._forces(*call)
        dt = (time.perf_counter() - t) / reps
        print(f"updates: {n} spheres, {len(i)} pairs, {int(active.sum())} contacts: {dt * 1e6:.1f} us per force "
              f"evaluation, {active.sum() / dt:.3g} contact updates/s ({len(i) / dt:.3g} pairs/s)")


def preset_a(args):
    from granmech.presets import get_preset

    pre = get_preset("A")
    law = make_law("hertz-mindlin", **pre.law_parameters("hertz-mindlin"))
    radii = make_radii(pre.n_particles, 2, pre.diameter)
    res = generate_packing(pre.n_particles, 2, radii, law, pre.pressure, seed=0, initial_fraction=pre.initial_fraction)
    path = CompressionPath(pre.pressure, control="stress", increment=pre.pressure / 20, max_increments=400)
    for solver in (IncrementSolver(law, "simulation"), RelaxationSolver(law)):
        t = time.perf_counter()
        _, ds, recs = run_path(solver, start_state(res.packing, res.contacts, res.state), path)
        c = _curve(recs)
        print(f"preset A {type(solver).__name__}: {ds.status[:40]}, {time.perf_counter() - t:.1f} s; "
              + ", ".join(f"{r:.3f} at {e:.3%}" for e, r, _ in c[::8]))


def large(args):
    t = time.perf_counter()
    res = generate_packing(args.n, 3, make_radii(args.n, 3, 0.6e-3), GLASS, 69e3, seed=0)
    print(f"large: generated {args.n} spheres in {time.perf_counter() - t:.1f} s")
    ss = start_state(res.packing, res.contacts, res.state)
    path = CompressionPath(69e3, control="strain", increment=1e-3, max_axial_strain=args.strain, max_increments=10**5)
    t = time.perf_counter()
    _, ds, recs = run_path(RelaxationSolver(GLASS), ss, path)
    steps = sum(r.iterations for r in recs)
    el = time.perf_counter() - t
    print(f"large: {ds.status}, {el:.1f} s, {steps} steps ({el / steps * 1e3:.2f} ms/step), ratio "
          f"{recs[-1].stress_ratio:.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="yade,updates")
    ap.add_argument("--strain", type=float, default=0.05)
    ap.add_argument("--newton-budget", type=float, default=60.0)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--n", type=int, default=1000)
    args = ap.parse_args()
    for case in args.cases.split(","):
        {"yade": yade, "updates": updates, "preset-a": preset_a, "large": large}[case](args)
    print(f"peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
