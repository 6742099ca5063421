"""The two engines of the simulation method, side by side (issue 13).

Not a test: prints timings and the engines' results on the same paths.

    python benchmarks/bench_engines.py                 # yade + updates (about 3-5 minutes)
    python benchmarks/bench_engines.py --cases all     # every case below except preset-a (~30 min)
    python benchmarks/bench_engines.py --cases preset-a   # frictional preset A to failure, both engines (~6 min)
    python benchmarks/bench_engines.py --cases large --n 1000 --strain 0.002

Timings are process CPU seconds (the loops are single-threaded; on a shared machine
wall time counts other processes), best of ``--repeat`` where repeated.

Cases
-----
yade      the shared 100-sphere YADE packing (data/yade), triaxial to ``--strain`` (5 %) with
          the lateral 69 kPa held, strain increments of 1e-3, relaxation engine; the
          baseline is Newton on the same path for ``--newton-budget`` seconds (how far it
          gets).  Stress ratio and volumetric strain at 0.1, 0.5, 1, 2 and 5 % for both.
updates   contact updates per second per core of the relaxation step loop (active contacts
          per step over the time of a whole step: forces, integration, servo, Verlet check;
          and of the force evaluation alone) at ``--sizes`` spheres.  The packings are the
          generated 1000-sphere glass-bead packing at 69 kPa and its periodic copies
          (supercells of 2x5x1 = 10 and 5x5x4 = 100 copies for 1e4 and 1e5 spheres: big
          packings take long to generate).  Baseline in the same run: a plain numba
          Hertz-Mindlin step (no-slip tangential spring with a Coulomb cap, the shear
          force projected onto the new tangent plane, Cundall-damped leapfrog) on the
          same pairs: the issue's reference loop.
preset-a  preset A (276 Hertz-Mindlin disks) biaxial under stress control to failure,
          both engines: failure ratios and the curves.
large     a generated ``--n``-sphere glass-bead packing at 69 kPa (``--n 8000``: 2x2x2 copies
          of the 1000-sphere one), triaxial to ``--strain`` within ``--budget`` CPU seconds
          (how far it gets otherwise); baseline: how far Newton gets on the same path in the
          relaxation engine's time, at most ``--newton-budget`` CPU seconds (0: not run; the
          budget is checked between Newton increments).
huge      100,000 spheres (5x5x4 copies of the 1000-sphere packing): the isotropic 69 kPa
          relaxed (one stress-controlled increment), then axial strain in increments of
          1e-3 to 1 % within ``--budget``; time per step, steps, peak memory, and the time to
          1 % extrapolated from the steps per increment (labelled so) if the budget ends first.
"""

from __future__ import annotations

import argparse
import math
import resource
import time
from pathlib import Path

import numpy as np
from numba import njit

from granmech.contacts import detect_contacts, match_pairs
from granmech.generation.compaction import generate_packing, make_radii
from granmech.io import read_packing
from granmech.laws import HertzMindlin, make_law
from granmech.runs.loading import CompressionPath, run_path
from granmech.engines import relaxation, relaxation_forces, relaxation_integrator
from granmech.mechanics.kinematics import voigt_pairs
from granmech.engines.relaxation import RelaxationSolver
from granmech.engines.newton import IncrementSolver
from granmech.mechanics.system import start_state
from granmech.runtime.threads import kernel_threads
from granmech.packing import Packing

DATA = Path(__file__).resolve().parents[1] / "data" / "yade"
GLASS = HertzMindlin(29e9, 0.2, 15.0)
_PACKINGS = {}


def _cpu():
    return time.process_time()


#: generate the large packings instead of tiling copies of the 1000-sphere one (--generate)
GENERATE = False


def glass_packing(n):
    """The generated ``n``-sphere glass-bead packing at 69 kPa (seed 0) as a start state;
    8000, 10000 and 100000 are periodic copies of the 1000-sphere one (:func:`tiled`:
    a benchmark of cost, whose copies move alike) unless ``--generate``."""
    copies = {8000: (2, 2, 2), 10000: (2, 5, 1), 100000: (5, 5, 4)}
    if n in _PACKINGS:
        return _PACKINGS[n]
    if n in copies and not GENERATE:
        base = glass_packing(1000)
        ss = tiled(base, copies[n])
    else:
        t = _cpu()
        res = generate_packing(n, 3, make_radii(n, 3, 0.6e-3), GLASS, 69e3, seed=0)
        wall = res.info.get("generation_s", float("nan"))
        print(f"  (generated {n} spheres in {_cpu() - t:.1f} s CPU, {wall:.1f} s wall; "
              f"{res.info.get('fire_steps', 0)} FIRE steps, {res.iterations} Newton iterations of the last try)",
              flush=True)
        ss = start_state(res.packing, res.contacts, res.state)
    _PACKINGS[n] = ss
    return ss


def tiled(ss, reps):
    """Periodic copies of a state: ``reps`` (a, b, c) copies of the cell along its columns,
    each contact's tangential force and sliding flag carried to its copies."""
    pk, cs, st = ss.packing, ss.contacts, ss.contact_state
    n = pk.n_particles
    grid = np.array([(a, b, c) for a in range(reps[0]) for b in range(reps[1]) for c in range(reps[2])], dtype=float)
    x = (pk.positions[None, :, :] + (grid @ pk.cell.T)[:, None, :]).reshape(-1, 3)
    big = Packing.create(x, np.tile(pk.radii, len(grid)), pk.cell * np.array(reps, dtype=float)[None, :],
                         origin=pk.origin)
    cs2 = detect_contacts(big)
    st2 = GLASS.initial_state(cs2, big.radii)
    ft, sliding = st2.tangential_force.copy(), st2.sliding.copy()
    for a, b, sign in ((cs2.i % n, cs2.j % n, 1.0), (cs2.j % n, cs2.i % n, -1.0)):
        src = match_pairs(cs.i, cs.j, a, b, n)
        hit = src >= 0
        ft[hit] = sign * st.tangential_force[src[hit]]
        sliding[hit] = st.sliding[src[hit]]
    st2 = type(st2)(st2.normal_force, ft, sliding, st2.lost, st2.moment)
    return start_state(big, cs2, st2)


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
    eng = RelaxationSolver(GLASS, **({} if args.inertial is None else {"inertial_number": args.inertial}))
    run_path(eng, ss, CompressionPath(69e3, control="strain", increment=1e-3, max_axial_strain=1e-3))  # compile
    t = _cpu()
    _, ds, recs = run_path(eng, ss, path)
    t_relax = _cpu() - t
    steps = sum(r.iterations for r in recs)
    print(f"yade relaxation: {ds.status}, {t_relax:.2f} s CPU, {len(recs)} increments, {steps} steps "
          f"({t_relax / steps * 1e6:.1f} us/step)")
    newton = IncrementSolver(GLASS, "simulation")
    deadline = _cpu() + args.newton_budget
    n_recs = []

    def stop_at_deadline(s, r, d):
        n_recs.append(r)
        if _cpu() > deadline:
            raise TimeoutError

    npath = CompressionPath(69e3, control="strain", increment=2e-5, initial_fraction=0.05, min_fraction=0.01,
                            max_axial_strain=args.strain, max_increments=10**5)
    try:
        run_path(newton, ss, npath, on_increment=stop_at_deadline)
    except TimeoutError:
        pass
    cn, cr = _curve(n_recs), _curve(recs)
    reach = cn[-1, 0] if len(cn) else 0.0
    print(f"yade newton: {args.newton_budget:.0f} s CPU reach axial strain {reach:.4%} "
          f"({len(n_recs)} increments); relaxation / newton time for that strain: "
          f"{t_relax * reach / args.strain / args.newton_budget:.3f} (linear estimate)")
    for e in (1e-3, 5e-3, 1e-2, 2e-2, 5e-2):
        rr, vr = _at(cr, e)
        rn, vn = _at(cn, e)
        print(f"  at {e:.1%}: ratio relaxation {rr:.3f} newton {rn:.3f}; volumetric {vr:.4%} / {vn:.4%}")


@njit(cache=True)
def plain_step(x, v, w, radii, mass, inertia, cell, pi, pj, ps, ft, e_star, g_star, mu, damping, force, torque):
    """The issue's reference: one step of a plain Hertz-Mindlin DEM loop (no-slip
    tangential spring k_t = 8 G* a, Coulomb cap, the shear force projected onto the new
    tangent plane, Cundall-damped leapfrog, unit time step).  Returns the active contacts."""
    n = x.shape[0]
    force[:, :] = 0.0
    torque[:, :] = 0.0
    active = 0
    for c in range(pi.shape[0]):
        i, j = pi[c], pj[c]
        l0 = x[j, 0] - x[i, 0] + cell[0, 0] * ps[c, 0] + cell[0, 1] * ps[c, 1] + cell[0, 2] * ps[c, 2]
        l1 = x[j, 1] - x[i, 1] + cell[1, 0] * ps[c, 0] + cell[1, 1] * ps[c, 1] + cell[1, 2] * ps[c, 2]
        l2 = x[j, 2] - x[i, 2] + cell[2, 0] * ps[c, 0] + cell[2, 1] * ps[c, 1] + cell[2, 2] * ps[c, 2]
        d2 = l0 * l0 + l1 * l1 + l2 * l2
        rs = radii[i] + radii[j]
        if d2 >= rs * rs:
            ft[c, 0] = ft[c, 1] = ft[c, 2] = 0.0
            continue
        dist = np.sqrt(d2)
        ov = rs - dist
        n0, n1, n2 = l0 / dist, l1 / dist, l2 / dist
        r_eff = radii[i] * radii[j] / rs
        sq = np.sqrt(r_eff * ov)
        fn = 4.0 / 3.0 * e_star * sq * ov
        kt = 8.0 * g_star * sq
        # relative velocity of the contact points (rotations: arms R_i n, -R_j n)
        u0 = v[j, 0] - v[i, 0] - (w[i, 1] * n2 - w[i, 2] * n1) * radii[i] - (w[j, 1] * n2 - w[j, 2] * n1) * radii[j]
        u1 = v[j, 1] - v[i, 1] - (w[i, 2] * n0 - w[i, 0] * n2) * radii[i] - (w[j, 2] * n0 - w[j, 0] * n2) * radii[j]
        u2 = v[j, 2] - v[i, 2] - (w[i, 0] * n1 - w[i, 1] * n0) * radii[i] - (w[j, 0] * n1 - w[j, 1] * n0) * radii[j]
        un = u0 * n0 + u1 * n1 + u2 * n2
        f0, f1, f2 = ft[c, 0], ft[c, 1], ft[c, 2]
        fp = f0 * n0 + f1 * n1 + f2 * n2
        f0 = f0 - fp * n0 - kt * (u0 - un * n0)
        f1 = f1 - fp * n1 - kt * (u1 - un * n1)
        f2 = f2 - fp * n2 - kt * (u2 - un * n2)
        fs = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if fs > mu * fn:
            s = mu * fn / fs
            f0, f1, f2 = f0 * s, f1 * s, f2 * s
        ft[c, 0], ft[c, 1], ft[c, 2] = f0, f1, f2
        active += 1
        a0, a1, a2 = fn * n0 + f0, fn * n1 + f1, fn * n2 + f2
        force[j, 0] += a0
        force[j, 1] += a1
        force[j, 2] += a2
        force[i, 0] -= a0
        force[i, 1] -= a1
        force[i, 2] -= a2
        m0, m1, m2 = n1 * f2 - n2 * f1, n2 * f0 - n0 * f2, n0 * f1 - n1 * f0
        torque[i, 0] += radii[i] * m0
        torque[i, 1] += radii[i] * m1
        torque[i, 2] += radii[i] * m2
        torque[j, 0] += radii[j] * m0
        torque[j, 1] += radii[j] * m1
        torque[j, 2] += radii[j] * m2
    for i in range(n):
        for a in range(3):
            f = force[i, a]
            f -= damping * abs(f) * np.sign(v[i, a])
            v[i, a] += f / mass[i]
            x[i, a] += v[i, a]
            t = torque[i, a]
            t -= damping * abs(t) * np.sign(w[i, a])
            w[i, a] += t / inertia[i]
    return active


def _best(fn, repeat, clock=_cpu):
    out = []
    for _ in range(repeat):
        t = clock()
        k = fn()
        out.append((clock() - t) / k)
    return min(out)


def updates(args):
    for n in args.sizes:
        ss = glass_packing(n)
        eng = RelaxationSolver(GLASS)
        pk = ss.packing
        n = pk.n_particles
        skin = 0.3 * float(pk.radii.max())
        pairs = eng._pairs(pk, None, eng._history_of(ss), 2.0 * pk.radii.max() + skin)
        i, j, shift, ft, fn, sliding, active, ov_old, l_old, trial, kt = pairs
        kind, p = GLASS.kernel_parameters(3)
        force, torque, sig = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((3, 3))
        dtheta, turn, work = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((6, 3))
        x = pk.positions.copy()
        radii = np.ascontiguousarray(pk.radii)
        call = (kind, p, x, radii, pk.cell.copy(), i, j, shift, False, active, ov_old, l_old, ft, fn, sliding,
                dtheta, turn, force, torque, sig, work, trial, kt, False)
        relaxation_forces._forces(*call)
        n_c = int(active.sum())
        reps = max(3, int(3e6 / len(i)))

        def forces():
            for _ in range(reps):
                relaxation_forces._forces(*call)
            return reps

        # whole steps: the cell held, no convergence test (the state of the pairs above)
        mass, inertia = eng._masses(pk, i, j, shift, fn, ft, active)
        v, w, th = np.zeros_like(x), np.zeros((n, 3)), np.zeros((n, 3))
        ns = 6

        def steps():
            out = relaxation_integrator._integrate(
                kind, p, x, v, w, th, radii, mass, inertia, pk.cell.copy(), pk.origin.copy(), i, j, shift, False,
                active, ov_old, l_old, ft, fn, sliding, voigt_pairs(3), np.zeros(ns, dtype=bool), np.zeros(ns),
                np.zeros(ns), np.ones(ns), 0.0, 0.5, 0.5, -1.0, skin, reps, 1e-2, np.zeros(ns), False,
                np.zeros((0, 2)), 1.0, relaxation.SERVO_FOLLOW, trial, kt, False,
                np.array([np.inf, 0.0, 0.0, 0.0, np.inf, 1.0]))
            return max(out[1], 1)

        with kernel_threads(1):  # (per core: one thread)
            steps()
            t_step = _best(steps, args.repeat)
            # the force evaluation alone, after those steps (tangential forces carried: the
            # generated packing has none, and a static one skips their carry)
            t_force = _best(forces, args.repeat)
        # the parallel loops: wall time of a step on 1 and 2 threads (the same bits)
        wall = {}
        for threads in (1, 2):
            with kernel_threads(threads):
                steps()
                wall[threads] = _best(steps, args.repeat, clock=time.perf_counter)
        n_step = int(active.sum())
        # the reference loop on the same pairs, from the same positions
        ftp = np.zeros((len(i), 3))
        xp, vp, wp = pk.positions.copy(), np.zeros((n, 3)), np.zeros((n, 3))
        e_star = GLASS.shear_modulus / (1 - GLASS.poisson_ratio)
        g_star = GLASS.shear_modulus / (2 * (2 - GLASS.poisson_ratio))
        cell = pk.cell.copy()
        got = [0]

        def plain():
            for _ in range(reps):
                got[0] = plain_step(xp, vp, wp, radii, mass, inertia, cell, i, j, shift, ftp, e_star, g_star,
                                    GLASS.friction_coefficient, 0.5, force, torque)
            return reps

        plain()
        t_plain = _best(plain, args.repeat)
        print(f"updates: {n} spheres, {len(i)} pairs, {n_step} contacts: step {t_step * 1e6:.1f} us = "
              f"{n_step / t_step:.3g} contact updates/s/core (force evaluation alone {t_force * 1e6:.1f} us = "
              f"{n_c / t_force:.3g}/s); plain reference step {t_plain * 1e6:.1f} us = {got[0] / t_plain:.3g}/s "
              f"({got[0]} contacts); relaxation / plain time per contact "
              f"{(t_step / n_step) / (t_plain / max(got[0], 1)):.2f}; wall time of a step on 1 / 2 threads "
              f"{wall[1] * 1e6:.1f} / {wall[2] * 1e6:.1f} us = {wall[1] / wall[2]:.2f}x")


def preset_a(args):
    from granmech.generation.presets import get_preset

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


class _Budget(Exception):
    pass


def _triaxial(ss, strain, budget, label, progress=False):
    """Relaxation triaxial (69 kPa lateral, increments of 1e-3) to ``strain`` within ``budget`` CPU s."""
    path = CompressionPath(69e3, control="strain", increment=1e-3, max_axial_strain=strain, max_increments=10**5)
    recs, t0 = [], _cpu()

    def stop(s, r, d):
        recs.append(r)
        if progress:
            print(f"  {label}: axial strain {r.strain[-1, -1]:.3%}, {r.iterations} steps, {_cpu() - t0:.0f} s CPU, "
                  f"ratio {r.stress_ratio:.3f}, peak memory "
                  f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB", flush=True)
        if _cpu() - t0 > budget:
            raise _Budget

    done = True
    try:
        _, ds, _ = run_path(RelaxationSolver(GLASS), ss, path, on_increment=stop)
        status = ds.status
    except _Budget:
        done, status = False, "budget spent"
    el = _cpu() - t0
    steps = sum(r.iterations for r in recs)
    reach = max((r.strain[-1, -1] for r in recs), default=0.0)
    line = (f"{label}: {ss.packing.n_particles} spheres: {status}, {el:.1f} s CPU, axial strain {reach:.3%}, "
            f"{len(recs)} increments, {steps} steps ({el / max(steps, 1) * 1e3:.3f} ms/step), ratio "
            f"{recs[-1].stress_ratio:.3f}" if recs else f"{label}: no increment within the budget")
    if not done and reach > 0:
        line += f"; to {strain:.0%} at this pace: {el * strain / reach:.0f} s (extrapolated)"
    print(line)
    return recs, el


def _newton_reach(ss, strain, budget, label):
    """How far Newton gets on the triaxial path of :func:`_triaxial` within ``budget`` CPU s."""
    if budget <= 0:
        return
    recs, t0 = [], _cpu()

    def stop(s, r, d):
        recs.append(r)
        if _cpu() - t0 > budget:
            raise _Budget

    path = CompressionPath(69e3, control="strain", increment=2e-5, initial_fraction=0.05, min_fraction=0.01,
                           max_axial_strain=strain, max_increments=10**5)
    try:
        _, ds, _ = run_path(IncrementSolver(GLASS, "simulation"), ss, path, on_increment=stop)
        status = ds.status
    except _Budget:
        status = "budget spent"
    reach = max((r.strain[-1, -1] for r in recs), default=0.0)
    print(f"{label} newton: {ss.packing.n_particles} spheres: {status}, {_cpu() - t0:.1f} s CPU, axial strain "
          f"{reach:.4%} ({len(recs)} increments)", flush=True)


def _warm_up():
    """Compile the relaxation engine's loops (numba: ~40 s on a busy machine) before timing."""
    _triaxial(glass_packing(1000), 2e-4, math.inf, "warm-up (1000 spheres)")


def large(args):
    ss = glass_packing(args.n)
    _warm_up()
    _, el = _triaxial(ss, args.strain, args.budget, "large", progress=True)
    _newton_reach(ss, args.strain, min(el, args.newton_budget), "large")


def huge(args):
    ss = glass_packing(100000)
    eng = RelaxationSolver(GLASS)
    from granmech.mechanics.system import Control
    _warm_up()
    t = _cpu()
    iso, rec = eng.step(ss, Control.mixed(3, {"xx": 0.0, "yy": 0.0, "zz": 0.0, "yz": 0.0, "zx": 0.0, "xy": 0.0}, {}))
    el = _cpu() - t
    print(f"huge: peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB; "
          f"100000 spheres ({ss.contacts.n_contacts} contacts): isotropic 69 kPa relaxed in {rec.iterations} "
          f"steps, {el:.1f} s CPU ({el / max(rec.iterations, 1) * 1e3:.1f} ms/step), unbalanced ratio "
          f"{rec.unbalanced_ratio:.2e}")
    recs, el_tri = _triaxial(iso, 0.01, args.budget, "huge", progress=True)
    print(f"huge: isotropic confinement and {max((r.strain[-1, -1] for r in recs), default=0.0):.3%} of axial "
          f"strain in {el + el_tri:.0f} s CPU, peak memory "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="yade,updates")
    ap.add_argument("--strain", type=float, default=0.05)
    ap.add_argument("--newton-budget", type=float, default=60.0)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--budget", type=float, default=600.0, help="CPU seconds for large / huge")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--inertial", type=float, help="the relaxation engine's inertial number of the yade case "
                    "(default: the engine's)")
    ap.add_argument("--generate", action="store_true",
                    help="generate the 8000/10000/100000-sphere packings (else periodic copies of the 1000 one)")
    args = ap.parse_args()
    global GENERATE
    GENERATE = args.generate
    cases = {"yade": yade, "updates": updates, "preset-a": preset_a, "large": large, "huge": huge}
    if args.cases == "all":  # every case but preset-a: 1000 spheres to --strain, 8000 within --budget
        for case in ("updates", "yade"):
            cases[case](args)
        for n, budget in ((1000, 10 * args.budget), (8000, args.budget)):
            ss = glass_packing(n)
            _, el = _triaxial(ss, args.strain, budget, "large")
            _newton_reach(ss, args.strain, min(el, args.newton_budget), "large")
        huge(args)
    else:
        for case in args.cases.split(","):
            cases[case](args)
    print(f"peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
