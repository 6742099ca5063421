"""The relaxation engine's contact states against Newton's on the same path (issue 22).

Newton drives YADE's 100-sphere packing (``data/yade/yade_N100_13digits.spheres``, glass,
friction 15 deg, ``tangential = "no-slip"`` as YADE) from the isotropic 69 kPa along a
strain-controlled triaxial path (lateral stresses held) to ``--strain``; the relaxation
engine then takes *the same increments* (each of Newton's axial strain increments in
turn, from Newton's isotropic state) at several inertial numbers, with the contact law's
increment (the engine's) and, to show what it replaced, integrated step by step as
explicit DEM codes do (``contact_law = "step"``).  At every recorded state (Newton's
and the relaxation's are the same increments): the fraction of the increment's
force-carrying contacts that slid and that were lost, the mobilisation histogram of the
state (10 bins, L1 distance), the fraction on the cone (0.999, YADE's count), the stress
ratio.  A second part (``--diagnose``) splits each increment of the step-by-step law at
the end of its loading: the contacts on the cone there and after the relaxation.

Run: ``python benchmarks/bench_contact_states.py [--strain 0.01] [--inertial 1.5e-4,5e-4,1.5e-3]``
(about 2 minutes for Newton to 1 %, seconds a relaxation path).  Process CPU seconds.
"""

from __future__ import annotations

import argparse
import math
import pickle
import time
from pathlib import Path

import numpy as np

from granmech.analysis import contact_states
from granmech.contacts import detect_contacts
from granmech.io import read_packing
from granmech.laws import HertzMindlin
from granmech.runs.loading import CompressionPath, DriverState, _control, run_path
from granmech.engines import relaxation_integrator
from granmech.engines.relaxation import RelaxationSolver
from granmech.engines.newton import IncrementSolver
from granmech.mechanics.system import start_state

DATA = Path(__file__).resolve().parents[1] / "data" / "yade" / "yade_N100_13digits.spheres"
LAW = HertzMindlin(29e9, 0.2, 15.0, tangential="no-slip")
MU = math.tan(math.radians(15.0))
#: the early path: before the first rearrangements of the network (stick-slip events),
#: where Newton's and the relaxation engine's states are one path
EARLY = 2e-3


def _stats(ss, rec) -> dict:
    st = ss.contact_state
    states = contact_states(st.normal_force, st.tangential_force, st.sliding, MU)
    return {"strain": float(rec.strain[2, 2]), "ratio": float(rec.stress_ratio), "sliding": rec.sliding_fraction,
            "lost": rec.lost_fraction, "new": rec.new_fraction, "at_cone": states["at_cone"],
            "hist": np.array(states["mobilisation"]), "steps": rec.iterations,
            "n": int((st.normal_force > 0).sum())}


def newton_path(strain: float, increment: float):
    pf = read_packing(str(DATA))
    cs = detect_contacts(pf.packing)
    ss0 = start_state(pf.packing, cs, LAW.initial_state(cs, pf.packing.radii))
    path = CompressionPath(69e3, control="strain", increment=increment, max_axial_strain=strain, max_increments=10000)
    confined = {}
    rows = []

    def keep(ss, rec, ds):
        if ds.phase == "confinement":
            confined["state"] = ss
        else:
            rows.append((_stats(ss, rec), float(rec.strain[2, 2])))

    t = time.process_time()
    _, ds, _ = run_path(IncrementSolver(LAW, "simulation"), ss0, path, on_increment=keep)
    return confined["state"], rows, time.process_time() - t, ds.status


def replay(start, strains, solver, increment):
    """The relaxation engine along the axial strains ``strains`` (Newton's recorded ones)."""
    path = CompressionPath(69e3, control="strain", increment=increment)
    ss, previous, out = start, 0.0, []
    t = time.process_time()
    for target in strains:
        ds = DriverState(phase="compression", step_fraction=(target - previous) / increment)
        nxt, rec = solver.step(ss, _control(path, ds, ss, 0.0))
        if not rec.converged:
            raise RuntimeError(f"relaxation did not converge at {target}: {rec.message}")
        out.append(_stats(nxt, rec))
        ss, previous = nxt, float(nxt.strain[2, 2])
    return out, time.process_time() - t


def histogram_noise(newton, draws: int = 200, seed: int = 0) -> float:
    """The L1 distance between two histograms of the same states drawn from the same
    distribution (Newton's, with its count of contacts): the sampling noise that a
    histogram of this packing carries (mean over states and draws)."""
    rng = np.random.default_rng(seed)
    out = []
    for n in newton:
        n.setdefault("n", newton[0].get("n", 280))  # (a cache of an earlier version: about the start's)
        p = np.clip(n["hist"], 0, None)
        p = p / p.sum()
        a = rng.multinomial(n["n"], p, size=draws) / n["n"]
        b = rng.multinomial(n["n"], p, size=draws) / n["n"]
        out.append(np.abs(a - b).sum(axis=1).mean())
    return float(np.mean(out))


def compare(newton, relaxed) -> dict:
    d = {k: np.array([abs(r[k] - n[k]) for n, r in zip(newton, relaxed)]) for k in ("sliding", "lost", "at_cone")}
    d["hist"] = np.array([np.abs(r["hist"] - n["hist"]).sum() for n, r in zip(newton, relaxed)])
    d["ratio"] = np.array([abs(r["ratio"] / n["ratio"] - 1) for n, r in zip(newton, relaxed)])
    return d


def diagnose(start, strain: float, increment: float, inertial: float):
    """The step-by-step law: contacts on the cone at the end of each increment's loading and after it."""
    real = relaxation_integrator._integrate
    log = []

    def at_cone(args):
        on = args[15] & (args[19] > 0)
        m = np.linalg.norm(args[18][on], axis=1) / (MU * args[19][on])
        return float((m >= 0.999).mean()), float((m >= 0.99).mean())

    def wrapped(*args):
        args = list(args)
        remaining, rate, max_steps = args[24], args[26], args[31]
        if np.any(remaining != 0):
            first = list(args)
            first[29], first[31] = -1.0, min(int(math.ceil(np.abs(remaining).max() / rate)) + 1, max_steps)
            out = real(*first)
            if out[0] == relaxation_integrator._REBUILD or np.any(remaining != 0):
                return out
            log.append(("loaded", *at_cone(args)))
            args[31] = max_steps - out[1]
            res = real(*args)
            res = (res[0], res[1] + out[1]) + tuple(res[2:])
        else:
            res = real(*args)
        if res[0] == relaxation_integrator._CONVERGED:
            log.append(("relaxed", *at_cone(args)))
        return res

    relaxation_integrator._integrate = wrapped
    try:
        eng = RelaxationSolver(LAW, inertial_number=inertial, contact_law="step")
        run_path(eng, start, CompressionPath(69e3, control="strain", increment=increment, max_axial_strain=strain))
    finally:
        relaxation_integrator._integrate = real
    return log


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--strain", type=float, default=0.01)
    ap.add_argument("--increment", type=float, default=5e-5, help="Newton's nominal axial increment")
    ap.add_argument("--inertial", default="1.5e-4,5e-4,1.5e-3")
    ap.add_argument("--step-inertial", default="1.5e-4",
                    help="inertial numbers of the step-by-step law (the explicit DEM codes' integration)")
    ap.add_argument("--diagnose", action="store_true", help="also the split at the end of the loading (step law)")
    ap.add_argument("--cache", help="keep Newton's path in this file (pickle) and read it from there next time")
    args = ap.parse_args()
    if args.cache and Path(args.cache).exists():
        with open(args.cache, "rb") as fh:
            start, rows, t_newton, status = pickle.load(fh)
    else:
        start, rows, t_newton, status = newton_path(args.strain, args.increment)
        if args.cache:
            with open(args.cache, "wb") as fh:
                pickle.dump((start, rows, t_newton, status), fh)
    newton = [r for r, _ in rows]
    strains = [s for _, s in rows]
    print(f"Newton: {len(newton)} increments to {strains[-1]:.4%} ({status}), {t_newton:.1f} s CPU; "
          f"histogram sampling noise (L1 of two draws of its contacts): {histogram_noise(newton):.3f}")
    if args.diagnose:
        log = diagnose(start, 3e-3, 5e-4, 1.5e-4)
        print("step-by-step law, increments of 5e-4, I = 1.5e-4: on the cone (>= 0.999, >= 0.99)")
        for what, a, b in log:
            print(f"  {what:8s} {a:6.3f} {b:6.3f}")
    early = np.array(strains) <= EARLY
    print(f"Differences at every recorded state (mean / max over the {len(strains)} states); 'to {EARLY:.1%}': "
          f"mean over the {int(early.sum())} states before the first rearrangements (the paths are one there)")
    print("| contact law | I | CPU s | steps | sliding: mean / max |diff| | lost: mean / max | "
          "histogram L1: mean / max | on cone: mean / max | stress ratio: mean / max rel. | "
          f"to {EARLY:.1%}: sliding / L1 / stress ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    runs = [("increment", float(x)) for x in args.inertial.split(",")]
    runs += [("step", float(x)) for x in args.step_inertial.split(",")]
    for law, inertial in runs:
        if True:
            eng = RelaxationSolver(LAW, inertial_number=inertial, contact_law=law)
            relaxed, t = replay(start, strains, eng, args.increment)
            d = compare(newton, relaxed)
            steps = sum(r["steps"] for r in relaxed)

            def cell(k, pct=True):
                f = 100 if pct else 1
                return f"{f * d[k].mean():.2f} / {f * d[k].max():.2f}"

            print(f"| {law} | {inertial:g} | {t:.1f} | {steps} | {cell('sliding')} pt | {cell('lost')} pt | "
                  f"{cell('hist', False)} | {cell('at_cone')} pt | {cell('ratio')} % | "
                  f"{100 * d['sliding'][early].mean():.2f} pt / {d['hist'][early].mean():.3f} / "
                  f"{100 * d['ratio'][early].mean():.3f} % |")
    print("\nNewton / relaxation (increment law, first I) at some strains: sliding, on cone, stress ratio")
    eng = RelaxationSolver(LAW, inertial_number=float(args.inertial.split(",")[0]))
    relaxed, _ = replay(start, strains, eng, args.increment)
    for target in (5e-4, 1e-3, 2e-3, 5e-3, 1e-2):
        k = int(np.argmin(np.abs(np.array(strains) - target)))
        n, r = newton[k], relaxed[k]
        print(f"  {strains[k]:.4%}: sliding {n['sliding']:.3f} / {r['sliding']:.3f}, on cone {n['at_cone']:.3f} / "
              f"{r['at_cone']:.3f}, ratio {n['ratio']:.4f} / {r['ratio']:.4f}")


if __name__ == "__main__":
    main()
