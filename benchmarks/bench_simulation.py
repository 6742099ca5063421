"""Benchmarks of the computer simulation method (issue 3's performance targets).

Run ``python benchmarks/bench_simulation.py [--quick] [--cases a,b,...]``.  Every time is
the best of a few repetitions and is printed beside a baseline measured in the same
run, as a ratio:

* ``increment``: one converged increment of a linear-contact (bonded) 2D packing of
  10^5 disks (a jittered hexagonal lattice, so that the increment also has to remove
  an initial imbalance) vs one sparse Cholesky factorization of its particle stiffness
  matrix.  Target: ratio <= 2.
* ``biaxial-A``: a frictional (Hertz-Mindlin) stress-controlled biaxial test of preset A
  to failure (generation excluded).  Target: < 10 s.
* ``triaxial-yade``: the triaxial test of the YADE reference packing (lateral 69 kPa,
  axial strain control) as far as it goes within 120 s; reports the strain reached.
  Target: 5 % axial strain in < 0.75 s (YADE: 7-15 s).
* ``triaxial-1000``: the same triaxial test on a generated packing of 1000 spheres
  (0.6 mm, Hertz-Mindlin with the YADE packing's parameters, 69 kPa; generation
  excluded), as far as it goes within 120 s.  Target: 5 % in < 2 s (YADE: 111-220 s).
* ``--tolerance T`` runs the triaxial cases at the equilibrium tolerance T instead of
  1e-6 (the issue's tolerance, at which the targets are set): for comparison with an
  explicit code's unbalanced-force criterion (YADE scripts take a state as stable at a
  *mean* unbalanced force of 1e-3 to 5e-2 of the mean contact force, and do not test
  it during a strain-controlled loading; ours is the *largest* over the particles).
* ``floor``: how far the two 3D targets lie below what this method can do, measured
  rather than argued.  The time of one Cholesky factorization of the particle tangent
  of the YADE packing and of the 1000-sphere packing; from post-peak states of the
  YADE packing (0.3, 0.4, 0.5 % axial strain), the largest strain increment that
  converges (2e-5, doubled until one fails, each from the same state) and its Newton
  iterations.  Hence a lower bound on the time of the factorizations alone for 5 %:
  (increments at the largest converging size) x (fewest iterations seen) x (one
  factorization), and for 1000 spheres at one factorization per increment.  The row's
  time is the YADE bound; PASS where both bounds are within their targets.
* ``memory``: peak resident memory of one increment of 10^6 bonded disks with the
  conjugate-gradient backend (a direct factorization's fill does not fit).
  Target: < 8 GB.
"""

from __future__ import annotations

import os

# as the granmech command does: one BLAS thread (OpenBLAS's threads slow the many small
# factorizations of a frictional path down by 2x on a 2-core machine)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from granmech.contacts import detect_contacts  # noqa: E402
from granmech.laws import HertzMindlin, LinearBonded, contact_stiffness_matrices  # noqa: E402
from granmech.mechanics.assembly import assemble  # noqa: E402
from granmech.mechanics.solvers import factorize  # noqa: E402
from granmech.engines.newton import IncrementSolver  # noqa: E402
from granmech.mechanics.system import Control, start_state
from granmech.packing import Packing  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "yade"


def best(fn, repeat=3):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def jittered_hexagonal(n_target: int, seed: int = 0) -> Packing:
    """Hexagonal disks (d = 1 cm) compressed by 0.5 % with +-0.2 % radius scatter."""
    nx = int(np.sqrt(n_target / 2 / np.sqrt(3)))
    ny = max(2, int(n_target / 2 / nx))
    a = 0.01
    lattice = np.diag([a, np.sqrt(3) * a])
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1).reshape(-1, 2)
    frac = np.concatenate([grid, grid + 0.5]) @ lattice.T
    rng = np.random.default_rng(seed)
    radii = 0.5 * a * 1.005 * (1 + 0.002 * rng.uniform(-1, 1, len(frac)))
    return Packing.create(frac, radii, lattice * np.array([nx, ny]))


def case_increment(quick: bool):
    n = 20_000 if quick else 100_000
    pk = jittered_hexagonal(n)
    law = LinearBonded(1.75e6, 8.8e5)
    cs = detect_contacts(pk)
    st = law.initial_state(cs, pk.radii)
    ss = start_state(pk, cs, st)
    kn, kt = law.stiffness(st, cs, pk.radii)
    asm = assemble(cs, contact_stiffness_matrices(kn, kt, cs.normal), pk.volume)
    nd = 3
    free = np.arange(nd, pk.n_particles * nd)  # particle 0's dofs fixed (gauge + one rotation)
    kqq = asm.particle[free][:, free].tocsr()
    t_chol, _ = best(lambda: factorize(kqq))
    solver = IncrementSolver(law, "simulation", tolerance=1e-6)
    ctl = Control.stress_path(2, {"yy": 100.0})
    t_inc, (nxt, rec) = best(lambda: solver.step(ss, ctl), repeat=2)
    assert rec.converged, rec.message
    return {"case": "increment", "size": f"{pk.n_particles} disks, {cs.n_contacts} contacts",
            "time_s": t_inc, "baseline": "1 Cholesky factorization", "baseline_s": t_chol,
            "ratio": t_inc / t_chol, "target": "ratio <= 2", "pass": t_inc / t_chol <= 2,
            "note": f"{rec.iterations} iterations, residual {rec.residual:.1e}"}


def case_biaxial(quick: bool):
    from granmech.generation.compaction import generate_packing, make_radii
    from granmech.runs.loading import CompressionPath, run_path
    from granmech.generation.presets import get_preset

    pre = get_preset("A")
    law = HertzMindlin(pre.shear_modulus, pre.poisson_ratio, pre.friction_angle)
    res = generate_packing(pre.n_particles, 2, make_radii(pre.n_particles, 2, pre.diameter), law, pre.pressure,
                           seed=0, initial_fraction=pre.initial_fraction)
    ss = start_state(res.packing, res.contacts, res.state)
    path = CompressionPath(pre.pressure, control="stress", increment=0.05 * pre.pressure, max_stress_ratio=20.0,
                           max_increments=400 if not quick else 60)
    solver = IncrementSolver(law, "simulation", tolerance=1e-6)
    t0 = time.perf_counter()
    ss, ds, recs = run_path(solver, ss, path)
    t = time.perf_counter() - t0
    peak = max(r.stress_ratio for r in recs) if recs else float("nan")
    return {"case": "biaxial-A", "size": f"{res.packing.n_particles} disks", "time_s": t, "baseline": "-",
            "baseline_s": float("nan"), "ratio": float("nan"), "target": "< 10 s", "pass": t < 10,
            "note": f"{len(recs)} increments, peak stress ratio {peak:.3f}; {ds.status}"}


def _triaxial(ss, law, budget: float, tolerance: float):
    """Strain-controlled triaxial test (lateral stress held) for ``budget`` seconds:
    (seconds, axial strain reached, status)."""
    from granmech.runs.loading import CompressionPath, run_path

    path = CompressionPath(69e3, control="strain", increment=5e-4, max_axial_strain=0.05, initial_fraction=0.01,
                           min_fraction=1e-3, max_increments=100000)
    solver = IncrementSolver(law, "simulation", tolerance=tolerance, max_iterations=30)
    t0 = time.perf_counter()
    reached = [0.0]

    def stop_on_budget(state, rec, ds):
        reached[0] = rec.strain[2, 2]
        if time.perf_counter() - t0 > budget:
            raise TimeoutError

    try:
        _, ds, recs = run_path(solver, ss, path, on_increment=stop_on_budget)
        status = ds.status
    except TimeoutError:
        status = f"stopped after the {budget:.0f} s budget"
    return time.perf_counter() - t0, reached[0], status


def case_triaxial_yade(quick: bool, tolerance: float = 1e-6):
    from granmech.io import read_packing

    path_file = DATA / "yade_N100_13digits.spheres"
    if not path_file.exists():
        return None
    pf = read_packing(str(path_file))
    law = HertzMindlin(29e9, 0.2, 15.0)
    cs = detect_contacts(pf.packing)
    ss = start_state(pf.packing, cs, law.initial_state(cs, pf.packing.radii))
    t, reached, status = _triaxial(ss, law, 20.0 if quick else 120.0, tolerance)
    return {"case": "triaxial-yade", "size": "100 spheres", "time_s": t, "baseline": "YADE 7-15 s",
            "baseline_s": 7.0, "ratio": t / 7.0, "target": "5% in < 0.75 s",
            "pass": reached >= 0.05 and t < 0.75, "note": f"axial strain reached {100 * reached:.3f}% at tolerance {tolerance:g}: {status}"}


def case_triaxial_1000(quick: bool, tolerance: float = 1e-6):
    from granmech.generation.compaction import generate_packing, make_radii

    n = 300 if quick else 1000
    law = HertzMindlin(29e9, 0.2, 15.0)
    res = generate_packing(n, 3, make_radii(n, 3, 0.6e-3), law, 69e3, seed=0)
    ss = start_state(res.packing, res.contacts, res.state)
    t, reached, status = _triaxial(ss, law, 20.0 if quick else 120.0, tolerance)
    return {"case": "triaxial-1000", "size": f"{n} spheres, {res.contacts.n_contacts} contacts", "time_s": t,
            "baseline": "YADE 111-220 s", "baseline_s": 111.0, "ratio": t / 111.0, "target": "5% in < 2 s",
            "pass": reached >= 0.05 and t < 2.0, "note": f"axial strain reached {100 * reached:.3f}% at tolerance {tolerance:g}: {status}"}


def _factorization_time(ss, law):
    """Seconds of one factorization of the particle tangent of ``ss`` (the free dofs,
    stabilised, as an increment factorizes it; the best of 20, or of 5 above 2000
    unknowns) and the number of unknowns."""
    from granmech.engines.newton_algebra import stabilised_free_block
    from granmech.engines.newton import free_particle_dofs

    pk, cs, st = ss.packing, ss.contacts, ss.contact_state
    kn, kt = law.stiffness(st, cs, pk.radii)
    asm = assemble(cs, contact_stiffness_matrices(kn, kt, cs.normal), pk.volume)
    _, free = free_particle_dofs(cs, kn, kt, pk.periodic)
    kqq = stabilised_free_block(asm, free)
    return best(lambda: factorize(kqq), repeat=20 if len(free) < 2000 else 5)[0], len(free)


def case_floor(quick: bool, tolerance: float = 1e-6):
    from granmech.generation.compaction import generate_packing, make_radii
    from granmech.io import read_packing
    from granmech.runs.loading import CompressionPath, DriverState, run_path

    path_file = DATA / "yade_N100_13digits.spheres"
    if not path_file.exists():
        return None
    law = HertzMindlin(29e9, 0.2, 15.0)
    pf = read_packing(str(path_file))
    cs = detect_contacts(pf.packing)
    ss = start_state(pf.packing, cs, law.initial_state(cs, pf.packing.radii))
    t_yade, n_yade = _factorization_time(ss, law)
    solver = IncrementSolver(law, "simulation", tolerance=tolerance, max_iterations=30)
    lateral = {k: 0.0 for k in ("xx", "yy", "xy", "yz", "zx")}
    largest, iterations, tries, state = 0.0, 10**9, [], ss
    for eps in (0.003, 0.004, 0.005):  # post-peak states (the peak is at ~0.07 %)
        path = CompressionPath(69e3, control="strain", increment=5e-4, max_axial_strain=eps, initial_fraction=0.01,
                               min_fraction=1e-3, max_increments=100000)
        driver = None if state is ss else DriverState(phase="compression", step_fraction=0.01)
        state, _, _ = run_path(solver, state, path, driver)
        step, ok, its = 2e-5, 0.0, 0
        while step <= 0.01:  # each try from the same state
            _, rec = solver.step(state, Control.mixed(3, lateral, {"zz": step}))
            if not rec.converged:
                break
            ok, its, step = step, rec.iterations, 2 * step
            iterations = min(iterations, rec.iterations)
        tries.append(f"{100 * state.strain[2, 2]:.2f} %: {ok:.0e} in {its} iterations")
        largest = max(largest, ok)
    n_min = int(np.ceil(0.045 / largest)) if largest > 0 else 10**9
    n = 300 if quick else 1000
    res = generate_packing(n, 3, make_radii(n, 3, 0.6e-3), law, 69e3, seed=0)
    t_big, n_big = _factorization_time(start_state(res.packing, res.contacts, res.state), law)
    floor_yade = n_min * iterations * t_yade
    floor_big = n_min * t_big
    note = (f"one Cholesky factorization: YADE packing ({n_yade} unknowns) {1e3 * t_yade:.2f} ms, {n} spheres "
            f"({n_big} unknowns) {t_big:.3f} s, so the targets allow {0.75 / t_yade:.0f} and {2.0 / t_big:.1f} "
            f"factorizations for the whole 5 % path.  Largest increment that converges from post-peak states "
            f"({'; '.join(tries)}): >= {n_min} increments for the 4.5 % past 0.5 %.  Factorizations alone, at "
            f">= {iterations} iterations an increment (the fewest seen): YADE packing >= {floor_yade:.1f} s "
            f"(target 0.75 s); {n} spheres at one per increment >= {floor_big:.0f} s (target 2 s)")
    return {"case": "floor", "size": f"100 and {n} spheres", "time_s": floor_yade, "baseline": "-",
            "baseline_s": float("nan"), "ratio": float("nan"), "target": "floor <= target",
            "pass": floor_yade <= 0.75 and floor_big <= 2.0, "note": note}


def case_memory(quick: bool, backend: str = "cg"):
    n = 100_000 if quick else 1_000_000
    pk = jittered_hexagonal(n)
    law = LinearBonded(1.75e6, 8.8e5)
    cs = detect_contacts(pk)
    ss = start_state(pk, cs, law.initial_state(cs, pk.radii))
    solver = IncrementSolver(law, "simulation", tolerance=1e-6, backend=backend)
    t0 = time.perf_counter()
    _, rec = solver.step(ss, Control.stress_path(2, {"yy": 100.0}))
    t = time.perf_counter() - t0
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    return {"case": "memory", "size": f"{pk.n_particles} disks", "time_s": t, "baseline": "-",
            "baseline_s": float("nan"), "ratio": float("nan"), "target": "peak < 8 GB",
            "pass": peak_gb < 8, "note": f"peak RSS {peak_gb:.2f} GB (whole process), {backend} solver, converged={rec.converged}"}


CASES = {"increment": case_increment, "biaxial-A": case_biaxial, "triaxial-yade": case_triaxial_yade,
         "triaxial-1000": case_triaxial_1000, "floor": case_floor, "memory": case_memory}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes")
    parser.add_argument("--cases", default=",".join(CASES), help="comma-separated subset of " + ", ".join(CASES))
    parser.add_argument("--tolerance", type=float, default=1e-6,
                        help="equilibrium tolerance of the triaxial cases (the targets are at 1e-6, the default)")
    args = parser.parse_args(argv)
    rows = []
    for name in args.cases.split(","):
        print(f"running {name} ...", file=sys.stderr, flush=True)
        extra = {"tolerance": args.tolerance} if name.startswith("triaxial") or name == "floor" else {}
        row = CASES[name](args.quick, **extra)
        if row is not None:
            rows.append(row)
            print(f"{row['case']:14s} {row['size']:34s} {row['time_s']:9.3f} s  baseline {row['baseline']} "
                  f"{row['baseline_s']:.3f} s  ratio {row['ratio']:.2f}  target {row['target']}: "
                  f"{'PASS' if row['pass'] else 'MISS'}  ({row['note']})", flush=True)
    return rows


if __name__ == "__main__":
    main()
