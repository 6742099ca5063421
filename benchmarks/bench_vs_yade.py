"""granmech against YADE in one run: the same packings, the same drained triaxial test.

    python benchmarks/bench_vs_yade.py                       # 100 spheres to 5 %, ~30 s
    python benchmarks/bench_vs_yade.py --sizes 100,1000      # + 1000 spheres: ~4 min more (YADE ~60 s,
                                                             # granmech ~130 s) + 2.2 min preparing them once
    python benchmarks/bench_vs_yade.py --quick               # to 1 % axial strain: a check of the harness
    python benchmarks/bench_vs_yade.py --repeat 3 --rate 5 --out /tmp/bench_vs_yade
    python benchmarks/bench_vs_yade.py --sizes 1000 --threads 1 --tolerance 3e-3   # granmech's solver settings

Not part of the test suite (pytest collects ``tests/`` only) and nothing here asserts.
Needs YADE (``apt-get install yade``; 2023.02a here) and the scripts of
``shared/yade-bench`` (``--yade-bench``), which are copied into ``--out`` and run there
(they write beside themselves); everything this script writes goes under ``--out``.

What it does, per size N:

1. YADE prepares its packing once (``prepare.py N``: a frictionless isotropic compression
   to 69 kPa, then friction 15 deg on and re-equilibrated; ``iso_N<N>.txt`` and
   ``iso_N<N>.yade.gz``), unless ``--out`` already holds them from an earlier run.
2. Then, ``--repeat`` times, interleaved so that machine drift hits both sides alike:
   YADE's triaxial test (``yade -x -n -j1 triax.py N RATE``: the lateral stresses held at
   69 kPa by PeriTriaxController, the axial strain at RATE 1/s to 5 %), then granmech's
   (``granmech run CONFIG``: the relaxation engine on YADE's ``iso_N<N>.txt``, read as it
   is -- ``granmech.io.yade`` reads its ``# hSize`` cell -- Hertz-Mindlin with no-slip
   tangential stiffness as YADE's, 15 deg, strain increments of 5e-4, the simulation
   method only), then the start-up probe of each (below).

Measured:

* **CPU s**: user + sys of the child process, from ``resource.getrusage(RUSAGE_CHILDREN)``
  before and after it, start-up included on both sides (interpreter, imports, reading
  the packing; YADE's ``O.load`` of its saved state).
* **start-up**: the same measure of a run that does no loading: YADE's ``triax.py N RATE
  0`` (its wall-clock cap of 0 s stops it after the state at 0 strain is recorded, before
  the first DEM step) and granmech's run of the same configuration with
  ``max_increments = 1`` (one increment of the isotropic confinement, ~80 steps).
  **net CPU s** = CPU s - start-up.  YADE also times its own loop (``timings.csv``: wall
  seconds of the phase, one thread); granmech records no timing of its own.
* **steps**: YADE's DEM steps of the phase (``timings.csv``); granmech's relaxation steps,
  the ``iterations`` column of ``simulation/history.csv`` summed over every recorded
  increment (confinement and compression; docs/conventions.md: "iterations counts the
  steps"; steps of a halved and retried increment are not recorded there).
* At axial strains of 0.1 / 0.5 / 1 / 2 / 5 % (1 % and below with ``--quick``), linearly
  interpolated on each side's curve:
  - the **stress ratio** sigma_1 / sigma_3 of the principal stresses of the symmetric
    stress tensor on both sides (YADE's ``s1_over_s3``; granmech's from the six stress
    columns of its history -- its own ``stress_ratio`` column is sigma_zz / sigma_xx,
    not used); q/p as well in the CSV;
  - the **sliding fraction** by YADE's definition on both sides: contacts with
    ``|f_t| >= 0.999 f_n tan(phi)`` among those with a normal force (YADE's
    ``sliding_fraction``; granmech's ``at_cone_fraction``).  granmech's own
    ``sliding_fraction`` (slid during the increment) is in the CSV as ``slid_incr``;
  - the mean lateral stress (sxx + syy) / 2 that each side's controller held (target
    69 kPa: PeriTriaxController lags behind it at 5/s, most with 100 spheres).

The axial strain is YADE's: engineering, ``1 - F_zz`` from the isotropic state.
granmech's ``strain_zz`` is the sum of its increments, each applied to the current cell
(a logarithmic strain), so its curve is put on YADE's measure by ``ea = 1 - prod(1 -
d eps_zz)`` over its compression increments from the end of its confinement, and it is
run to ``-ln(1 - 0.05)`` (5.13 %) so as to reach 5 % of YADE's measure.  granmech's
isotropic state is its own confinement of YADE's packing to exactly 69 kPa (YADE's state
has shear stresses of a few kPa, which its controller does not hold).

Output under ``--out``: ``yade/`` (the scripts, packings, YADE's outputs), ``runs/``
(granmech's configurations and runs), ``logs/``, ``bench_vs_yade.csv`` (one row per
size, repeat and side: the table), ``bench_vs_yade_strains.csv`` (one row per size,
repeat, side and strain).
"""

from __future__ import annotations

import argparse
import csv
import datetime
import math
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "yade-bench"
STRAINS = (0.001, 0.005, 0.01, 0.02, 0.05)
EA_MAX, EA_QUICK = 0.05, 0.01


def _children_cpu():
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_timed(cmd, cwd, log, env=None):
    """Run ``cmd`` in ``cwd``, stdout and stderr to ``log``; (rc, CPU s, wall s)."""
    c0, t0 = _children_cpu(), time.perf_counter()
    with open(log, "w") as fh:
        rc = subprocess.run(cmd, cwd=cwd, stdout=fh, stderr=subprocess.STDOUT, env=env).returncode
    return rc, _children_cpu() - c0, time.perf_counter() - t0


def _fail(what, log, rc):
    tail = Path(log).read_text(errors="replace").splitlines()[-15:]
    sys.exit(f"{what} failed (exit {rc}); the end of {log}:\n" + "\n".join(tail))


def granmech_exe():
    """The console script beside this interpreter (not a pyenv shim: its bash would be timed)."""
    here = Path(sys.executable).parent / "granmech"
    return str(here) if here.exists() else (shutil.which("granmech") or "granmech")


# ---------------------------------------------------------------- YADE side

def setup_yade(out: Path, bench: Path, quick: bool) -> Path:
    ydir = out / "yade"
    ydir.mkdir(parents=True, exist_ok=True)
    for name in ("common.py", "prepare.py", "triax.py", "README.md"):
        dst = ydir / name
        if dst.exists():
            dst.chmod(0o644)
        shutil.copyfile(bench / name, dst)
    if quick:  # triax.py runs to a fixed 5 %: a copy to 1 % (its marks too, else it never ends)
        text = (bench / "triax.py").read_text()
        for old, new in (("EA_MAX = 0.05", f"EA_MAX = {EA_QUICK}"), ("range(1, 51)", "range(1, 11)")):
            if old not in text:
                sys.exit(f"--quick: cannot find {old!r} in {bench / 'triax.py'} to stop it at 1 %")
            text = text.replace(old, new)
        (ydir / "triax_quick.py").write_text(text)
    return ydir


def _timings_row(ydir: Path, n: int, phase: str):
    rows = [r for r in csv.reader(open(ydir / "timings.csv")) if len(r) == 4 and int(r[0]) == n and r[1] == phase]
    if not rows:
        sys.exit(f"no {phase} row for N={n} in {ydir / 'timings.csv'}")
    return float(rows[-1][2]), int(rows[-1][3])


def yade_prepare(args, ydir: Path, n: int):
    if (ydir / f"iso_N{n}.txt").exists() and (ydir / f"iso_N{n}.yade.gz").exists():
        print(f"N={n}: YADE's packing from an earlier run: {ydir / f'iso_N{n}.txt'}", flush=True)
        return None
    print(f"N={n}: YADE prepares its packing (prepare.py {n}) ...", flush=True)
    log = args.out / "logs" / f"yade_prepare_N{n}.log"
    rc, cpu, wall = run_timed([args.yade, "-x", "-n", "-j1", "prepare.py", str(n)], ydir, log)
    if rc:
        _fail(f"yade prepare.py {n}", log, rc)
    print(f"N={n}: prepared in {cpu:.1f} s CPU ({wall:.1f} s wall)", flush=True)
    return cpu


def yade_triax(args, ydir: Path, n: int, rep: int, wall_cap=None):
    script = "triax_quick.py" if args.quick else "triax.py"
    cmd = [args.yade, "-x", "-n", "-j1", script, str(n), f"{args.rate:g}"]
    tag = f"N{n}_rate{args.rate:g}"
    if wall_cap is not None:  # the start-up probe: no DEM step
        cmd.append(str(wall_cap))
        log = args.out / "logs" / f"yade_startup_{tag}_r{rep}.log"
    else:
        log = args.out / "logs" / f"yade_triax_{tag}_r{rep}.log"
    rc, cpu, wall = run_timed(cmd, ydir, log)
    if rc:
        _fail(" ".join(cmd), log, rc)
    loop_wall, steps = _timings_row(ydir, n, f"triax_rate{args.rate:g}")
    res = {"cpu": cpu, "wall": wall, "loop_wall": loop_wall, "steps": steps}
    if wall_cap is None:
        keep = args.out / f"yade_triax_{tag}_r{rep}.csv"
        shutil.copyfile(ydir / f"triax_{tag}.csv", keep)
        res["curve"] = yade_curve(keep)
    return res


def yade_curve(path):
    rows = list(csv.DictReader(open(path)))
    col = lambda k: np.array([float(r[k]) for r in rows])
    return {"ea": col("ea"), "s1s3": col("s1_over_s3"), "qp": col("q_over_p"),
            "sliding": col("sliding_fraction"), "slid_incr": np.full(len(rows), np.nan),
            "lateral": 0.5 * (col("sxx") + col("syy"))}


# ---------------------------------------------------------------- granmech side

CONFIG = """\
# written by benchmarks/bench_vs_yade.py: YADE's drained triaxial test on its own packing
[packing]
file = "{packing}"

[law]
name = "hertz-mindlin"
shear_modulus = 29e9
poisson_ratio = 0.2
friction_angle = 15.0
tangential = "no-slip"

[loading]
confinement = 69000.0
control = "strain"
increment = 5e-4
max_axial_strain = {max_strain!r}
max_increments = {max_increments}

[solver]
methods = ["simulation"]
engine = "relaxation"
{solver_extra}
[output]
folder = "{folder}"
"""


def _solver_extra(args) -> str:
    """The [solver] lines of ``--tolerance`` and ``--threads`` (none: the engine's defaults)."""
    out = ""
    if args.tolerance is not None:
        out += f"tolerance_relaxation = {args.tolerance!r}\n"
    if args.threads is not None:
        out += f"threads = {args.threads}\n"
    return out


def granmech_triax(args, ydir: Path, n: int, rep: int, probe=False):
    ea_max = EA_QUICK if args.quick else EA_MAX
    name = f"gm_N{n}_r{rep}" + ("_startup" if probe else "")
    runs = args.out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    cfg = runs / f"{name}.toml"
    cfg.write_text(CONFIG.format(packing=(ydir / f"iso_N{n}.txt").resolve(), folder=(runs / name).resolve(),
                                 max_strain=-math.log(1.0 - ea_max) + 1e-5,
                                 max_increments=1 if probe else 8000, solver_extra=_solver_extra(args)))
    log = args.out / "logs" / f"{name}.log"
    rc, cpu, wall = run_timed([args.granmech, "run", str(cfg), "--overwrite"], runs, log)
    if rc:
        _fail(f"granmech run {cfg}", log, rc)
    if probe:
        return {"cpu": cpu, "wall": wall}
    hist = runs / name / "simulation" / "history.csv"
    rows = list(csv.DictReader(open(hist)))
    steps = sum(int(r["iterations"]) for r in rows)
    comp = [r for r in rows if r["phase"] == "compression"]
    conf = [r for r in rows if r["phase"] == "confinement"]
    return {"cpu": cpu, "wall": wall, "loop_wall": float("nan"), "steps": steps,
            "steps_compression": sum(int(r["iterations"]) for r in comp),
            "increments": len(comp), "curve": granmech_curve(conf[-1], comp)}


def _principal(r):
    s = np.array([[r["stress_xx"], r["stress_xy"], r["stress_zx"]],
                  [r["stress_xy"], r["stress_yy"], r["stress_yz"]],
                  [r["stress_zx"], r["stress_yz"], r["stress_zz"]]], dtype=float)
    return np.sort(np.linalg.eigvalsh(s))[::-1]


def granmech_curve(iso, comp):
    """The path from granmech's isotropic state on YADE's strain measure (module docstring)."""
    rows = [iso] + comp
    eps = np.array([float(r["strain_zz"]) for r in rows])
    ea = 1.0 - np.concatenate([[1.0], np.cumprod(1.0 - np.diff(eps))])
    s1s3, qp = [], []
    for r in rows:
        s1, s2, s3 = _principal(r)
        p = (s1 + s2 + s3) / 3
        q = math.sqrt(((s1 - s2) ** 2 + (s2 - s3) ** 2 + (s3 - s1) ** 2) / 2)
        s1s3.append(s1 / s3)
        qp.append(q / p)
    col = lambda k: np.array([float(r[k]) for r in rows])
    return {"ea": ea, "s1s3": np.array(s1s3), "qp": np.array(qp),
            "sliding": col("at_cone_fraction"), "slid_incr": col("sliding_fraction"),
            "lateral": 0.5 * (col("stress_xx") + col("stress_yy"))}


def at(curve, key, ea):
    x = curve["ea"]
    if ea > x.max() + 1e-9:
        return float("nan")
    return float(np.interp(ea, x, curve[key]))


# ---------------------------------------------------------------- driver

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="100", help="sphere counts, comma-separated (default 100)")
    ap.add_argument("--rate", type=float, default=5.0, help="YADE's axial strain rate, 1/s (default 5)")
    ap.add_argument("--repeat", type=int, default=1, help="interleaved repeats per size (default 1)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_vs_yade"), help="everything is written here")
    ap.add_argument("--quick", action="store_true", help="to 1 %% axial strain instead of 5 %%")
    ap.add_argument("--yade", default="/usr/bin/yade", help="YADE executable (default /usr/bin/yade)")
    ap.add_argument("--yade-bench", type=Path, default=SHARED, help=f"the YADE scripts (default {SHARED})")
    ap.add_argument("--granmech", default=granmech_exe(), help="granmech executable")
    ap.add_argument("--tolerance", type=float, default=None,
                    help="granmech's solver.tolerance_relaxation (default: the engine's, 1e-4)")
    ap.add_argument("--threads", type=int, default=None,
                    help="granmech's solver.threads (default: the engine's, every usable core)")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    args.out = args.out.resolve()
    (args.out / "logs").mkdir(parents=True, exist_ok=True)
    ydir = setup_yade(args.out, args.yade_bench, args.quick)
    strains = [e for e in STRAINS if e <= (EA_QUICK if args.quick else EA_MAX) + 1e-12]
    try:
        yver = subprocess.run([args.yade, "--version"], capture_output=True, text=True).stdout.strip()
    except OSError as exc:
        sys.exit(f"cannot run YADE ({args.yade}): {exc}")
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
    except OSError:
        commit = "?"
    print(f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, "
          f"{yver or 'YADE ?'}, granmech {commit}, {args.granmech}; solver: "
          f"{_solver_extra(args).strip().replace(chr(10), ', ') or 'the engine defaults'}", flush=True)

    results = []  # (n, rep, side, dict)
    prep = {}
    for n in sizes:
        prep[n] = yade_prepare(args, ydir, n)
        for rep in range(args.repeat):
            y = yade_triax(args, ydir, n, rep)
            print(f"N={n} r{rep} YADE:     {y['cpu']:7.2f} s CPU, {y['steps']} steps "
                  f"(its loop {y['loop_wall']:.2f} s wall)", flush=True)
            g = granmech_triax(args, ydir, n, rep)
            print(f"N={n} r{rep} granmech: {g['cpu']:7.2f} s CPU, {g['steps']} steps "
                  f"({g['increments']} increments)", flush=True)
            y["startup"] = yade_triax(args, ydir, n, rep, wall_cap=0)["cpu"]
            g["startup"] = granmech_triax(args, ydir, n, rep, probe=True)["cpu"]
            print(f"N={n} r{rep} start-up: YADE {y['startup']:.2f} s, granmech {g['startup']:.2f} s CPU",
                  flush=True)
            results += [(n, rep, "YADE", y), (n, rep, "granmech", g)]

    # ------------------------------------------------------------ the table
    table = []
    for n, rep, side, r in results:
        y = next(d for m, k, s, d in results if m == n and k == rep and s == "YADE")
        net = r["cpu"] - r["startup"]
        y_net = y["cpu"] - y["startup"]
        table.append({"size": n, "repeat": rep, "side": side, "cpu_s": r["cpu"], "startup_cpu_s": r["startup"],
                      "net_cpu_s": net, "own_loop_wall_s": r["loop_wall"], "steps": r["steps"],
                      "cpu_ratio": r["cpu"] / y["cpu"], "net_cpu_ratio": net / y_net,
                      "us_per_step": net / r["steps"] * 1e6})
    print()
    print(f"{'size':>5} {'rep':>3} {'side':<9} {'CPU s':>8} {'start-up':>8} {'net CPU':>8} {'own loop':>8} "
          f"{'steps':>8} {'us/step':>7} {'CPU gm/YADE':>11} {'net gm/YADE':>11}")
    for t in table:
        loop = "" if math.isnan(t["own_loop_wall_s"]) else f"{t['own_loop_wall_s']:.2f}"
        ratio = ("" if t["side"] == "YADE" else f"{t['cpu_ratio']:.2f}")
        nratio = ("" if t["side"] == "YADE" else f"{t['net_cpu_ratio']:.2f}")
        print(f"{t['size']:>5} {t['repeat']:>3} {t['side']:<9} {t['cpu_s']:>8.2f} {t['startup_cpu_s']:>8.2f} "
              f"{t['net_cpu_s']:>8.2f} {loop:>8} {t['steps']:>8} {t['us_per_step']:>7.1f} {ratio:>11} {nratio:>11}")
    for n in sizes:
        if prep[n] is not None:
            print(f"(YADE's preparation of N={n}: {prep[n]:.1f} s CPU, not in the table)")

    strain_rows = []
    print()
    print("stress ratio s1/s3 (principal) and sliding fraction (|f_t| >= 0.999 mu f_n) at axial strain "
          "(engineering, from the isotropic state):")
    head = "".join(f"{e:>15.1%}" for e in strains)
    print(f"{'size':>5} {'rep':>3} {'':<22}{head}")
    for n, rep, side, r in results:
        c = r["curve"]
        for e in strains:
            strain_rows.append({"size": n, "repeat": rep, "side": side, "axial_strain": e,
                                "s1_over_s3": at(c, "s1s3", e), "q_over_p": at(c, "qp", e),
                                "sliding_fraction": at(c, "sliding", e), "slid_incr": at(c, "slid_incr", e),
                                "lateral_stress_pa": at(c, "lateral", e)})
    for n in sizes:
        first = {s: r["curve"] for m, k, s, r in results if m == n and k == 0}
        for rep in range(args.repeat):
            pick = {s: r["curve"] for m, k, s, r in results if m == n and k == rep}
            if rep and all(np.array_equal(pick[s][key], first[s][key], equal_nan=True)
                           for s in pick for key in pick[s]):
                print(f"{n:>5} {rep:>3} the same curves as repeat 0 on both sides, bit for bit")
                continue
            for key, label, fmt in (("s1s3", "s1/s3", "{:.3f}"), ("sliding", "sliding", "{:.1%}")):
                for side in ("YADE", "granmech"):
                    vals = "".join(f"{fmt.format(at(pick[side], key, e)):>15}" for e in strains)
                    print(f"{n:>5} {rep:>3} {label + ' ' + side:<22}{vals}")
                diff = [at(pick["granmech"], key, e) - at(pick["YADE"], key, e) for e in strains]
                if key == "s1s3":
                    rel = [d / at(pick["YADE"], key, e) for d, e in zip(diff, strains)]
                    vals = "".join(f"{v:>+15.1%}" for v in rel)
                    print(f"{n:>5} {rep:>3} {'s1/s3 gm/YADE - 1':<22}{vals}")
                else:
                    vals = "".join(f"{v * 100:>+12.1f} pt" for v in diff)
                    print(f"{n:>5} {rep:>3} {'sliding gm - YADE':<22}{vals}")
            for side in ("YADE", "granmech"):  # what each controller held: the target is 69 kPa
                vals = "".join(f"{at(pick[side], 'lateral', e) / 1e3:>11.1f} kPa" for e in strains)
                print(f"{n:>5} {rep:>3} {'(sxx+syy)/2 ' + side:<22}{vals}")

    for fname, rows in (("bench_vs_yade.csv", table), ("bench_vs_yade_strains.csv", strain_rows)):
        with open(args.out / fname, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print(f"\nwritten: {args.out / 'bench_vs_yade.csv'}, {args.out / 'bench_vs_yade_strains.csv'}")


if __name__ == "__main__":
    main()
