"""The ``granmech`` command: a table of thin subcommands over the library.

Every subcommand validates its input and reports misuse as one line on stderr with
exit status 2 (never a traceback).
"""

from __future__ import annotations

import os

# One BLAS thread unless the user chose otherwise: the increments of a simulation are
# many small factorizations, which OpenBLAS's threads slow down by 2x on a 2-core
# machine (measured on the YADE triaxial test); set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from .errors import GranmechError  # noqa: E402

LAW_CHOICES = ("bonded", "hertz-mindlin")


def _progress(quiet: bool):
    """A progress reporter: a bar redrawn in place on a terminal, log lines otherwise."""
    if quiet:
        return None
    last = [0.0]
    tty = sys.stderr.isatty()

    def report(message: str, fraction: float | None = None) -> None:
        now = time.perf_counter()
        if now - last[0] < (0.2 if tty else 2.0):
            return
        last[0] = now
        if tty:
            bar = ""
            if fraction is not None:
                filled = int(round(30 * fraction))
                bar = f"[{'#' * filled}{'.' * (30 - filled)}] {100 * fraction:3.0f}% "
            sys.stderr.write("\r\033[K" + bar + message[:100])
        else:
            sys.stderr.write(message + (f" ({100 * fraction:.0f}%)" if fraction is not None else "") + "\n")
        sys.stderr.flush()

    return report


def _end_progress(quiet: bool) -> None:
    if not quiet and sys.stderr.isatty():
        sys.stderr.write("\r\033[K")


def _add_law_arguments(p: argparse.ArgumentParser, required: bool = False) -> None:
    p.add_argument("--law", choices=LAW_CHOICES, default=None if not required else "hertz-mindlin",
                   help="contact law")
    p.add_argument("--kn", type=float, help="bonded normal stiffness (N/m; N/m per metre in 2D)")
    p.add_argument("--ks", type=float, help="bonded tangential stiffness (N/m; N/m per metre in 2D)")
    p.add_argument("--shear-modulus", type=float, help="Hertz-Mindlin particle shear modulus G (Pa)")
    p.add_argument("--poisson-ratio", type=float, help="Hertz-Mindlin particle Poisson ratio (-)")
    p.add_argument("--friction-angle", type=float, help="Hertz-Mindlin friction angle (degrees)")


def _non_negative(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a non-negative number, got {text}")
    return value


def _law_from_args(args, metadata: dict | None = None, preset=None):
    from .laws import make_law

    meta_law = (metadata or {}).get("law", {})
    name = args.law or meta_law.get("name") or "hertz-mindlin"
    if name == "bonded":
        names = {"kn": args.kn, "ks": args.ks}
    else:
        names = {"shear_modulus": args.shear_modulus, "poisson_ratio": args.poisson_ratio,
                 "friction_angle": args.friction_angle}
    defaults = {}
    if preset is not None:
        defaults = preset.law_parameters(name)
    elif meta_law.get("name") == name:
        defaults = meta_law.get("parameters", {})
    params = {k: (v if v is not None else defaults.get(k)) for k, v in names.items()}
    missing = [k for k, v in params.items() if v is None]
    if missing:
        flags = ", ".join("--" + k.replace("_", "-") for k in missing)
        raise GranmechError(f"the {name} law needs {flags}")
    for k, v in params.items():
        if not math.isfinite(v):
            raise GranmechError(f"--{k.replace('_', '-')} must be a finite number, got {v}")
    return make_law(name, **params), {"name": name, "parameters": params}


# ------------------------------------------------------------------ pack
def _cmd_pack(args) -> int:
    from .generation import generate_packing, make_radii
    from .io import write_packing
    from .presets import get_preset
    from .report_info import packing_info

    import os

    if os.path.splitext(args.output)[1].lower() != ".npz":
        raise GranmechError(f"-o {args.output}: generated packings have a sheared periodic cell (the "
                            "whole stress tensor is brought to P I), which YADE text cannot hold; "
                            "write .npz")
    if args.preset:
        pre = get_preset(args.preset)
        spec = {"dim": pre.dim, "n": pre.n_particles, "diameter": pre.diameter, "size_ratio": pre.size_ratio,
                "small_fraction": pre.small_fraction, "pressure": pre.pressure}
        phi0 = pre.initial_fraction
    else:
        pre = None
        if args.dim is None or args.n is None or args.diameter is None or args.pressure is None:
            raise GranmechError("give --preset A|B|C, or all of --dim, --n, --diameter and --pressure")
        spec = {"size_ratio": 1.0, "small_fraction": 0.0}
        phi0 = None
    # explicit options override the preset
    for key in ("dim", "n", "diameter", "size_ratio", "small_fraction", "pressure"):
        if getattr(args, key) is not None:
            spec[key] = getattr(args, key)
    dim, n, diameter, pressure = spec["dim"], spec["n"], spec["diameter"], spec["pressure"]
    ratio, frac = spec["size_ratio"], spec["small_fraction"]
    if dim not in (2, 3):
        raise GranmechError(f"--dim must be 2 or 3, got {dim}")
    law, law_meta = _law_from_args(args, preset=pre)
    radii = make_radii(n, dim, diameter, ratio, frac, args.polydispersity,
                       rng=None if args.polydispersity == 0 else __import__("numpy").random.default_rng(args.seed))
    t0 = time.perf_counter()
    result = generate_packing(n, dim, radii, law, pressure, seed=args.seed, initial_fraction=phi0,
                              progress=_progress(args.quiet))
    _end_progress(args.quiet)
    meta = {"preset": pre.name if pre else None, "seed": args.seed, "pressure": pressure, "law": law_meta,
            "generation_s": time.perf_counter() - t0}
    write_packing(args.output, result.packing, result.contacts, result.state, meta)
    info = packing_info(result.packing, result.contacts, result.state)
    info.update({"max_unbalanced_force_ratio": result.max_unbalanced_force / result.mean_contact_force,
                 "stress": result.stress.tolist(), "generation_s": meta["generation_s"]})
    if args.json:
        print(json.dumps(info))
    else:
        print(f"wrote {args.output}")
        _print_info(info)
        print(f"  unbalanced force   {info['max_unbalanced_force_ratio']:.2e} x mean contact force")
        print(f"  generation time    {info['generation_s']:.2f} s")
    return 0


def _print_info(info: dict) -> None:
    unit = "m^2" if info["dim"] == 2 else "m^3"
    print(f"  particles          {info['n_particles']} ({info['dim']}D, {'periodic' if info['periodic'] else 'box'})")
    print(f"  contacts (Table 1) {info['n_contacts']}  (pairs: {info['n_contact_pairs']})")
    print(f"  coordination       {info['coordination_number']:.3f}  (non-rattlers: "
          f"{info['mechanical_coordination_number']:.3f})")
    print(f"  area/volume        {info['area_or_volume']:.4g} {unit}")
    print(f"  void ratio         {info['void_ratio']:.4f}")
    print(f"  rattlers           {info['rattlers']}")
    if info.get("mean_stress") is not None:
        print(f"  mean stress        {info['mean_stress']:.6g} Pa")


# ------------------------------------------------------------------ info
def _load(path: str, tolerance: float):
    from .contacts import detect_contacts
    from .io import read_packing

    pf = read_packing(path)
    contacts = detect_contacts(pf.packing, tolerance)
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
    from .report_info import packing_info

    pf, contacts = _load(args.packing, args.contact_tolerance)
    info = packing_info(pf.packing, contacts, _stored_state(pf, contacts))
    if args.json:
        print(json.dumps(info))
    else:
        print(args.packing)
        _print_info(info)
    return 0


# ------------------------------------------------------------------ moduli
def _cmd_moduli(args) -> int:
    from .laws import check_overlaps
    from .mechanics.uniform_strain import uniform_strain_moduli
    from .report_info import packing_info

    pf, contacts = _load(args.packing, args.contact_tolerance)
    if contacts.n_contacts == 0:
        raise GranmechError(f"{args.packing}: the packing has no contacts (try a larger --contact-tolerance?)")
    law, law_meta = _law_from_args(args, pf.metadata)
    check_overlaps(contacts, pf.packing.radii, law.name)
    state = _stored_state(pf, contacts)
    if state is None or pf.metadata.get("law", {}).get("name") != law.name:
        state = law.initial_state(contacts, pf.packing.radii)
    from .mechanics.simulation import simulation_moduli

    info = packing_info(pf.packing, contacts, state)

    def record(res):
        return {"method": res.method, "law": law_meta, "stiffness_tensor": res.tensor.tolist(),
                "voigt_stiffness": res.voigt.tolist(), "moduli": res.moduli,
                "coordination_number": info["coordination_number"], "void_ratio": info["void_ratio"],
                "n_particles": info["n_particles"], "n_contacts": info["n_contacts"],
                "n_contact_pairs": info["n_contact_pairs"], "mean_stress": info["mean_stress"]}

    from .laws import RotationalSprings

    springs = RotationalSprings(args.torsional, args.rolling)
    if springs.active:
        law_meta = {**law_meta, "rotational": {"torsional": args.torsional, "rolling": args.rolling}}
    if args.geometric:
        law_meta = {**law_meta, "geometric_stiffness": True}
    results = []
    if args.method in ("uniform-strain", "both"):
        results.append(uniform_strain_moduli(pf.packing, contacts, state, law))
    if args.method in ("simulation", "both"):
        results.append(simulation_moduli(pf.packing, contacts, state, law, rotational=springs,
                                         geometric=args.geometric))
    if args.method == "both":
        us, sim = results
        diff = {k: (us.moduli[k] - sim.moduli[k]) / sim.moduli[k] for k in us.moduli}
        out = {"method": "both", "uniform_strain": record(us), "simulation": record(sim),
               "relative_difference": diff}
    else:
        out = record(results[0])
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{args.packing}: {law.name} law, {info['n_particles']} particles, {info['n_contact_pairs']} contacts")
    header = "  modulus " + "".join(f"{r.method:>18s}" for r in results)
    if args.method == "both":
        header += "   (US - sim)/sim"
    print(header)
    for k in results[0].moduli:
        unit = "   " if k.startswith("nu") else " Pa"
        line = f"  {k:7s} " + "".join(f"{r.moduli[k]:15.6g}{unit}" for r in results)
        if args.method == "both":
            line += f"   {100 * out['relative_difference'][k]:+8.2f} %"
        print(line)
    return 0


# ------------------------------------------------------------------ demo
def _cmd_demo(args) -> int:
    """Built-in example: packing C (Table 1) and its initial moduli by both methods (Table 3)."""
    import os
    import tempfile

    out = args.output or os.path.join(tempfile.gettempdir(), "granmech-demo-C.npz")
    print("granmech demo: packing C (Table 1) at 69 kPa with Hertz-Mindlin contacts")
    ns = argparse.Namespace(preset="C", seed=args.seed, output=out, json=False, quiet=args.quiet, n=None,
                            dim=None, diameter=None, pressure=None, size_ratio=None, small_fraction=None,
                            polydispersity=0.0, law=None, kn=None, ks=None, shear_modulus=None,
                            poisson_ratio=None, friction_angle=None)
    _cmd_pack(ns)
    ns_m = argparse.Namespace(packing=out, contact_tolerance=1e-9, json=False, method="both",
                              law=None, kn=None, ks=None, shear_modulus=None, poisson_ratio=None,
                              friction_angle=None, rolling=0.0, torsional=0.0, geometric=False)
    _cmd_moduli(ns_m)
    print("Table 3 of the paper (packing C):      uniform strain   simulation")
    for name, us, sim in (("E_xx", 5.49e8, 5.14e8), ("E_yy", 5.39e8, 5.63e8), ("E_zz", 5.21e8, 5.44e8),
                          ("G_xy", 2.68e8, 2.59e8)):
        print(f"  {name}                              {us:10.3g} Pa   {sim:10.3g} Pa")
    return 0


# ------------------------------------------------------------------ run
def _cmd_run(args) -> int:
    from .runs import load_config, run

    config = load_config(args.config)
    statuses = run(config, resume=args.resume, progress=_progress(args.quiet))
    _end_progress(args.quiet)
    for method, status in statuses.items():
        print(f"{method}: {status}")
    print(f"results in {config.folder}")
    return 0


# ------------------------------------------------------------------ analyze
def _cmd_analyze(args) -> int:
    from .run_analysis import analyze_run

    result = analyze_run(args.run_dir)
    moduli_path = os.path.join(args.run_dir, "initial_moduli.json")
    if args.json:
        print(json.dumps(result))
        return 0
    for method, stages in result.items():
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


# ------------------------------------------------------------------ reproduce
def _cmd_reproduce(args) -> int:
    from .reproduce import reproduce

    summary = reproduce(args.out, quick=args.quick, particles=args.particles, seed=args.seed,
                        progress=_progress(args.quiet))
    _end_progress(args.quiet)
    for claim in summary["claims"]:
        print(f"- {claim['verdict']:>13s}: {claim['claim']} -- measured: {claim['measured']}")
    print(f"report: {summary['report']} ({summary['seconds']:.0f} s)")
    return 0


# ------------------------------------------------------------------ main
def build_parser() -> argparse.ArgumentParser:
    from .contacts import DEFAULT_CONTACT_TOLERANCE

    parser = argparse.ArgumentParser(prog="granmech", description="Micromechanics of granular solids "
                                     "(Chang & Misra uniform strain theory and quasi-static simulation).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("pack", help="generate a packing at an isotropic confining stress")
    p.add_argument("--preset", help="A, B or C (Table 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True, help="output file (.npz, or YADE text .spheres/.txt)")
    p.add_argument("--dim", type=int, help="2 (disks) or 3 (spheres)")
    p.add_argument("--n", type=int, help="number of particles")
    p.add_argument("--diameter", type=float, help="diameter of the (large) particles (m)")
    p.add_argument("--size-ratio", type=float, help="small/large diameter ratio (two sizes)")
    p.add_argument("--small-fraction", type=float, help="number fraction of small particles")
    p.add_argument("--polydispersity", type=float, default=0.0, help="relative std of diameters")
    p.add_argument("--pressure", type=float, help="confining stress (Pa)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    _add_law_arguments(p)
    p.set_defaults(func=_cmd_pack)

    p = sub.add_parser("info", help="Table 1 quantities of a packing")
    p.add_argument("packing")
    p.add_argument("--json", action="store_true")
    p.add_argument("--contact-tolerance", type=float, default=DEFAULT_CONTACT_TOLERANCE)
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("moduli", help="stiffness tensor and initial moduli of a packing")
    p.add_argument("packing")
    p.add_argument("--method", default="uniform-strain", choices=("uniform-strain", "simulation", "both"))
    p.add_argument("--json", action="store_true")
    p.add_argument("--contact-tolerance", type=float, default=DEFAULT_CONTACT_TOLERANCE)
    p.add_argument("--rolling", type=_non_negative, default=0.0, metavar="G_R",
                   help="rotational springs (Eqs. 5-6): rolling stiffness, N m/rad (2D: per metre); "
                        "they act in the simulation method only")
    p.add_argument("--torsional", type=_non_negative, default=0.0, metavar="G_N",
                   help="torsional stiffness of the rotational springs, N m/rad (3D)")
    p.add_argument("--geometric", action="store_true",
                   help="simulation method: add the geometric stiffness of the contact forces "
                        "(Kuhn & Chang 2006; off by default, as in the paper)")
    _add_law_arguments(p)
    p.set_defaults(func=_cmd_moduli)

    p = sub.add_parser("run", help="run a loading path from a TOML configuration")
    p.add_argument("config")
    p.add_argument("--resume", action="store_true", help="continue from the last finished increment")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("analyze", help="tables and stage analyses of a run folder")
    p.add_argument("run_dir")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("reproduce", help="the paper's whole study: packings A, B, C, bonded and frictional, both "
                       "methods; figures, tables and report.html")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="coarser load increments (a few minutes)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--particles", type=int, help="testing aid: this many particles in every packing")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("demo", help="built-in example (packing C, initial moduli by both methods)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", help="where to write the packing")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except GranmechError as exc:
        print(f"granmech: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("granmech: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
