"""Speed of granmech's foundation kernels against the issue's targets.

    python benchmarks/bench_foundation.py                 # full sizes (~2-3 min + the 8000-sphere generation, ~3.5 min)
    python benchmarks/bench_foundation.py --glass-n 0     # full sizes without the glass beads
    python benchmarks/bench_foundation.py --quick         # 1/10 sizes, small generation (~15 s)
    python benchmarks/bench_foundation.py --only detect --repeat 5
    python benchmarks/bench_foundation.py --only generate --profile
    python benchmarks/bench_foundation.py --only generate --glass-n 1000   # smaller glass-bead case

Cases (see benchmarks/README.md):

* ``tensor``   -- C_ijkl of Eq. 8 (``mechanics.assembly.stiffness_tensor``) for 10^6
  synthetic contacts in 2D and 3D, alone and together with the per-contact K of Eq. 4
  (``laws.contact_stiffness_matrices``).  Target 0.5 s.  Baseline: the single BLAS
  product ``(l (x) l)^T @ K`` of the same size (the floor of the computation).
* ``detect``   -- ``contacts.detect_contacts`` for 10^6 disks in a periodic cell
  (jittered triangular lattice, orthogonal and 60-degree sheared cells; random
  positions at solid fraction 0.8).  Target 2 s.  Baseline: a plain
  ``scipy.spatial.cKDTree(...).query_pairs`` on the same points.
* ``generate`` -- ``generation.generate_packing`` with preset A's parameters and the
  Hertz-Mindlin law, as ``granmech pack --preset A`` does.  Target 10 s.  Then
  ``generate 3D glass beads``: ``--glass-n`` (default 8000) one-size glass spheres of
  0.6 mm (G = 29 GPa, nu = 0.2) at 69 kPa, seed 0.  Target 30 s.  Baseline: none
  (``--profile`` prints where the time goes, for both).

Times are the best of ``--repeat`` runs (wall clock); the CPU column is the process CPU
time of that best run.  This is not part of the test suite.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import resource
import sys
import time
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from granmech.generation import compaction as generation
from granmech.contacts import DEFAULT_CONTACT_TOLERANCE, detect_contacts
from granmech.generation.compaction import generate_packing, make_radii
from granmech.laws import make_law
from granmech.laws.base import contact_stiffness_matrices
from granmech.mechanics.assembly import stiffness_tensor
from granmech.packing import Packing
from granmech.generation.presets import get_preset

ROWS = []


# ----------------------------------------------------------------------------- timing
def best_of(fn, repeat):
    """(best wall time, CPU time of that run, last result) of ``repeat`` calls."""
    best, best_cpu, out = math.inf, math.nan, None
    for _ in range(max(1, repeat)):
        out = None
        gc.collect()
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        t, c = time.perf_counter() - t0, time.process_time() - c0
        if t < best:
            best, best_cpu = t, c
    return best, best_cpu, out


def record(case, size, t, cpu, target, base=None, note=""):
    ROWS.append({"case": case, "size": size, "time": t, "cpu": cpu, "target": target,
                 "ratio": (t / base) if base else None, "note": note})
    status = "" if target is None else ("PASS" if t <= target else "FAIL")
    print(f"  {case:<34s} {size:>12s}  {t:8.3f} s  {status}  {note}", flush=True)


def print_table():
    print()
    head = f"{'case':<34s} {'size':>12s} {'time (s)':>9s} {'cpu (s)':>8s} {'target':>7s} {'':>4s} {'ratio':>6s}  baseline / notes"
    print(head)
    print("-" * len(head))
    for r in ROWS:
        target = "-" if r["target"] is None else f"{r['target']:g}"
        status = "" if r["target"] is None else ("PASS" if r["time"] <= r["target"] else "FAIL")
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}"
        print(f"{r['case']:<34s} {r['size']:>12s} {r['time']:9.3f} {r['cpu']:8.3f} {target:>7s} "
              f"{status:>4s} {ratio:>6s}  {r['note']}")


def fmt_n(n):
    if n >= 10**6 and n % 10**6 == 0:
        return f"{n // 10**6}e6" if n > 10**6 else "1e6"
    if n >= 10**5 and n % 10**5 == 0:
        return f"{n // 10**5}e5" if n > 10**5 else "1e5"
    return str(n)


# ----------------------------------------------------------------------------- (a) C_ijkl
def synthetic_contacts(n_contacts, dim, seed=0):
    """Random unit normals, branch vectors along them (|l| ~ one diameter), kn, kt."""
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=(n_contacts, dim))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    branch = normal * rng.uniform(0.95e-2, 1.0e-2, n_contacts)[:, None]  # m
    kn = rng.uniform(1e6, 5e6, n_contacts)
    kt = kn * rng.uniform(0.0, 0.9, n_contacts)  # some sliding-like contacts near 0
    return branch, normal, kn, kt


def einsum_reference(branch, k, volume, chunk=131072):
    """C_ijkl = (1/V) sum_c l_i K_jl l_k by np.einsum (independent check)."""
    d = branch.shape[1]
    out = np.zeros((d, d, d, d))
    for s in range(0, len(branch), chunk):
        l = branch[s:s + chunk]
        out += np.einsum("ci,cjl,ck->ijkl", l, k[s:s + chunk], l, optimize=True)
    return out / volume


def bench_tensor(n_contacts, repeat, target, check=True):
    print(f"(a) stiffness tensor, {fmt_n(n_contacts)} contacts")
    volume = 0.37
    for dim in (2, 3):
        branch, normal, kn, kt = synthetic_contacts(n_contacts, dim, seed=dim)
        k = contact_stiffness_matrices(kn, kt, normal)
        # baseline: one BLAS product of the same size, (d^2 x C) @ (C x d^2)
        ll = (branch[:, :, None] * branch[:, None, :]).reshape(n_contacts, dim * dim)
        kf = k.reshape(n_contacts, dim * dim)
        t_mm, _, _ = best_of(lambda: ll.T @ kf, repeat)
        del ll, kf
        t, cpu, c = best_of(lambda: stiffness_tensor(branch, k, volume), repeat)
        note = f"matmul {t_mm * 1e3:.1f} ms"
        if check:
            ref = einsum_reference(branch, k, volume)
            err = np.abs(c - ref).max() / np.abs(ref).max()
            note += f"; vs einsum {err:.1e} rel"
        record(f"C_ijkl {dim}D stiffness_tensor", fmt_n(n_contacts), t, cpu, target, t_mm, note)
        t_k, cpu_k, _ = best_of(lambda: contact_stiffness_matrices(kn, kt, normal), repeat)
        t, cpu, _ = best_of(lambda: stiffness_tensor(branch, contact_stiffness_matrices(kn, kt, normal),
                                                     volume), repeat)
        record(f"K + C_ijkl {dim}D (whole path)", fmt_n(n_contacts), t, cpu, target, t_mm,
               f"of which K alone {t_k:.3f} s")
        del k, c, branch, normal, kn, kt


# ----------------------------------------------------------------------------- (b) detection
def triangular_lattice(n_side, sheared, rng, radius=0.505, jitter=0.02):
    """n_side^2 disks of radius ``radius`` on a unit triangular lattice, jittered.

    Neighbours are 1 apart, so touching disks overlap by ~1% of a diameter (Z ~ 6).
    ``sheared``: the lattice's own 60-degree cell (columns n a1, n a2) instead of the
    orthogonal n x (n sqrt(3)/2) cell (n even).  Particle order is shuffled, as in a
    generated packing.
    """
    a1, a2 = np.array([1.0, 0.0]), np.array([0.5, math.sqrt(3.0) / 2.0])
    i, k = np.meshgrid(np.arange(n_side), np.arange(n_side), indexing="ij")
    i, k = i.ravel(), k.ravel()
    if sheared:
        pos = i[:, None] * a1 + k[:, None] * a2
        cell = np.column_stack([n_side * a1, n_side * a2])
    else:
        pos = np.column_stack([i + 0.5 * (k % 2), k * a2[1]])
        cell = np.diag([float(n_side), n_side * a2[1]])
    pos = pos + rng.normal(scale=jitter, size=pos.shape)
    pos = pos[rng.permutation(len(pos))]
    return Packing.create(pos, np.full(len(pos), radius), cell)


def random_disks(n, fraction, rng):
    """n equal disks at uniformly random positions, solid fraction ``fraction`` (overlapping)."""
    radius = 0.5
    side = math.sqrt(n * math.pi * radius**2 / fraction)
    return Packing.create(rng.uniform(0.0, side, (n, 2)), np.full(n, radius), np.eye(2) * side)


def bench_detect(n_side, repeat, target):
    n = n_side * n_side
    print(f"(b) contact detection, {fmt_n(n)} disks")
    rng = np.random.default_rng(7)
    cases = [("detect 2D lattice, orthogonal", triangular_lattice(n_side, False, rng)),
             ("detect 2D lattice, sheared 60deg", triangular_lattice(n_side, True, rng)),
             ("detect 2D random phi=0.8, orth.", random_disks(n, 0.8, rng))]
    for name, pk in cases:
        cutoff = 2.0 * pk.radii.max() * (1.0 + DEFAULT_CONTACT_TOLERANCE)
        periodic_box = np.allclose(pk.cell, np.diag(np.diag(pk.cell)))
        if periodic_box:  # plain periodic k-d tree on the same points
            lengths = np.diag(pk.cell).copy()
            pts = np.clip(pk.positions, 0.0, np.nextafter(lengths, 0.0))
            base = lambda: cKDTree(pts, boxsize=lengths).query_pairs(cutoff, output_type="ndarray")
            what = "cKDTree(boxsize)"
        else:  # no periodic sheared box in SciPy: the same points without periodicity
            pts = pk.positions
            base = lambda: cKDTree(pts).query_pairs(cutoff, output_type="ndarray")
            what = "cKDTree(no images)"
        t_base, _, pairs = best_of(base, repeat)
        n_pairs = len(pairs)
        del pairs
        t, cpu, cs = best_of(lambda: detect_contacts(pk), repeat)
        # equal radii: contacts are exactly the pairs within the cutoff (plus the
        # few through sheared faces, which the non-periodic baseline does not see)
        check = ("= baseline pairs" if cs.n_contacts == n_pairs else
                 f"baseline pairs {n_pairs}")
        record(name, fmt_n(n), t, cpu, target, t_base,
               f"{what} {t_base:.3f} s; {cs.n_contacts} contacts ({check})")
        del cs


# ----------------------------------------------------------------------------- (c) generation
def _wrap(module, name, clock, log=None):
    original = getattr(module, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        error = None
        try:
            return original(*args, **kwargs)
        except Exception as exc:
            error = str(exc)
            raise
        finally:
            dt = time.perf_counter() - t0
            clock[name] = clock.get(name, 0.0) + dt
            clock[name + " calls"] = clock.get(name + " calls", 0) + 1
            if log is not None:
                log.append((name, dt, error))

    setattr(module, name, wrapper)
    return original


def preset_a_inputs(n=None):
    pre = get_preset("A")
    law = make_law("hertz-mindlin", **pre.law_parameters("hertz-mindlin"))
    n = pre.n_particles if n is None else n
    radii = make_radii(n, pre.dim, pre.diameter, pre.size_ratio, pre.small_fraction, 0.0)
    return pre, law, n, radii


def glass_inputs(n=8000):
    """One-size glass beads (0.6 mm; preset C's Hertz-Mindlin parameters) at 69 kPa."""
    pre = get_preset("C")
    law = make_law("hertz-mindlin", **pre.law_parameters("hertz-mindlin"))
    return replace(pre, n_particles=n, initial_fraction=None), law, n, make_radii(n, 3, pre.diameter)


#: the generation cases: name -> inputs(n) -> (preset, law, n, radii)
GENERATION_CASES = {"preset A": preset_a_inputs, "3D glass beads": glass_inputs}


def run_generation(n=None, seed=0, law=None, progress=None, case="preset A"):
    pre, law0, n, radii = GENERATION_CASES[case](n)
    return generate_packing(n, pre.dim, radii, law or law0, pre.pressure, seed=seed,
                            initial_fraction=pre.initial_fraction, progress=progress)


def bench_generate(repeat, target, n=None, profile=False):
    pre, law, n, _ = preset_a_inputs(n)
    print(f"(c) generation, preset A ({n} disks, hertz-mindlin, seed 0)")
    t, cpu, res = best_of(lambda: run_generation(n), repeat)
    stages = res.info["fire_stage_steps"]
    note = (f"FIRE steps {res.info['fire_steps']} = {'+'.join(map(str, stages))}; Newton "
            f"{res.iterations} it; {res.contacts.n_contacts} contacts; "
            f"{1e3 * t / max(res.info['fire_steps'], 1):.2f} ms/FIRE step overall")
    record(f"generate preset A{'' if n == pre.n_particles else f' (n={n})'}", str(n), t, cpu,
           target, None, note)
    if profile:
        profile_generation(n)


def bench_glass(repeat, target, n=8000, profile=False):
    """``generate 3D glass beads``: n one-size 0.6 mm glass spheres at 69 kPa, seed 0."""
    print(f"(c) generation, 3D glass beads ({n} spheres of 0.6 mm, hertz-mindlin G = 29 GPa, 69 kPa, seed 0)")
    t, cpu, res = best_of(lambda: run_generation(n, case="3D glass beads"), repeat)
    stages = res.info["fire_stage_steps"]
    note = (f"FIRE steps {res.info['fire_steps']} = {'+'.join(map(str, stages))}; Newton "
            f"{res.iterations} it; {res.contacts.n_contacts} contacts; "
            f"{1e3 * t / max(res.info['fire_steps'], 1):.2f} ms/FIRE step overall")
    record("generate 3D glass beads", str(n), t, cpu, target, None, note)
    if profile:
        profile_generation(n, case="3D glass beads")


#: generation.py functions timed by --profile (those that exist are wrapped)
_PROFILED = ("_fire_barostat", "_confine", "_pair_forces", "candidate_pairs", "assemble",
             "detect_contacts", "_settle_rattlers", "_equilibrium", "_newton_step")
#: SciPy's sparse solvers, as generation.py calls them (``spla.splu`` factorizes
#: Newton's tangent)
_PROFILED_SPLA = ("spsolve", "splu")


def profile_generation(n=None, case="preset A"):
    """One instrumented generation: time per FIRE stage and per confinement attempt.

    Wraps module-level functions of ``granmech.generation.compaction`` (and SciPy's ``spsolve``
    and ``splu`` and the law class's ``normal_force``) for the duration of the run;
    nothing in generation.py changes, and the law object is the real one (generation
    may dispatch on its type).
    """
    clock, log = {}, []
    originals = {name: _wrap(generation, name, clock, log if name in ("_fire_barostat", "_confine") else None)
                 for name in _PROFILED if callable(getattr(generation, name, None))}
    sp_originals = {name: _wrap(generation.spla, name, clock) for name in _PROFILED_SPLA}
    newton = []

    def progress(msg):
        if msg.startswith("confinement: iteration"):
            try:
                it = int(msg.split()[2].rstrip(","))
            except (IndexError, ValueError):
                return
            if it == 0:
                newton.append(0)
            if newton:
                newton[-1] = it + 1

    pre, law, n, _ = GENERATION_CASES[case](n)
    law_cls = type(law)
    law_orig = law_cls.__dict__.get("normal_force")
    _wrap(law_cls, "normal_force", clock)
    t0 = time.perf_counter()
    try:
        res = run_generation(n, law=law, progress=progress, case=case)
    finally:
        for name, fn in originals.items():
            setattr(generation, name, fn)
        for name, fn in sp_originals.items():
            setattr(generation.spla, name, fn)
        if law_orig is not None:
            law_cls.normal_force = law_orig
        else:  # inherited: drop the wrapper
            del law_cls.normal_force
    total = time.perf_counter() - t0
    stages = res.info["fire_stage_steps"]
    labels = ["FIRE harmonic p=1e-2", "FIRE harmonic p=1e-3", "FIRE harmonic p=1e-4"] + \
             [f"FIRE law ftol={ftol:.3g}" for ftol in generation._NEWTON_TRIES]
    print(f"\n  profile of generate {case} (n={n}), instrumented run {total:.2f} s:")
    print(f"    {'stage':<28s} {'steps':>7s} {'time (s)':>9s} {'ms/step':>8s}")
    fire = [e for e in log if e[0] == "_fire_barostat"]
    conf = [e for e in log if e[0] == "_confine"]
    for k, steps in enumerate(stages):
        label = labels[k] if k < len(labels) else f"FIRE stage {k}"
        dt = fire[k][1] if k < len(fire) else math.nan
        print(f"    {label:<28s} {steps:7d} {dt:9.2f} {1e3 * dt / max(steps, 1):8.3f}")
        if k >= 3 and k - 3 < len(conf):
            _, dtc, error = conf[k - 3]
            its = newton[k - 3] if k - 3 < len(newton) else 0
            print(f"    {'  confine (Newton) ' + ('FAILED' if error else 'converged'):<28s} {its:5d} it {dtc:9.2f}"
                  + (f"  ({error})" if error else ""))
    print("    where the time goes (inclusive, s):")
    for key in ("_pair_forces", "normal_force", "candidate_pairs", "assemble", "spsolve", "splu",
                "_newton_step", "_equilibrium", "detect_contacts", "_settle_rattlers"):
        if key in clock:
            label = f"{law_cls.__name__}.normal_force" if key == "normal_force" else key
            print(f"      {label:<26s} {clock[key]:8.2f}  ({clock.get(key + ' calls', 0)} calls)")
    fire_total = sum(e[1] for e in fire)
    print(f"      {'all FIRE stages':<26s} {fire_total:8.2f}; all confine attempts {sum(e[1] for e in conf):.2f}")


# ----------------------------------------------------------------------------- main
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="1/10 sizes and a 64-disk generation (smoke test)")
    p.add_argument("--only", default="tensor,detect,generate",
                   help="comma-separated subset of: tensor, detect, generate")
    p.add_argument("--repeat", type=int, default=None, help="runs per case (best is kept); default 5/3/1")
    p.add_argument("--profile", action="store_true", help="instrumented generation: time per stage")
    p.add_argument("--glass-n", type=int, default=None,
                   help="spheres of the 'generate 3D glass beads' case (default 8000; --quick 200; 0 skips it)")
    p.add_argument("--no-check", action="store_true", help="skip the einsum cross-check of C_ijkl")
    args = p.parse_args(argv)
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    unknown = only - {"tensor", "detect", "generate"}
    if unknown:
        p.error(f"unknown case(s): {', '.join(sorted(unknown))}")

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"granmech foundation benchmarks: numpy {np.__version__}, python {sys.version.split()[0]}, "
          f"{os.cpu_count()} CPUs, load average {load:.2f}"
          + ("  (busy machine: timings inflated)" if load > 0.5 else ""))
    quick = args.quick  # smoke test: smaller sizes, no targets
    if "tensor" in only:
        bench_tensor(10**5 if quick else 10**6, args.repeat or 5, None if quick else 0.5,
                     check=not args.no_check)
    if "detect" in only:
        bench_detect(316 if quick else 1000, args.repeat or 3, None if quick else 2.0)
    if "generate" in only:
        bench_generate(args.repeat or 1, None if quick else 10.0, n=64 if quick else None,
                       profile=args.profile)
        glass_n = args.glass_n if args.glass_n is not None else (200 if quick else 8000)
        if glass_n:
            bench_glass(args.repeat or 1, None if quick else 30.0, n=glass_n, profile=args.profile)
    print_table()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux
    print(f"\npeak memory (max RSS): {peak:.0f} MB")
    if args.quick:
        print("(--quick: 1/10 sizes, a 64-disk and a 200-sphere generation; no targets apply)")
    failed = [r for r in ROWS if r["target"] is not None and r["time"] > r["target"]]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
