"""Coordination number against the packing protocol (issue 23, item 6).

The paper's Table 1 gives packings A (276 one-size disks, Z 5.12, e 0.117), B (278
two-size disks, Z 5.17, e 0.108) and C (spheres, Z 5.16, e 0.5).  The presets
(``granmech.generation.presets``) come out at the isostatic point of frictionless disks (Z ~ 4 over
the non-rattlers, e 0.18-0.20).  This script *measures* (it changes nothing in the
library) which public parameter of the generation moves Z, and whether a packing that
reaches Z >= 5.3 is still random or has ordered:

* ``A-poly``     A, frictionless protocol, polydispersity 0, 0.005, 0.01, 0.02 ... 0.10
                 (``make_radii``);
* ``A-press``    A (polydispersity 0.1, the preset), confining pressure x 1, 10, 100, 1000;
* ``A-fric``     A one-size, ``protocol="frictional"`` with friction angles 2, 5, 15 deg
                 (full run only: ~20 s a packing);
* ``B-ratio``    B, size ratio 1.4 (preset), 1.2, 1.1 and small fractions 0.5, 0.25, 0.1;
* ``B-press``    B preset, pressure x 1, 10, 100, 1000;
* ``C-fric``     C (95 spheres), frictionless protocol, and ``protocol="frictional"``
                 with the Hertz-Mindlin friction angle 2, 5, 8, 10, 15, 30 deg;
* ``bond-gap``   on every generated packing: pairs whose surface gap is at most
                 delta x mean diameter counted as bonded (cemented) contacts, delta = 0,
                 0.005, 0.01, 0.02, 0.05 (the issue's) and 0.1 ... 0.3 -- the Z a bonded
                 law would see on that geometry -- and the delta (interpolated) at which
                 Z_all reaches Table 1's 5.12 / 5.17 / 5.16 and 5.3.

Each packing is generated exactly as ``reproduce._generate`` does for the preset
(``generate_packing(n, dim, radii, law, pressure, seed, initial_fraction, protocol)``,
the Hertz-Mindlin law of the preset as the geometry law; then wrapped,
``detect_contacts`` and ``carry_state``), and reports:

* ``Z_nr``      -- ``packing_info``'s mechanical coordination number (non-rattlers;
                   a frictional state counts a rattler below 2 contacts, else d+1);
* ``Z_nr_d1``   -- the same with the frictionless rattler rule (d+1) in every case (0 for
                   a frictional packing below d+1, which that rule strips to nothing);
* ``Z_all``     -- 2 C / N over all particles; ``e``, rattlers, contact pairs;
* ``psi6``, ``bin5`` (2D) / ``q6`` (3D) -- ``granmech.order.packing_order`` of the
                   force-carrying contacts;
* ``xtal``      -- a local crystal fraction over the near-neighbour shell
                   (centre distance <= 1.2 (R_i + R_j)), after ten Wolde et al. (1996):
                   2D, particles with exactly 6 neighbours, >= 5 of whose normalised
                   psi6_j agree with their own by Re(psi6_j conj(psi6_k)) >= 0.95 (a
                   one-size quench: 0.79-0.96; the preset's 10 % spread: 0.01-0.13);
                   3D, particles with >= 7 neighbours whose normalised q6 vectors
                   correlate by >= 0.7;
* ``ordered``   -- 2D |psi6| >= 0.5 or bin5 > 0.25 (the thresholds of
                   tests/test_generation.py), 3D Q6 >= 0.25, or xtal >= 0.3;
* ``gen_s``     -- generation seconds.

    python benchmarks/bench_paper_z.py                        # everything, seeds 0-3 (~5 min on 2 cores)
    python benchmarks/bench_paper_z.py --quick                # seeds 0-1, no A-fric (~1 min)
    python benchmarks/bench_paper_z.py --only A-poly,C-fric --seeds 0,1,2
    python benchmarks/bench_paper_z.py --out /tmp/z.csv       # the CSV (one row per packing / delta)
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field

import numpy as np
from scipy.special import sph_harm_y

from granmech.contacts import detect_contacts
from granmech.generation.compaction import carry_state, generate_packing, make_radii
from granmech.generation.confinement import find_rattlers
from granmech.laws import make_law
from granmech.order import local_psi6, packing_order
from granmech.packing import Packing
from granmech.generation.presets import get_preset
from granmech.study.report_info import packing_info

DELTAS = (0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
#: the coordination numbers at which the delta of each packing is interpolated: Table 1's
#: A, B, C and the issue's upper end
Z_TARGETS = (5.12, 5.17, 5.16, 5.3)


@dataclass
class Candidate:
    group: str
    label: str
    preset: str
    protocol: str = "frictionless"
    polydispersity: float | None = None  # None: the preset's
    size_ratio: float | None = None  # small/large; None: the preset's
    small_fraction: float | None = None
    pressure_factor: float = 1.0
    friction_angle: float | None = None  # deg; None: the preset's (15)
    initial_fraction: float | None = field(default=None)
    use_preset_initial: bool = True


def candidates(quick: bool) -> list[Candidate]:
    out = []
    for p in (0.0, 0.005, 0.01, 0.02, 0.04, 0.06, 0.08, 0.10):
        out.append(Candidate("A-poly", f"poly={p:.3f}", "A", polydispersity=p))
    for f in (1.0, 10.0, 100.0, 1000.0):
        out.append(Candidate("A-press", f"poly=0.10 P x{f:g}", "A", polydispersity=0.1, pressure_factor=f))
    if not quick:
        for phi in (2.0, 5.0, 15.0):
            out.append(Candidate("A-fric", f"poly=0 frictional {phi:g} deg", "A", protocol="frictional",
                                 polydispersity=0.0, friction_angle=phi))
    for ratio in (1.4, 1.2, 1.1):
        out.append(Candidate("B-ratio", f"ratio={ratio} frac=0.5", "B", size_ratio=1.0 / ratio, small_fraction=0.5))
    for frac in (0.25, 0.1):
        out.append(Candidate("B-ratio", f"ratio=1.4 frac={frac}", "B", size_ratio=1.0 / 1.4, small_fraction=frac))
    for f in (1.0, 10.0, 100.0, 1000.0):
        out.append(Candidate("B-press", f"ratio=1.4 P x{f:g}", "B", pressure_factor=f))
    out.append(Candidate("C-fric", "frictionless", "C"))
    for phi in (2.0, 5.0, 8.0, 10.0, 15.0, 30.0):
        out.append(Candidate("C-fric", f"frictional {phi:g} deg", "C", protocol="frictional", friction_angle=phi))
    return out


# ----------------------------------------------------------------- the packing
def generate(c: Candidate, seed: int):
    """(packing, contacts, state, ConfinementResult, law, generation seconds)."""
    pre = get_preset(c.preset)
    poly = pre.polydispersity if c.polydispersity is None else c.polydispersity
    ratio = pre.size_ratio if c.size_ratio is None else c.size_ratio
    frac = pre.small_fraction if c.small_fraction is None else c.small_fraction
    radii = make_radii(pre.n_particles, pre.dim, pre.diameter, ratio, frac, poly,
                       rng=np.random.default_rng(seed) if poly else None)
    params = pre.law_parameters("hertz-mindlin")
    if c.friction_angle is not None:
        params["friction_angle"] = c.friction_angle
    law = make_law("hertz-mindlin", **params)
    init = pre.initial_fraction if c.use_preset_initial else c.initial_fraction
    t0 = time.perf_counter()
    res = generate_packing(pre.n_particles, pre.dim, radii, law, pre.pressure * c.pressure_factor, seed=seed,
                           initial_fraction=init, protocol=c.protocol)
    gen_s = time.perf_counter() - t0
    pk = res.packing
    pk = Packing.create(pk.positions, pk.radii, pk.cell, pk.periodic, pk.origin, wrap=True)
    contacts = detect_contacts(pk)
    state = carry_state(law, contacts, pk.radii, res)
    return pk, contacts, state, res, law, gen_s


# ----------------------------------------------------------------- order
def crystal_fraction(pk: Packing) -> float:
    """Local crystal fraction over the near-neighbour shell (module docstring)."""
    shell = detect_contacts(pk, tolerance=0.2)
    n, d = pk.n_particles, pk.dim
    if shell.n_contacts == 0:
        return math.nan
    counts = shell.contact_counts()
    if d == 2:
        psi = local_psi6(shell)
        ph = np.divide(psi, np.abs(psi), out=np.zeros_like(psi), where=np.abs(psi) > 0)
        corr = np.real(ph[shell.i] * np.conj(ph[shell.j]))
        good = corr >= 0.95
        links = np.bincount(shell.i[good], minlength=n) + np.bincount(shell.j[good], minlength=n)
        return float(np.mean((counts == 6) & (links >= 5)))
    nv = shell.normal
    polar = np.arccos(np.clip(nv[:, 2], -1.0, 1.0))
    azim = np.arctan2(nv[:, 1], nv[:, 0])
    m = np.arange(-6, 7)[:, None]
    y = sph_harm_y(6, m, polar[None, :], azim[None, :]).T  # (C, 13); Y_6m(-n) = Y_6m(n)
    q = np.zeros((n, 13), dtype=complex)
    np.add.at(q, shell.i, y)
    np.add.at(q, shell.j, y)
    norm = np.linalg.norm(q, axis=1)
    qh = np.divide(q, norm[:, None], out=np.zeros_like(q), where=norm[:, None] > 0)
    corr = np.real(np.sum(qh[shell.i] * np.conj(qh[shell.j]), axis=1))
    solid_bonds = corr >= 0.7
    links = np.bincount(shell.i[solid_bonds], minlength=n) + np.bincount(shell.j[solid_bonds], minlength=n)
    return float(np.mean(links >= 7))


def is_ordered(dim: int, o: dict, xtal: float) -> bool:
    if dim == 2:
        flag = o.get("psi6", 0.0) >= 0.5 or o.get("max_normal_bin_fraction", 0.0) > 0.25
    else:
        flag = o.get("q6", 0.0) >= 0.25
    return bool(flag or (np.isfinite(xtal) and xtal >= 0.3))


def order_columns(pk: Packing, contacts) -> dict:
    o = packing_order(pk, contacts)
    return {"psi6": o.get("psi6", math.nan), "bin5": o.get("max_normal_bin_fraction", math.nan),
            "q6": o.get("q6", math.nan), "_o": o}


# ----------------------------------------------------------------- bond gap
def bond_gap_rows(pk: Packing, deltas=DELTAS) -> list[dict]:
    """Z of the pairs whose surface gap <= delta x mean diameter (overlaps included)."""
    d_mean = 2.0 * float(pk.radii.mean())
    r_min = float(pk.radii.min())
    wide = detect_contacts(pk, tolerance=max(deltas) * d_mean / (2.0 * r_min) * 1.001 + 1e-9)
    gap = -wide.overlap
    rows = []
    for delta in deltas:
        bonded = wide.subset(gap <= max(delta * d_mean, 1e-9 * d_mean))
        n = pk.n_particles
        every = np.ones(bonded.n_contacts, dtype=bool)
        # a bond carries shear: 2 bonds hold a particle (the frictional rule); d+1 beside
        ratt = find_rattlers(bonded, every, pk.dim, minimum=2)
        back = ~(ratt[bonded.i] | ratt[bonded.j])
        n_back = int((~ratt).sum())
        ratt1 = find_rattlers(bonded, every, pk.dim)
        back1 = ~(ratt1[bonded.i] | ratt1[bonded.j])
        n_back1 = int((~ratt1).sum())
        oc = order_columns(pk, bonded)
        rows.append({"delta": delta, "contacts": bonded.n_contacts,
                     "Z_all": 2.0 * bonded.n_contacts / n,
                     "Z_nr_d1": 2.0 * int(back1.sum()) / n_back1 if n_back1 else 0.0,
                     "Z_nr": 2.0 * int(back.sum()) / n_back if n_back else 0.0,
                     "rattlers": int(ratt.sum()), "psi6": oc["psi6"], "bin5": oc["bin5"], "q6": oc["q6"]})
    return rows


# ----------------------------------------------------------------- the run
COLUMNS = ["kind", "group", "label", "preset", "seed", "delta", "Z_nr", "Z_nr_d1", "Z_all", "e", "rattlers",
           "contacts", "psi6", "bin5", "q6", "xtal", "ordered", "gen_s", "error"]


_CACHE: dict = {}


def _key(c: Candidate, seed: int) -> tuple:
    pre = get_preset(c.preset)
    return (c.preset, c.protocol, pre.polydispersity if c.polydispersity is None else c.polydispersity,
            pre.size_ratio if c.size_ratio is None else c.size_ratio,
            pre.small_fraction if c.small_fraction is None else c.small_fraction, c.pressure_factor,
            pre.friction_angle if c.friction_angle is None else c.friction_angle,
            pre.initial_fraction if c.use_preset_initial else c.initial_fraction, seed)


def measure(c: Candidate, seed: int) -> list[dict]:
    """The rows of one packing; a candidate of the same parameters as an earlier one
    (A-press x1 = A-poly 0.10, B-press x1 = B-ratio 1.4/0.5) reuses its rows."""
    key = _key(c, seed)
    if key not in _CACHE:
        _CACHE[key] = _measure(c, seed)
    return [{**r, "group": c.group, "label": c.label} for r in _CACHE[key]]


def _measure(c: Candidate, seed: int) -> list[dict]:
    base = {"group": c.group, "label": c.label, "preset": c.preset, "seed": seed}
    try:
        pk, contacts, state, res, law, gen_s = generate(c, seed)
    except Exception as exc:  # a refused pressure, a failed equilibrium: reported, not fatal
        return [{**base, "kind": "generated", "error": f"{type(exc).__name__}: {exc}"[:200]}]
    info = packing_info(pk, contacts, state)
    carrying = (state.normal_force > 0) & ~state.lost
    ratt_d1 = find_rattlers(contacts, carrying, pk.dim)
    back = ~(ratt_d1[contacts.i] | ratt_d1[contacts.j]) & carrying
    n_back = int((~ratt_d1).sum())
    oc = order_columns(pk, contacts.subset(~state.lost))
    xtal = crystal_fraction(pk)
    row = {**base, "kind": "generated", "delta": "", "Z_nr": info["mechanical_coordination_number"],
           "Z_nr_d1": 2.0 * int(back.sum()) / n_back if n_back else 0.0,
           "Z_all": info["coordination_number"], "e": info["void_ratio"], "rattlers": info["rattlers"],
           "contacts": info["n_contact_pairs"], "psi6": oc["psi6"], "bin5": oc["bin5"], "q6": oc["q6"],
           "xtal": xtal, "ordered": int(is_ordered(pk.dim, oc["_o"], xtal)), "gen_s": gen_s, "error": ""}
    rows = [row]
    for g in bond_gap_rows(pk):
        rows.append({**base, "kind": "bond-gap", "e": info["void_ratio"], "xtal": xtal,
                     "ordered": row["ordered"], "gen_s": "", "error": "", **g})
    return rows


def _fmt(v, nd=3):
    if v == "" or v is None:
        return ""
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.{nd}f}"
    return str(v)


def _ms(vals, nd=2):
    vals = np.array([v for v in vals if isinstance(v, (int, float)) and math.isfinite(v)], dtype=float)
    if len(vals) == 0:
        return "-"
    if len(vals) == 1:
        return f"{vals[0]:.{nd}f}"
    return f"{vals.mean():.{nd}f}±{vals.std(ddof=1):.{nd}f}"


def summary(rows: list[dict]) -> str:
    gen = [r for r in rows if r["kind"] == "generated"]
    keys = list(dict.fromkeys((r["group"], r["label"]) for r in gen))
    lines = ["| group | parameter | ok/seeds | Z_nr | Z_nr (d+1) | Z_all | e | rattlers | psi6 / q6 | bin5 | "
             "xtal | ordered | Z_nr range | gen s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g, lab in keys:
        rs = [r for r in gen if r["group"] == g and r["label"] == lab]
        ok = [r for r in rs if not r["error"]]
        if not ok:
            lines.append(f"| {g} | {lab} | 0/{len(rs)} | {rs[0]['error'][:90]} |")
            continue
        three_d = math.isfinite(ok[0]["q6"])
        zr = [r["Z_nr"] for r in ok]
        lines.append(
            f"| {g} | {lab} | {len(ok)}/{len(rs)} | {_ms(zr)} | {_ms([r['Z_nr_d1'] for r in ok])} | "
            f"{_ms([r['Z_all'] for r in ok])} | {_ms([r['e'] for r in ok], 3)} | "
            f"{_ms([r['rattlers'] for r in ok], 1)} | "
            f"{_ms([r['q6' if three_d else 'psi6'] for r in ok])} | "
            f"{'-' if three_d else _ms([r['bin5'] for r in ok])} | {_ms([r['xtal'] for r in ok])} | "
            f"{sum(r['ordered'] for r in ok)}/{len(ok)} | {min(zr):.2f}-{max(zr):.2f} | "
            f"{_ms([r['gen_s'] for r in ok], 1)} |")
    return "\n".join(lines)


def bond_summary(rows: list[dict], groups_labels) -> str:
    bg = [r for r in rows if r["kind"] == "bond-gap"]
    lines = ["| packing | delta | Z_all | Z_nr (2) | Z_nr (d+1) | rattlers (2) | psi6 / q6 | bin5 |",
             "|---|---|---|---|---|---|---|---|"]
    for g, lab in groups_labels:
        for delta in DELTAS:
            rs = [r for r in bg if r["group"] == g and r["label"] == lab and r["delta"] == delta]
            if not rs:
                continue
            three_d = math.isfinite(rs[0]["q6"])
            lines.append(f"| {g} {lab} | {delta:g} | {_ms([r['Z_all'] for r in rs])} | "
                         f"{_ms([r['Z_nr'] for r in rs])} | {_ms([r['Z_nr_d1'] for r in rs])} | {_ms([r['rattlers'] for r in rs], 1)} | "
                         f"{_ms([r['q6' if three_d else 'psi6'] for r in rs])} | "
                         f"{'-' if three_d else _ms([r['bin5'] for r in rs])} |")
    return "\n".join(lines)


def delta_at(rows: list[dict], target: float) -> float:
    """The delta at which Z_all(delta) of one packing reaches ``target`` (linear
    interpolation between the deltas; 0 if it starts there, NaN beyond the last)."""
    pts = sorted((r["delta"], r["Z_all"]) for r in rows)
    if pts[0][1] >= target:
        return 0.0
    for (d0, z0), (d1, z1) in zip(pts, pts[1:]):
        if z1 >= target:
            return d0 + (target - z0) * (d1 - d0) / (z1 - z0)
    return math.nan


def delta_summary(rows: list[dict], groups_labels) -> str:
    bg = [r for r in rows if r["kind"] == "bond-gap"]
    head = " | ".join(f"delta at Z_all {t:g}" for t in Z_TARGETS)
    lines = [f"| packing | {head} |", "|---|" + "---|" * len(Z_TARGETS)]
    for g, lab in groups_labels:
        rs = [r for r in bg if r["group"] == g and r["label"] == lab]
        seeds = sorted({r["seed"] for r in rs})
        cells = []
        for t in Z_TARGETS:
            vals = [delta_at([r for r in rs if r["seed"] == s], t) for s in seeds]
            miss = sum(not math.isfinite(v) for v in vals)
            cells.append(_ms(vals, 3) + (f" ({miss} beyond {DELTAS[-1]:g})" if miss else ""))
        lines.append(f"| {g} {lab} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="seeds 0-1 and no one-size frictional A (~1 min)")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds (default 0,1,2,3; --quick 0,1)")
    ap.add_argument("--only", default=None, help="comma-separated groups: " + ", ".join(
        dict.fromkeys(c.group for c in candidates(False))))
    ap.add_argument("--out", default="bench_paper_z.csv", help="CSV path (default ./bench_paper_z.csv)")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else ([0, 1] if args.quick else [0, 1, 2, 3])
    cands = candidates(args.quick)
    if args.only:
        want = set(args.only.split(","))
        cands = [c for c in cands if c.group in want]
    rows = []
    t0 = time.time()
    for c in cands:
        for s in seeds:
            try:
                new = measure(c, s)
            except Exception:
                traceback.print_exc()
                new = [{"group": c.group, "label": c.label, "preset": c.preset, "seed": s, "kind": "generated",
                        "error": "measure failed"}]
            r = new[0]
            print(f"[{time.time() - t0:6.0f} s] {c.group:8s} {c.label:28s} seed {s}: " + (
                r["error"] if r.get("error") else
                f"Z_nr {r['Z_nr']:.3f} (d+1 {r['Z_nr_d1']:.3f}) Z_all {r['Z_all']:.3f} e {r['e']:.3f} "
                f"ratt {r['rattlers']} psi6 {_fmt(r['psi6'])} bin5 {_fmt(r['bin5'])} q6 {_fmt(r['q6'])} "
                f"xtal {_fmt(r['xtal'])} ordered {r['ordered']} gen {r['gen_s']:.1f} s"), flush=True)
            rows.extend(new)
    for r in rows:
        for k in COLUMNS:
            r.setdefault(k, "")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r[k], 6) if isinstance(r[k], float) else r[k] for k in COLUMNS})
    print("\nGenerated packings (mean ± sd over seeds):\n")
    print(summary(rows))
    keys = list(dict.fromkeys((r["group"], r["label"]) for r in rows if r["kind"] == "bond-gap"))
    print("\nBond-gap tolerance (pairs with gap <= delta x mean diameter as bonded contacts):\n")
    print(bond_summary(rows, keys))
    print("\nThe bond-gap delta (x mean diameter) at which Z_all reaches a target (mean ± sd over seeds):\n")
    print(delta_summary(rows, keys))
    print(f"\nCSV: {args.out}; {time.time() - t0:.0f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
