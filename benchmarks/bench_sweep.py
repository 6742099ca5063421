"""Benchmark of ``granmech sweep`` (issue 15): parallel efficiency and overhead per task.

Two measurements, in one process, printed as they finish:

(a) **Parallel efficiency.** The cases of a real sweep (default: 3D Hertz-Mindlin glass
    beads as in examples/sweep_pressure.toml, 300 spheres, 4 pressures x 3 seeds: a
    packing and its moduli by both methods, 3-5 s each) are run one by one in this process (``run_case``: the serial
    time is the sum of their times), then as a sweep on a ``LocalCluster`` of
    ``--workers`` processes.  Speed-up = serial time / sweep wall time, given with and
    without the cluster's start-up (measured alone just before); efficiency = speed-up /
    workers.  Goal: a speed-up of at least 1.7 on 2 workers.
(b) **Overhead per task.** Sweeps of ``--trivial`` and twice as many cases that do
    almost nothing (a 36-disk packing file read, its contacts and its uniform-strain
    moduli: ~10-40 ms): the difference of their wall times per added case, less the
    added case's own time divided among the workers.  The fixed costs (the cluster's
    start-up, the workers' first imports, the tables, the shut-down) cancel; what is
    left is the submission, the scheduling, the transfer of each result, its atomic
    case file.  Goal: at most 50 ms.  Also printed: everything but the start-up and the
    cases' own time, per case of the larger sweep (the fixed costs spread over it).

Both sweeps also check that the rows equal the serial ones (a) or are all "ok" (b).
The machine's load average is printed, and for (a) the cases' times inside the workers
against their serial times and the CPU seconds of the workers (``RUSAGE_CHILDREN``)
and of this process against the serial CPU seconds: on a shared machine the wall-time
speed-up measures the contention as much as the sweep, while the CPU ratio says what
the parallel run costs in work.

    python benchmarks/bench_sweep.py                 # about 3 minutes on 2 cores
    python benchmarks/bench_sweep.py --quick         # 4 small cases, 40 and 80 trivial ones
    python benchmarks/bench_sweep.py --workers 4 --n 300
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # (as the command line sets it; before numpy)

REAL = """
[base]
dim = 3
n = {n}
diameter = 0.6e-3
shear_modulus = 29e9
poisson_ratio = 0.2
friction_angle = 15.0
methods = ["uniform-strain", "simulation"]

[grid]
pressure = {pressures}
seeds = {seeds}

[output]
folder = "real"
"""

TRIVIAL = """
[base]
packing = "p.npz"
methods = ["uniform-strain"]

[grid]
contact_tolerance = {tolerances}

[output]
folder = "trivial"
"""


def _cluster_start(workers: int) -> float:
    """Seconds to start (and have ready) the local cluster of a sweep on ``workers``
    processes (granmech.ensembles.sweep.DaskBackend's, started the same way)."""
    from granmech.runtime.backends import DaskBackend

    t0 = time.perf_counter()
    client, cluster = DaskBackend(workers=workers)._client()
    client.wait_for_workers(workers)
    seconds = time.perf_counter() - t0
    client.close()
    cluster.close()
    return seconds


def _records(folder: str) -> list[dict]:
    cases = os.path.join(folder, "cases")
    return [json.load(open(os.path.join(cases, name), encoding="utf-8")) for name in sorted(os.listdir(cases))]


def bench_efficiency(tmp: str, workers: int, n: int, pressures: list, seeds: list) -> dict:
    from granmech.runtime.backends import DaskBackend
    from granmech.ensembles.tasks import run_case
    from granmech.ensembles.sweep_file import load_sweep
    from granmech.ensembles.sweep import run_sweep

    path = os.path.join(tmp, "real.toml")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(REAL.format(n=n, pressures=json.dumps(pressures), seeds=json.dumps(seeds)))
    sweep = load_sweep(path)
    print(f"(a) {len(sweep.cases)} cases of {n} spheres: serially in this process ...", flush=True)
    t0, cpu0 = time.perf_counter(), time.process_time()
    serial = {case.id: run_case(case.task) for case in sweep.cases}
    serial_wall, serial_cpu = time.perf_counter() - t0, time.process_time() - cpu0
    serial_sum = sum(r["wall_s"] for r in serial.values())
    print(f"    serial: {serial_sum:.1f} s (sum of the cases' times; {serial_wall:.1f} s wall, {serial_cpu:.1f} s "
          "CPU)", flush=True)
    start = _cluster_start(workers)
    print(f"    cluster start-up alone: {start:.2f} s", flush=True)
    children = _children_cpu()
    t0, cpu0 = time.perf_counter(), time.process_time()
    outcome = run_sweep(sweep, DaskBackend(workers=workers))
    wall = time.perf_counter() - t0
    parent_cpu, workers_cpu = time.process_time() - cpu0, _children_cpu() - children
    records = _records(sweep.folder)
    same = all(rec["values"] == serial[rec["case"]]["values"] for rec in records)
    parallel_sum = sum(rec["wall_s"] for rec in records)
    result = {"cases": len(sweep.cases), "serial_s": serial_sum, "serial_cpu_s": serial_cpu, "sweep_s": wall,
              "start_s": start, "speedup": serial_sum / wall, "speedup_after_start": serial_sum / (wall - start),
              "cases_s_in_workers": parallel_sum, "workers_cpu_s": workers_cpu, "parent_cpu_s": parent_cpu,
              "failed": outcome.failed, "same_numbers": same}
    print(f"    sweep on {workers} workers: {wall:.1f} s wall; speed-up {result['speedup']:.2f} "
          f"({result['speedup'] / workers:.0%} efficiency), {result['speedup_after_start']:.2f} without the "
          f"start-up ({result['speedup_after_start'] / workers:.0%}); goal >= 1.7; rows equal to the serial "
          f"ones: {same}", flush=True)
    print(f"    the cases took {parallel_sum:.1f} s in the workers (serially {serial_sum:.1f} s: "
          f"x{parallel_sum / serial_sum:.2f}, the machine's contention); CPU: workers {workers_cpu:.1f} s + "
          f"scheduler and client {parent_cpu:.1f} s against {serial_cpu:.1f} s serially "
          f"(x{(workers_cpu + parent_cpu) / serial_cpu:.2f})", flush=True)
    return result


def _children_cpu() -> float:
    """CPU seconds of the finished child processes (the cluster's workers, once closed)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _trivial_sweep(tmp: str, name: str, count: int, workers: int) -> tuple[float, float, int]:
    """(wall time, the cases' own time, failures) of a sweep of ``count`` trivial cases."""
    from granmech.runtime.backends import DaskBackend
    from granmech.ensembles.sweep_file import load_sweep
    from granmech.ensembles.sweep import run_sweep

    path = os.path.join(tmp, f"{name}.toml")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(TRIVIAL.format(tolerances=json.dumps([k * 1e-12 for k in range(count)])).replace(
            'folder = "trivial"', f'folder = "{name}"'))
    sweep = load_sweep(path)
    t0 = time.perf_counter()
    outcome = run_sweep(sweep, DaskBackend(workers=workers))
    wall = time.perf_counter() - t0
    return wall, sum(r["wall_s"] for r in _records(sweep.folder)), outcome.failed


def bench_overhead(tmp: str, workers: int, count: int) -> dict:
    from granmech.generation.compaction import generate_packing, make_radii
    from granmech.io import write_packing
    from granmech.laws import make_law

    law = make_law("hertz-mindlin", shear_modulus=2.1e9, poisson_ratio=0.1, friction_angle=15.0)
    res = generate_packing(36, 2, make_radii(36, 2, 12.7e-3, 1 / 1.4, 0.5), law, 17.25e3, seed=0)
    write_packing(os.path.join(tmp, "p.npz"), res.packing, res.contacts, res.state,
                  {"law": {"name": "hertz-mindlin", "parameters": {"shear_modulus": 2.1e9, "poisson_ratio": 0.1,
                                                                    "friction_angle": 15.0}}})
    print(f"(b) sweeps of {count} and {2 * count} trivial cases ...", flush=True)
    start = _cluster_start(workers)
    small, small_own, failed_small = _trivial_sweep(tmp, "small", count, workers)
    large, large_own, failed_large = _trivial_sweep(tmp, "large", 2 * count, workers)
    own = (large_own - small_own) / count  # (the first tasks of a worker import granmech: in both sweeps)
    marginal = (large - small) / count - own / workers
    amortized = (large - start - large_own / workers) / (2 * count)
    result = {"cases": [count, 2 * count], "sweep_s": [small, large], "start_s": start, "case_s": own,
              "overhead_s": marginal, "amortized_overhead_s": amortized, "failed": failed_small + failed_large}
    print(f"    sweeps: {small:.2f} s and {large:.2f} s wall (cluster start-up alone {start:.2f} s); a case's own "
          f"time {1e3 * own:.1f} ms: overhead {1e3 * marginal:.1f} ms per task (goal <= 50 ms); everything "
          f"but the start-up and the cases' own time, per case of the larger sweep: {1e3 * amortized:.1f} ms; "
          f"failed: {result['failed']}", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default: %(default)s)")
    parser.add_argument("--n", type=int, default=300, help="spheres per real case (default: %(default)s)")
    parser.add_argument("--trivial", type=int, default=100,
                        help="trivial cases of the smaller sweep of (b) (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="4 real cases of 60 spheres, 40 and 80 trivial ones")
    args = parser.parse_args()
    pressures, seeds = [1e4, 1e5, 1e6, 1e7], [0, 1, 2]
    n, trivial = args.n, args.trivial
    if args.quick:
        pressures, seeds, n, trivial = [1e4, 1e6], [0, 1], 60, 40
    print(f"load average before: {', '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores",
          flush=True)
    tmp = tempfile.mkdtemp(prefix="granmech-bench-sweep-")
    try:
        a = bench_efficiency(tmp, args.workers, n, pressures, seeds)
        b = bench_overhead(tmp, args.workers, trivial)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(json.dumps({"efficiency": a, "overhead": b}, indent=1))


if __name__ == "__main__":
    main()
