"""The subcommands (``pack``, ``info``, ``moduli``, ``demo``, ``run``, ``analyze``,
``reproduce``, ``sweep``): each checks its arguments, calls the library (the functions of
:mod:`granmech.api` where there is one) and prints what it made.
"""

from __future__ import annotations

import os
import argparse
import json
import math
import sys
import time

from ..errors import GranmechError
from .options import (_check_input_file, _check_npz_output, _check_output_file, _end_progress, _law_from_args, _note,
                      _os_reason, _progress, _shown)


# ------------------------------------------------------------------ pack
PACK_SPEC = ("dim", "n", "diameter", "size_ratio", "small_fraction", "polydispersity", "pressure")


def _cmd_pack(args) -> int:
    from ..api import generate_packing
    from ..generation.presets import get_preset
    from ..io import write_packing
    from ..study.report_info import packing_info

    _check_npz_output(args.output)
    _check_output_file(args.output)
    existed = os.path.exists(args.output)
    if not args.preset and (args.dim is None or args.n is None or args.diameter is None or args.pressure is None):
        raise GranmechError("give --preset A|B|C, or all of --dim, --n, --diameter and --pressure")
    law, law_meta = _law_from_args(args, preset=get_preset(args.preset) if args.preset else None)
    t0 = time.perf_counter()
    result = generate_packing(args.preset, **{k: getattr(args, k) for k in PACK_SPEC}, seed=args.seed, law=law,
                              protocol=args.protocol, check_cost=not args.force, threads=getattr(args, "threads", None),
                              progress=_progress(args.quiet), option=lambda key: "--" + key.replace("_", "-"))
    _end_progress(args.quiet)
    meta = {"preset": result.info["spec"]["preset"], "seed": args.seed, "pressure": result.info["spec"]["pressure"],
            "law": law_meta, "generation_s": time.perf_counter() - t0}
    write_packing(args.output, result.packing, result.contacts, result.state, meta)
    if os.path.splitext(args.output)[1].lower() == ".data":  # (on stderr: --json keeps stdout JSON)
        from ..io.lammps_box import is_restricted

        turned = "" if is_restricted(result.packing.cell) else (
            ", the packing rotated rigidly into LAMMPS's restricted triclinic form (the rotation is in its header)")
        print(f"granmech: note: {_shown(args.output)} is a LAMMPS data file: positions, diameters and the cell"
              f"{turned}; contact forces are kept only in .npz", file=sys.stderr)
    info = packing_info(result.packing, result.contacts, result.state)
    info.update({"max_unbalanced_force_ratio": result.max_unbalanced_force / result.mean_contact_force,
                 "stress": result.stress.tolist(), "generation_s": meta["generation_s"]})
    if args.json:
        print(json.dumps(info))
    else:
        print(f"{'overwrote' if existed else 'wrote'} {_shown(args.output)}")
        _print_info(info)
        print(f"  unbalanced force   {info['max_unbalanced_force_ratio']:.2e} x mean contact force")
        print(f"  generation time    {info['generation_s']:.2f} s")
    return 0


def _print_info(info: dict) -> None:
    unit = "m^2" if info["dim"] == 2 else "m^3"
    print(f"  particles          {info['n_particles']} ({info['dim']}D, {'periodic' if info['periodic'] else 'box'})")
    print(f"  contact pairs      {info['n_contact_pairs']}")
    print(f"  contact ends       {info['n_contacts']}  (Table 1's count: the sum over particles of "
          "their contacts, 2 x pairs)")
    print(f"  coordination       {info['coordination_number']:.3f}  (non-rattlers: "
          f"{info['mechanical_coordination_number']:.3f})")
    print(f"  area/volume        {info['area_or_volume']:.4g} {unit}")
    print(f"  void ratio         {info['void_ratio']:.4f}")
    print(f"  rattlers           {info['rattlers']}")
    if info.get("mean_stress") is not None:
        print(f"  mean stress        {info['mean_stress']:.6g} Pa")


# ------------------------------------------------------------------ info
def _load(path: str, tolerance: float, frame: int | None = None):
    from ..contacts import DEFAULT_CONTACT_TOLERANCE, detect_contacts
    from ..errors import CellTooSmallError
    from ..io import read_packing

    pf = read_packing(path, frame)
    try:
        contacts = detect_contacts(pf.packing, tolerance)
    except CellTooSmallError as exc:
        diameter = 2.0 * float(pf.packing.radii.max())
        if tolerance != DEFAULT_CONTACT_TOLERANCE and exc.face_height > 2.0 * diameter * (
                1.0 + DEFAULT_CONTACT_TOLERANCE):  # the default tolerance would do
            raise GranmechError(
                f"{_shown(path)}: with --contact-tolerance {tolerance:g} the contact cutoff {exc.cutoff:.4g} m is "
                f"not less than half the periodic cell's face height {exc.face_height:.4g} m (a particle would "
                f"touch its own periodic image); lower --contact-tolerance (default "
                f"{DEFAULT_CONTACT_TOLERANCE:g})") from None
        raise GranmechError(
            f"{_shown(path)}: the periodic cell is too small for its particles: its face height "
            f"{exc.face_height:.4g} m is not more than twice the largest diameter {diameter:.4g} m, so a particle "
            "would touch its own periodic image; check the file's cell size and radii") from None
    return pf, contacts


def _stored_state(pf, contacts):
    """The stored contact state, if the file has one for exactly these contacts."""
    import numpy as np

    if pf.state is None or pf.contact_keys is None:
        return None
    keys = contacts.keys()
    if keys.shape != pf.contact_keys.shape or not np.array_equal(keys, pf.contact_keys):
        return None
    return pf.state


def _cmd_info(args) -> int:
    from ..study.report_info import packing_info

    pf, contacts = _load(args.packing, args.contact_tolerance, args.frame)
    info = packing_info(pf.packing, contacts, _stored_state(pf, contacts))
    if args.json:
        print(json.dumps(info))
    else:
        print(_shown(args.packing))
        _print_info(info)
    return 0


# ------------------------------------------------------------------ moduli
def _check_moduli_options(args, dim: int) -> None:
    """Refuse options that would do nothing (rather than ignore them)."""
    if args.method == "uniform-strain":
        idle = [f for f, on in (("--rolling", args.rolling > 0), ("--torsional", args.torsional > 0),
                                ("--geometric", args.geometric)) if on]
        if idle:
            verb = "acts" if len(idle) == 1 else "act"
            raise GranmechError(f"{', '.join(idle)} {verb} in the simulation method only (under uniform strain "
                                "every particle rotates alike and the contact forces do not turn); add "
                                "--method simulation or --method both")
    from ..laws import check_torsion

    check_torsion(args.torsional, dim, "--torsional")  # (the rule of granmech run's rotational.torsional)


def _cmd_moduli(args) -> int:
    from ..hypotheses.registry import tangent_state
    from ..laws import RotationalSprings
    from ..hypotheses.registry import SPRING_METHODS, estimate_moduli, method_names
    from ..study.report_info import packing_info

    names = method_names(args.method)  # (an unknown name: one line, before reading the file)
    several = args.method != "both" and len(names) > 1
    if several and "simulation" not in names:  # the reference of the relative differences
        names = names + ("simulation",)
    pf, contacts = _load(args.packing, args.contact_tolerance, getattr(args, "frame", None))
    _check_moduli_options(args, pf.packing.dim)
    if contacts.n_contacts == 0:
        raise GranmechError(f"{_shown(args.packing)}: the packing has no contacts (try a larger "
                            "--contact-tolerance?)")
    springs = RotationalSprings(args.torsional, args.rolling)
    if springs.active and not SPRING_METHODS & set(names):
        flags = ", ".join(f for f, on in (("--rolling", args.rolling > 0), ("--torsional", args.torsional > 0)) if on)
        raise GranmechError(f"{flags}: the rotational springs act in the {', '.join(sorted(SPRING_METHODS))} "
                            f"methods only, not in {', '.join(names)}; add one of them to --method")
    estimates = [m for m in names if m in ("static", "particle", "pair")]
    if args.geometric and estimates:
        raise GranmechError(f"--geometric acts in the simulation method only: the {', '.join(estimates)} "
                            "estimate(s) need a symmetric tangent; drop --geometric or use --method simulation")
    law, law_meta = _law_from_args(args, pf.metadata)
    _, contacts, state = tangent_state(pf, contacts, None, law)

    info = packing_info(pf.packing, contacts, state)

    def record(res):
        return {"method": res.method, "law": law_meta, "stiffness_tensor": res.tensor.tolist(),
                "voigt_stiffness": res.voigt.tolist(), "moduli": res.moduli,
                "coordination_number": info["coordination_number"], "void_ratio": info["void_ratio"],
                "n_particles": info["n_particles"], "n_contacts": info["n_contacts"],
                "n_contact_pairs": info["n_contact_pairs"], "mean_stress": info["mean_stress"]}

    if springs.active:
        law_meta = {**law_meta, "rotational": {"torsional": args.torsional, "rolling": args.rolling}}
    if args.geometric:
        law_meta = {**law_meta, "geometric_stiffness": True}
    results = []
    for name in names:
        results.append(estimate_moduli(pf.packing, contacts, state, law, name, rotational=springs,
                                       geometric=args.geometric and name == "simulation"))
    for res in results:
        bad = sorted(k for k, v in res.moduli.items() if not math.isfinite(v))
        if bad:
            raise GranmechError(f"{_shown(args.packing)}: the {res.method} moduli {', '.join(bad)} are not finite "
                                "(the stiffness matrix is singular: the packing is a mechanism)")
    by_name = {res.method: res for res in results}
    sim = by_name.get("simulation") if (several or args.method == "both") else None
    if args.method == "both":
        us = results[0]
        diff = {k: (us.moduli[k] - sim.moduli[k]) / sim.moduli[k] for k in us.moduli}
        out = {"method": "both", "uniform_strain": record(us), "simulation": record(sim),
               "relative_difference": diff}
    elif several:
        methods = {}
        for res in results:
            diff = {k: (res.moduli[k] - sim.moduli[k]) / sim.moduli[k] for k in res.moduli}
            methods[res.method] = {**record(res), "relative_difference": diff}
        out = {"method": ",".join(names), "reference": "simulation", "law": law_meta, "methods": methods}
    else:
        out = record(results[0])
    if args.json:
        print(json.dumps(out))
        return 0
    _print_moduli(args, law, info, results, out, several)
    return 0


def _print_moduli(args, law, info: dict, results: list, out: dict, several: bool) -> None:
    """The moduli of ``granmech moduli`` as a table, with the differences to the simulation."""
    print(f"{_shown(args.packing)}: {law.name} law, {info['n_particles']} particles, "
          f"{info['n_contact_pairs']} contact pairs")
    header = "  modulus " + "".join(f"{r.method:>18s}" for r in results)
    compared = [r for r in results if r.method != "simulation"] if several else []
    if args.method == "both":
        header += "   (US - sim)/sim"
    elif several:
        header += "".join(f"{'(' + r.method + ' - sim)/sim':>28s}" for r in compared)
    print(header)
    for k in results[0].moduli:
        unit = "   " if k.startswith("nu") else " Pa"
        line = f"  {k:7s} " + "".join(f"{r.moduli[k]:15.6g}{unit}" for r in results)
        if args.method == "both":
            line += f"   {100 * out['relative_difference'][k]:+8.2f} %"
        elif several:
            line += "".join(f"{100 * out['methods'][r.method]['relative_difference'][k]:+26.2f} %"
                            for r in compared)
        print(line)


# ------------------------------------------------------------------ demo
def _cmd_demo(args) -> int:
    """Built-in example: packing C (Table 1) and its initial moduli by both methods (Table 3)."""
    import tempfile

    if args.output is not None:
        out = args.output
        if os.path.splitext(out)[1].lower() == ".data":
            raise GranmechError(f"-o {_shown(out)}: the demo writes .npz, whose contact state and law its moduli "
                                "step reads; for a LAMMPS data file of packing C run granmech pack --preset C "
                                f"-o {_shown(out)}")
        _check_npz_output(out, accepted=(".npz",))
        _check_output_file(out)
    else:
        out = os.path.join(tempfile.mkdtemp(prefix="granmech-demo-"), "demo-C.npz")
    print("granmech demo: packing C (Table 1) at 69 kPa with Hertz-Mindlin contacts")
    ns = argparse.Namespace(preset="C", seed=args.seed, output=out, json=False, quiet=args.quiet, n=None,
                            dim=None, diameter=None, pressure=None, size_ratio=None, small_fraction=None,
                            polydispersity=0.0, law=None, kn=None, ks=None, shear_modulus=None,
                            poisson_ratio=None, friction_angle=None, protocol=None, force=False)
    _cmd_pack(ns)
    ns_m = argparse.Namespace(packing=out, contact_tolerance=1e-9, json=False, method="both",
                              law=None, kn=None, ks=None, shear_modulus=None, poisson_ratio=None,
                              friction_angle=None, rolling=0.0, torsional=0.0, geometric=False)
    _cmd_moduli(ns_m)
    print("Table 3 of the paper (packing C):      uniform strain   simulation")
    for name, us, sim in (("E_xx", 5.49e8, 5.14e8), ("E_yy", 5.39e8, 5.63e8), ("E_zz", 5.21e8, 5.44e8),
                          ("G_xy", 2.68e8, 2.59e8)):
        print(f"  {name}                              {us:10.3g} Pa   {sim:10.3g} Pa")
    print(f"the packing is in {_shown(out)}")
    return 0


# ------------------------------------------------------------------ run
def _check_config_file(path: str) -> None:
    """A run configuration must be a readable UTF-8 text file (the TOML parser's own
    checks come after, in :func:`granmech.runs.runner.load_config`)."""
    _check_input_file(path, "a TOML run configuration (e.g. run.toml)")
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 20)
    except OSError as exc:
        raise GranmechError(f"cannot read {_shown(path)}: {_os_reason(exc)}") from None
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:  # not just a character cut at the end of the 1 MiB read
            raise GranmechError(f"{_shown(path)} is not a text file (byte {exc.start} is not UTF-8); "
                                "give a TOML run configuration") from None
    if b"\x00" in head:
        raise GranmechError(f"{_shown(path)} is not a text file (it holds NUL bytes); give a TOML run "
                            "configuration")


def _cmd_run(args) -> int:
    from ..api import run

    if args.resume and args.overwrite:
        raise GranmechError("--resume and --overwrite exclude each other: --resume continues the run in the "
                            "output folder, --overwrite replaces it; give one")
    _check_config_file(args.config)
    done = run(args.config, resume=args.resume, overwrite=args.overwrite, threads=getattr(args, "threads", None),
               engine=args.engine, tangential=args.tangential, progress=_progress(args.quiet),
               option=lambda key: f"--{key}")
    _end_progress(args.quiet)
    for method, status in done.statuses.items():
        print(f"{method}: {status}")
    print(f"results in {_shown(done.folder)}")
    return 0


# ------------------------------------------------------------------ analyze
def _cmd_analyze(args) -> int:
    from ..study.run_analysis import analyze_run, unfinished

    if not os.path.exists(args.run_dir):
        raise GranmechError(f"no such run folder: {_shown(args.run_dir)}")
    if not os.path.isdir(args.run_dir):
        raise GranmechError(f"{_shown(args.run_dir)} is a file, not a run folder (give the output folder "
                            "of 'granmech run')")
    result = analyze_run(args.run_dir)
    notes = unfinished(args.run_dir)
    moduli_path = os.path.join(args.run_dir, "initial_moduli.json")
    if args.json:
        print(json.dumps({**result, "unfinished": notes} if notes else result))
        return 0
    for method, stages in result.items():
        if method in notes:
            print(f"{method}: {notes[method]}")
        print(f"{method}: stress_strain.csv and stages.json written")
        for stage, info in stages.items():
            zeta = info.get("zeta", {})
            line = f"  stage {stage}: increment {info['increment']:5d}, stress ratio {info['stress_ratio']:.3f}"
            if zeta.get("n"):
                line += f", zeta std {zeta['std']:.3g} %"
            rho = info["rho"]
            if rho.get("n"):
                line += f", rho mean {rho['mean']:+.3f} std {rho['std']:.3f}"
            print(line)
    if os.path.exists(moduli_path):
        with open(moduli_path, encoding="utf-8") as fh:
            diff = json.load(fh)["relative_difference"]
        print("initial moduli (initial_moduli.json), (US - sim)/sim: "
              + ", ".join(f"{k} {100 * v:+.1f}%" for k, v in diff.items() if not k.startswith("nu")))
    return 0


# ------------------------------------------------------------------ analyze-dem
def _cmd_analyze_dem(args) -> int:
    from ..runtime.folders import make_output_folder
    from ..study.dem_analysis import analyze_dem

    for path, what in ((args.dump, "a LAMMPS dump custom file of the run"),
                       (args.contacts, "a LAMMPS dump local file of the run's contacts")):
        if "*" not in path:  # (a one-file-per-frame series, run.*.dump, is checked as it is read)
            _check_input_file(path, what)
    law, _ = _law_from_args(args)
    make_output_folder(args.out, "--out")
    if args.pressure is not None:
        _check_input_file(args.pressure, "a text file of the code's pressure tensor (step pxx pyy pzz pxy pxz pyz)")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    result = analyze_dem(args.dump, args.contacts, args.out, law, progress=_progress(args.quiet),
                         liggghts=args.liggghts, pressure=args.pressure, methods=methods,
                         moduli=args.moduli, workers=args.workers, scheduler=args.scheduler, note=_note,
                         timestep_size=args.timestep_size)
    _end_progress(args.quiet)
    if result.get("note"):
        _note(result["note"])
    last_dem = result["dem"][-1]
    print(f"{result['frames']} frames; at the last (axial strain {last_dem['axial_strain']:.4%}): stress ratio "
          f"{last_dem['stress_ratio']:.4g} (DEM); sliding {last_dem['sliding_fraction']:.1%}, lost "
          f"{last_dem['lost_fraction']:.1%} of the first frame's contacts")
    for method, rows in result["paths"].items():
        print(f"  {method}: stress ratio {rows[-1]['stress_ratio']:.4g} at frame {len(rows) - 1}; "
              f"{result['status'][method]}")
    for path in result["files"]:
        print(f"wrote {_shown(path)}")
    return 0


# ------------------------------------------------------------------ reproduce
def _cmd_reproduce(args) -> int:
    from ..api import reproduce

    result = reproduce(args.out, quick=args.quick, particles=args.particles, seed=args.seed, seeds=args.seeds,
                       sizes=args.sizes, paper_z=args.paper_z, workers=args.workers, scheduler=args.scheduler,
                       engine=args.engine, resume=args.resume, overwrite=args.overwrite,
                       progress=_progress(args.quiet), note=_note, option=lambda key: "--" + key.replace("_", "-"))
    _end_progress(args.quiet)
    if args.sizes is not None:
        for c in result["claims"]:
            by = ({label: c["by_size"].get(label, {}).get("verdict", "-") for label in result["sizes"]}
                  if args.seeds is not None else {label: c["verdicts"].get(label, "-") for label in result["sizes"]})
            verdicts = ", ".join(f"{label} {v}" for label, v in by.items())
            print(f"{'≠' if c['changed'] else ' '} {c['key']} ({c['packing']}): {verdicts}")
    elif args.seeds is not None:
        for c in result["claims"]:
            freq = ", ".join(f"{n} {v}" for v, n in c["frequencies"].items())
            print(f"- {c['verdict']:>13s}: {c['key']} ({c['packing']}) -- {freq}; {c['reason']}")
    else:
        for claim in result["claims"]:
            print(f"- {claim['verdict']:>13s}: {claim['claim']} -- measured: {claim['measured']}")
    print(f"report: {_shown(result['report'])} ({result['seconds']:.0f} s)")
    return 0


# ------------------------------------------------------------------ sweep
def _cmd_sweep(args) -> int:
    """Run a sweep file's cases on dask.distributed; tables, figures and error bars."""
    from ..api import sweep
    from ..errors import RunError

    _check_input_file(args.sweep, "a TOML sweep file (e.g. examples/sweep_pressure.toml)")
    outcome = sweep(args.sweep, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                    progress=_progress(args.quiet), note=_note)
    _end_progress(args.quiet)
    print(f"{outcome.total} cases: {outcome.computed} computed, {outcome.skipped} finished before, "
          f"{outcome.failed} failed ({outcome.seconds:.1f} s)")
    for path in outcome.files:
        print(f"wrote {_shown(path)}")
    if outcome.failed:
        raise RunError(f"{outcome.failed} of {outcome.total} cases failed (first: {outcome.first_error}); each "
                       "error is in results.csv, and the summary leaves them out")
    return 0
