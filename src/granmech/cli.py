"""The ``granmech`` command: a table of thin subcommands over the library.

Every subcommand validates its input and reports misuse as one line on stderr with
exit status 2 (never a traceback).
"""

from __future__ import annotations

import os

# One BLAS thread from the start: the increments of a simulation are many small
# factorizations, which OpenBLAS's threads slow down by 2x on a 2-core machine
# (measured on the YADE triaxial test); set before numpy loads, so that OpenBLAS does
# not start threads it would not use.  The results do not depend on it: the library
# computes them with one BLAS thread whatever this says (granmech.runtime.threads).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from .errors import GranmechError  # noqa: E402
from .generation.compaction import MAX_SEED  # noqa: E402  (largest --seed, declared once: packing.seed has it too)
from .generation.compaction import MIN_PARTICLES, make_radii, minimum_particles  # noqa: E402  (--n's limits)
from .laws.hertz_mindlin import TANGENTIAL_VARIANTS  # noqa: E402
from .engines.registry import ENGINES  # noqa: E402

LAW_CHOICES = ("bonded", "hertz-mindlin")
#: the command-line flags of each law's parameters
LAW_FLAGS = {"bonded": ("kn", "ks"), "hertz-mindlin": ("shear_modulus", "poisson_ratio", "friction_angle")}
#: what argparse counts as a negative number rather than an option: with an exponent,
#: ``--kn -1.75e6`` is a value (argparse's own pattern has no exponent), as are -inf, -nan
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse with granmech's one-line errors and negative numbers with exponents."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str):  # one line, like every other granmech error
        self.exit(2, f"granmech: error: {message} (see: {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        # argparse reports unknown options from the top parser ("see: granmech --help");
        # the subcommand's parser names its own help ("see: granmech info --help")
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:
            commands = getattr(self, "commands", {})
            owner = commands.get(getattr(namespace, "command", None), self)
            owner.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace


def _progress(quiet: bool):
    """A progress reporter: a bar redrawn in place on a terminal, log lines otherwise."""
    if quiet:
        return None
    last = [-math.inf]  # (the first message is shown at once)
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


def _note(text: str) -> None:
    """A note on stderr (one line), e.g. that an option was capped; nothing for ''."""
    if text:
        print(f"granmech: note: {text}", file=sys.stderr)


def _end_progress(quiet: bool) -> None:
    if not quiet and sys.stderr.isatty():
        sys.stderr.write("\r\033[K")


# ------------------------------------------------------------------ argument types
def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _finite(text: str) -> float:
    """A finite number (its sign is for the consumer to judge: a law names its range)."""
    value = _number(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def _positive(text: str) -> float:
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = _number(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a non-negative number, got {text}")
    return value


def _in_range(low: float, high: float, low_open: bool, high_open: bool):
    """A number in an interval; the message writes the interval as the help does."""
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"

    def parse(text: str) -> float:
        value = _number(text)
        ok = math.isfinite(value) and (value > low if low_open else value >= low) and (
            value < high if high_open else value <= high)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be in {interval}, got {text}")
        return value

    return parse


def _integer(minimum: int, maximum: int | None = None):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f"from {minimum} to {maximum}" if maximum is not None else f"of at least {minimum}"
            raise argparse.ArgumentTypeError(f"must be a whole number {bound}, got {text}")
        return value

    return parse


_seed = _integer(0, MAX_SEED)

#: --diameter range (m): from a nanometre to ten metres -- beyond either end the
#: particle is not a grain (and 1e300 or 1e-300 overflow the volumes)
MIN_DIAMETER, MAX_DIAMETER = 1e-9, 10.0
#: largest --contact-tolerance, a fraction of the radii sum R_i + R_j: a gap of 1 % of
#: it is visible to the eye; a file whose touching particles are farther apart than
#: that is not a packing of touching particles (YADE text of 6 digits has gaps ~1e-6)
MAX_CONTACT_TOLERANCE = 1e-2
_contact_tolerance = _in_range(0.0, MAX_CONTACT_TOLERANCE, False, False)


def _add_law_arguments(p: argparse.ArgumentParser, default_note: str, source: str) -> None:
    """The law flags; ``source`` says where a parameter not given comes from (the
    preset for ``pack``, the packing file's metadata for ``moduli``)."""
    p.add_argument("--law", choices=LAW_CHOICES, default=None,
                   help=f"contact law (default: {default_note})")
    p.add_argument("--kn", type=_finite, metavar="K_N",
                   help="bonded law: normal stiffness, positive, N/m (2D: N/m per metre of thickness, Pa) "
                        f"(default: {source})")
    p.add_argument("--ks", type=_finite, metavar="K_S",
                   help="bonded law: tangential stiffness, positive, N/m (2D: N/m per metre, Pa) "
                        f"(default: {source})")
    p.add_argument("--shear-modulus", type=_finite, metavar="G",
                   help=f"hertz-mindlin law: particle shear modulus G, positive, Pa (default: {source})")
    p.add_argument("--poisson-ratio", type=_finite, metavar="NU",
                   help="hertz-mindlin law: particle Poisson ratio, dimensionless, in [0, 0.5) "
                        f"(default: {source})")
    p.add_argument("--friction-angle", type=_finite, metavar="DEG",
                   help="hertz-mindlin law: inter-particle friction angle, degrees, in [0, 90); "
                        f"0 is frictionless (default: {source})")


def _flag(key: str) -> str:
    return "--" + key.replace("_", "-")


def _law_from_args(args, metadata: dict | None = None, preset=None):
    """The contact law of the command line, the preset or the file's metadata.

    Raises
    ------
    GranmechError
        For the flags of the other law (they would do nothing), missing parameters
        (named with their units) or values the law refuses.
    """
    from .laws import make_law

    meta_law = (metadata or {}).get("law", {})
    meta_law = meta_law if isinstance(meta_law, dict) else {}
    name = args.law or meta_law.get("name") or "hertz-mindlin"
    if name not in LAW_FLAGS:
        raise GranmechError(f"the packing file names an unknown contact law {name!r}; "
                            f"choose one with --law {'|'.join(LAW_CHOICES)}")
    other = [k for law, keys in LAW_FLAGS.items() if law != name for k in keys if getattr(args, k) is not None]
    if other:
        flags = ", ".join(_flag(k) for k in other)
        verb = "belongs" if len(other) == 1 else "belong"
        how = f"--law {name}" if args.law else f"the {name} law in use"
        owner = next(law for law, keys in LAW_FLAGS.items() if other[0] in keys)
        raise GranmechError(f"{flags} {verb} to the {owner} law and would do nothing with {how}; "
                            f"drop {'it' if len(other) == 1 else 'them'} or give --law {owner}")
    names = {k: getattr(args, k) for k in LAW_FLAGS[name]}
    defaults = {}
    if preset is not None:
        defaults = preset.law_parameters(name)
    elif meta_law.get("name") == name and isinstance(meta_law.get("parameters"), dict):
        defaults = meta_law["parameters"]
    params = {k: (v if v is not None else defaults.get(k)) for k, v in names.items()}
    law = make_law(name, **params)  # names missing or invalid parameters with their units
    return law, {"name": name, "parameters": {k: float(v) for k, v in params.items()}}


# ------------------------------------------------------------------ paths
def _shown(path: str) -> str:
    """A path as printed: normalised, and relative to the working folder if shorter."""
    path = os.path.normpath(str(path))
    try:
        rel = os.path.relpath(path)
    except ValueError:  # another drive (Windows)
        return path
    return rel if len(rel) < len(path) and not rel.startswith("..") else path


def _os_reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _check_output_file(path: str, option: str = "-o") -> None:
    """Refuse an output file that cannot be written, before any work is done.

    The file is opened for appending (created if missing, then removed again), which
    tests the folder, the permissions and the file system as the real write will.
    """
    if not path:
        raise GranmechError(f"{option} needs a file name, e.g. {option} packing.npz")
    shown = _shown(path)
    if os.path.isdir(path):
        example = _shown(os.path.join(path, "packing.npz"))
        raise GranmechError(f"{option} {shown}: is a folder; give a file name, e.g. {example}")
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise GranmechError(f"{option} {shown}: {_shown(folder)} is a file, not a folder")
    if not os.path.isdir(folder):
        raise GranmechError(f"{option} {shown}: no such folder {_shown(folder)}; create it first")
    existed = os.path.exists(path)
    try:
        with open(path, "ab"):
            pass
        if not existed:
            os.remove(path)
    except OSError as exc:
        raise GranmechError(f"cannot write {shown}: {_os_reason(exc)}") from None


#: the packing files ``pack`` and ``demo`` write, with what each holds
OUTPUT_FORMATS = {".npz": "granmech's packing file: particles, cell, contact state and metadata",
                  ".data": "a LAMMPS data file, atom_style sphere: positions, diameters and the cell"}


def _check_npz_output(path: str, option: str = "-o", accepted: tuple = tuple(OUTPUT_FORMATS)) -> None:
    """An output packing file is granmech's .npz or (where ``accepted`` has it) a LAMMPS
    .data file: its name must say which."""
    if not path:
        raise GranmechError(f"{option} needs a file name, e.g. {option} packing.npz")
    ext = os.path.splitext(path)[1].lower()
    if ext in accepted:
        return
    if ext in (".spheres", ".txt", ".dat"):
        raise GranmechError(f"{option} {_shown(path)}: generated packings have a sheared periodic cell (the "
                            "whole stress tensor is brought to P I), which YADE text cannot hold; "
                            f"write {' or '.join(accepted)}")
    kinds = " or ".join(f"{e} ({OUTPUT_FORMATS[e].split(':')[0]})" for e in accepted)
    raise GranmechError(f"{option} must end in {kinds}, got {_shown(path)}")


def _check_input_file(path: str, what: str) -> None:
    shown = _shown(path)
    if not os.path.exists(path):
        raise GranmechError(f"no such file: {shown}")
    if os.path.isdir(path):
        raise GranmechError(f"{shown} is a folder, not {what}")
    if not os.path.isfile(path):
        raise GranmechError(f"{shown} is not a regular file; give {what}")
    if not os.access(path, os.R_OK):
        raise GranmechError(f"cannot read {shown}: permission denied")


# ------------------------------------------------------------------ pack
PACK_SPEC = ("dim", "n", "diameter", "size_ratio", "small_fraction", "polydispersity", "pressure")


def _cmd_pack(args) -> int:
    from .generation.compaction import generate_packing, make_radii, minimum_particles
    from .io import write_packing
    from .generation.presets import get_preset
    from .study.report_info import packing_info

    from .generation.compaction import check_confinement

    _check_npz_output(args.output)
    _check_output_file(args.output)
    existed = os.path.exists(args.output)
    if args.preset:
        pre = get_preset(args.preset)
        spec = {"dim": pre.dim, "n": pre.n_particles, "diameter": pre.diameter, "size_ratio": pre.size_ratio,
                "small_fraction": pre.small_fraction, "pressure": pre.pressure, "polydispersity": pre.polydispersity}
        phi0 = pre.initial_fraction
    else:
        pre = None
        if args.dim is None or args.n is None or args.diameter is None or args.pressure is None:
            raise GranmechError("give --preset A|B|C, or all of --dim, --n, --diameter and --pressure")
        spec = {"size_ratio": 1.0, "small_fraction": 0.0, "polydispersity": 0.0}
        phi0 = None
    # explicit options override the preset
    for key in PACK_SPEC:
        if getattr(args, key) is not None:
            spec[key] = getattr(args, key)
    dim, n, diameter, pressure = spec["dim"], spec["n"], spec["diameter"], spec["pressure"]
    ratio, frac = spec["size_ratio"], spec["small_fraction"]
    if args.size_ratio is not None and args.size_ratio != 1.0 and args.small_fraction is None and frac == 0.0:
        raise GranmechError("--size-ratio does nothing without --small-fraction (the number fraction of "
                            "small particles, in [0, 1])")
    if args.small_fraction is not None and args.small_fraction != 0.0 and args.size_ratio is None and ratio == 1.0:
        raise GranmechError("--small-fraction does nothing without --size-ratio (the small/large diameter "
                            "ratio, in (0, 1)): every particle would have the same size")
    law, law_meta = _law_from_args(args, preset=pre)
    protocol = args.protocol or (pre.protocol if pre is not None else "frictionless")
    if not args.force:  # (before any work: the estimate from the measured cost per particle)
        from .generation.compaction import check_generation_cost

        check_generation_cost(n, dim, protocol)
    import numpy as np

    spread = spec["polydispersity"]

    def radii_of(count: int):
        return make_radii(count, dim, diameter, ratio, frac, spread,
                          rng=None if spread == 0 else np.random.default_rng(args.seed))

    radii = radii_of(n)
    least = minimum_particles(dim, radii_of, phi0, protocol)  # (before any work, exactly for these sizes)
    if n < least:
        raise GranmechError(f"--n {n}: a periodic cell needs at least {least} of these particles (in the cell of "
                            "fewer a particle would meet its own periodic image)")
    # the pressure against the contact stiffness, before any work (and the same check as
    # generate_packing's, with the mean diameter)
    check_confinement(law, pressure, 2.0 * float(np.mean(radii)), dim,
                      what="--pressure" if args.pressure is not None else f"preset {pre.name}'s pressure")
    t0 = time.perf_counter()
    if protocol == "frictional" and not (0 < getattr(law, "friction_coefficient", math.inf) < math.inf):
        raise GranmechError("--protocol frictional compacts with friction: give a hertz-mindlin law with a "
                            "friction angle (and load the packing with any law in a run)")
    result = generate_packing(n, dim, radii, law, pressure, seed=args.seed, initial_fraction=phi0,
                              progress=_progress(args.quiet), protocol=protocol, threads=getattr(args, "threads", None))
    _end_progress(args.quiet)
    meta = {"preset": pre.name if pre else None, "seed": args.seed, "pressure": pressure, "law": law_meta,
            "generation_s": time.perf_counter() - t0}
    write_packing(args.output, result.packing, result.contacts, result.state, meta)
    if os.path.splitext(args.output)[1].lower() == ".data":  # (on stderr: --json keeps stdout JSON)
        from .io.lammps import is_restricted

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
    from .contacts import DEFAULT_CONTACT_TOLERANCE, detect_contacts
    from .errors import CellTooSmallError
    from .io import read_packing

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
    from .study.report_info import packing_info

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
    from .laws import check_torsion

    check_torsion(args.torsional, dim, "--torsional")  # (the rule of granmech run's rotational.torsional)


def _cmd_moduli(args) -> int:
    from .api import tangent_state
    from .laws import RotationalSprings
    from .hypotheses.registry import SPRING_METHODS, estimate_moduli, method_names
    from .study.report_info import packing_info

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
    return 0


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


def _with_overrides(config, args):
    """The configuration with the command line's --engine, --tangential and --threads."""
    import dataclasses

    if args.engine is not None:
        config = dataclasses.replace(config, engine=args.engine)
    if getattr(args, "threads", None) is not None:
        config = dataclasses.replace(config, threads=args.threads)
    if args.tangential is not None:
        if config.law_name != "hertz-mindlin":
            raise GranmechError(f"--tangential is a parameter of the hertz-mindlin law; the configuration's law is "
                                f"{config.law_name}")
        config = dataclasses.replace(config, law_parameters={**config.law_parameters, "tangential": args.tangential})
    return config


def _cmd_run(args) -> int:
    if args.resume and args.overwrite:
        raise GranmechError("--resume and --overwrite exclude each other: --resume continues the run in the "
                            "output folder, --overwrite replaces it; give one")
    _check_config_file(args.config)
    from .runs.config import load_config
    from .runs.runner import run

    config = load_config(args.config)
    config = _with_overrides(config, args)
    statuses = run(config, resume=args.resume, overwrite=args.overwrite, progress=_progress(args.quiet))
    _end_progress(args.quiet)
    for method, status in statuses.items():
        print(f"{method}: {status}")
    print(f"results in {_shown(config.folder)}")
    return 0


# ------------------------------------------------------------------ analyze
def _cmd_analyze(args) -> int:
    from .study.run_analysis import analyze_run, unfinished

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


# ------------------------------------------------------------------ reproduce
def _check_output_folder(path: str, option: str) -> None:
    if not path:
        raise GranmechError(f"{option} needs a folder name, e.g. {option} results")
    shown = _shown(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise GranmechError(f"{option} {shown}: is a file, not a folder; give a folder (it is created if missing)")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise GranmechError(f"cannot create the folder {shown}: {_os_reason(exc)}") from None
    if not os.access(path, os.W_OK):
        raise GranmechError(f"cannot write in {shown}: permission denied")


def _cmd_reproduce(args) -> int:
    from .study.reproduce import reproduce

    if args.particles is not None:  # (packing C, spheres, is the dearest: as granmech pack estimates it)
        from .generation.compaction import check_generation_cost

        check_generation_cost(args.particles, 3, fix="use fewer --particles")
    if args.seeds is not None:  # the ensemble over seeds (checked before the output folder is made)
        from .ensembles.seeds import parse_seeds, reproduce_seeds, reproduce_seeds_sizes

        seeds = parse_seeds(args.seeds)
        if args.workers is not None and args.scheduler is None:
            from .runtime.parallel import local_workers

            args.workers, note = local_workers(args.workers)
            _note(note)
        if args.sizes is not None:
            from .study.sizes import parse_sizes

            if args.particles is not None or args.paper_z:
                raise GranmechError("--sizes with --seeds names every size itself: leave out --particles and "
                                    "--paper-z")
            sizes = parse_sizes(args.sizes)
            _check_output_folder(args.out, "--out")
            comparison = reproduce_seeds_sizes(args.out, sizes, seeds, quick=args.quick, engine=args.engine,
                                               workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                                               progress=_progress(args.quiet), overwrite=args.overwrite)
            _end_progress(args.quiet)
            for c in comparison["claims"]:
                verdicts = ", ".join(f"{label} {c['by_size'].get(label, {}).get('verdict', '-')}"
                                     for label in comparison["sizes"])
                print(f"{'≠' if c['changed'] else ' '} {c['key']} ({c['packing']}): {verdicts}")
            print(f"report: {_shown(comparison['report'])} ({comparison['seconds']:.0f} s)")
            return 0
        _check_output_folder(args.out, "--out")
        result = reproduce_seeds(args.out, seeds, quick=args.quick, particles=args.particles, engine=args.engine,
                                 workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                                 progress=_progress(args.quiet), at_paper_z=args.paper_z, overwrite=args.overwrite)
        _end_progress(args.quiet)
        for c in result["claims"]:
            freq = ", ".join(f"{n} {v}" for v, n in c["frequencies"].items())
            print(f"- {c['verdict']:>13s}: {c['key']} ({c['packing']}) -- {freq}; {c['reason']}")
        print(f"report: {_shown(result['report'])} ({result['seconds']:.0f} s)")
        return 0
    for option in ("workers", "scheduler"):
        if getattr(args, option) is not None:
            raise GranmechError(f"--{option} runs the seeds of an ensemble: give --seeds LIST (e.g. --seeds 0-7)")
    if args.paper_z:
        raise GranmechError("--paper-z works on the seeds of an ensemble: give --seeds LIST (e.g. --seeds 0-3)")
    if args.sizes is not None:  # (checked before the output folder is made)
        from .study.sizes import parse_sizes, reproduce_sizes

        if args.particles is not None:
            raise GranmechError("--sizes and --particles exclude each other: --sizes names every size, e.g. "
                                "--sizes paper,1000")
        sizes = parse_sizes(args.sizes)
    _check_output_folder(args.out, "--out")
    if args.sizes is not None:
        comparison = reproduce_sizes(args.out, sizes, quick=args.quick, seed=args.seed,
                                     progress=_progress(args.quiet), engine=args.engine, resume=args.resume,
                                     overwrite=args.overwrite)
        _end_progress(args.quiet)
        for c in comparison["claims"]:
            verdicts = ", ".join(f"{label} {c['verdicts'].get(label, '-')}" for label in comparison["sizes"])
            print(f"{'≠' if c['changed'] else ' '} {c['key']} ({c['packing']}): {verdicts}")
        print(f"report: {_shown(comparison['report'])} ({comparison['seconds']:.0f} s)")
        return 0
    summary = reproduce(args.out, quick=args.quick, particles=args.particles, seed=args.seed,
                        progress=_progress(args.quiet), engine=args.engine, resume=args.resume,
                        overwrite=args.overwrite)
    _end_progress(args.quiet)
    for claim in summary["claims"]:
        print(f"- {claim['verdict']:>13s}: {claim['claim']} -- measured: {claim['measured']}")
    print(f"report: {_shown(summary['report'])} ({summary['seconds']:.0f} s)")
    return 0


# ------------------------------------------------------------------ sweep
def _cmd_sweep(args) -> int:
    """Run a sweep file's cases on dask.distributed; tables, figures and error bars."""
    from .api import sweep
    from .errors import RunError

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


# ------------------------------------------------------------------ main
def _version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("granmech")
    except (ImportError, PackageNotFoundError):
        from .version import __version__

        return __version__


def _thread_count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return n


def _threads_option(p, overriding: str | None = None) -> None:
    """``--threads N``: the compiled loops' threads (granmech.runtime.threads.kernel_threads)."""
    over = f", overriding {overriding}" if overriding else ""
    p.add_argument("--threads", type=_thread_count, default=None, metavar="N",
                   help=f"threads of the compiled loops{over} (default: every usable core; "
                        "the results are the same bits on any count)")


def build_parser() -> argparse.ArgumentParser:
    from .contacts import DEFAULT_CONTACT_TOLERANCE
    from .runtime.parallel import usable_cores
    from .ensembles.seeds import MAX_SEEDS, MIN_SEEDS
    from .generation.presets import STUDY_MIN_PARTICLES, STUDY_MIN_SIZES

    parser = _Parser(prog="granmech", description="Micromechanics of granular solids "
                     "(Chang & Misra uniform strain theory and quasi-static simulation).")
    parser.add_argument("--version", action="version", version=f"granmech {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    tolerance_help = ("relative gap below which two particles touch: |l| <= (R_i + R_j)(1 + tol), "
                      f"dimensionless, in [0, {MAX_CONTACT_TOLERANCE:g}] (default: %(default)g)")

    p = sub.add_parser("pack", help="generate a packing at an isotropic confining stress")
    p.add_argument("--preset", type=str.upper, choices=("A", "B", "C"),
                   help="the paper's packing A, B or C (Table 1; explicit options override it) (default: none)")
    p.add_argument("--seed", type=_seed, default=0,
                   help=f"random seed, a whole number from 0 to {MAX_SEED} (default: %(default)s)")
    p.add_argument("--protocol", choices=("frictionless", "frictional"), default=None,
                   help="frictionless FIRE compaction, or compaction with the law's friction (one-size disks "
                        "come out random, not a crystal; needs a frictional law) (default: the preset's, "
                        "else frictionless)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.npz|FILE.data",
                   help="output packing file, by extension: .npz, granmech's format (particles, cell, contact "
                        "state, law); or .data, a LAMMPS data file (atom_style sphere, units si: positions, "
                        "diameters and the cell, a sheared cell rotated into LAMMPS's restricted triclinic form; "
                        "no contact forces) (required)")
    p.add_argument("--dim", type=int, choices=(2, 3),
                   help="2 (disks) or 3 (spheres) (default: the preset's)")
    one_size = {d: minimum_particles(d, lambda m, d=d: make_radii(m, d, 1.0)) for d in (2, 3)}
    p.add_argument("--n", type=_integer(MIN_PARTICLES),
                   help=f"number of particles, at least {MIN_PARTICLES}; a periodic cell needs more, how many "
                        f"depends on the sizes and is said before generating (one size: {one_size[2]} disks, "
                        f"{one_size[3]} spheres) (default: the preset's)")
    p.add_argument("--diameter", type=_in_range(MIN_DIAMETER, MAX_DIAMETER, False, False),
                   help=f"diameter of the (large) particles, m, in [{MIN_DIAMETER:g}, {MAX_DIAMETER:g}] "
                        "(default: the preset's)")
    p.add_argument("--size-ratio", type=_in_range(0, 1, True, False),
                   help="small/large diameter ratio of two sizes, in (0, 1] (default: the preset's, or 1)")
    p.add_argument("--small-fraction", type=_in_range(0, 1, False, False),
                   help="number fraction of small particles, in [0, 1] (default: the preset's, or 0)")
    p.add_argument("--polydispersity", type=_in_range(0, 0.5, False, True),
                   help="relative standard deviation of a uniform spread of the diameters, in [0, 0.5); 0 for "
                        "one size (default: the preset's -- A: 0.1 -- or 0)")
    p.add_argument("--pressure", type=_positive,
                   help="confining stress, Pa; it must overlap the particles, with the law's stiffness, by "
                        "between 1e-6 and 10 %% of their diameter (default: the preset's)")
    p.add_argument("--json", action="store_true", help="print the packing's figures as JSON (default: text)")
    p.add_argument("--quiet", action="store_true", help="no progress display (default: progress on stderr)")
    p.add_argument("--force", action="store_true",
                   help="start a generation whose estimated memory exceeds what the machine has available, or "
                        "whose estimated CPU time exceeds an hour (estimates from measured costs: "
                        "granmech.generation.compaction.GENERATION_COST) (default: refuse it)")
    _add_law_arguments(p, "hertz-mindlin", "the preset's; required without --preset")
    _threads_option(p)
    p.set_defaults(func=_cmd_pack)

    p = sub.add_parser("info", help="Table 1 quantities of a packing")
    p.add_argument("packing", help="packing file: .npz, YADE text .spheres/.txt/.dat, or LAMMPS dump "
                   ".dump/.lammpstrj or data file .data")
    p.add_argument("--frame", type=_integer(-(2**63)), metavar="N", help="frame of a LAMMPS dump: 0 the first, "
                   "negative from the end, -1 the last (default: the last)")
    p.add_argument("--json", action="store_true",
                   help="print JSON (n_contact_pairs: contact pairs; n_contacts: Table 1's count, "
                        "the sum over particles, 2 x pairs) (default: text)")
    p.add_argument("--contact-tolerance", type=_contact_tolerance, default=DEFAULT_CONTACT_TOLERANCE,
                   help=tolerance_help)
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("moduli", help="stiffness tensor and initial moduli of a packing")
    p.add_argument("packing", help="packing file: .npz, YADE text .spheres/.txt/.dat, or LAMMPS dump "
                   ".dump/.lammpstrj or data file .data")
    p.add_argument("--frame", type=_integer(-(2**63)), metavar="N", help="frame of a LAMMPS dump: 0 the first, "
                   "negative from the end, -1 the last (default: the last)")
    p.add_argument("--method", default="uniform-strain", metavar="METHOD[,METHOD...]",
                   help="uniform-strain (Eq. 8), static (forces from the stress through the fabric), particle "
                        "(each particle relaxed alone), pair (each contacting pair relaxed alone), simulation "
                        "(all particles relaxed), both (uniform-strain and simulation, as before), all, or a "
                        "comma-separated list; several are each compared with simulation, added if not listed "
                        "(default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print JSON (default: a table)")
    p.add_argument("--contact-tolerance", type=_contact_tolerance, default=DEFAULT_CONTACT_TOLERANCE,
                   help=tolerance_help)
    p.add_argument("--rolling", type=_non_negative, default=0.0, metavar="G_R",
                   help="rotational springs (Eqs. 5-6): rolling stiffness, N m/rad (2D: per metre); "
                        "they act in the simulation method only (default: %(default)s)")
    p.add_argument("--torsional", type=_non_negative, default=0.0, metavar="G_N",
                   help="torsional stiffness of the rotational springs, N m/rad; 3D and the simulation "
                        "method only (default: %(default)s)")
    p.add_argument("--geometric", action="store_true",
                   help="simulation method: add the geometric stiffness of the contact forces "
                        "(Kuhn & Chang 2006) (default: off, as in the paper)")
    _add_law_arguments(p, "the packing file's, else hertz-mindlin", "the packing file's, if it records one")
    p.set_defaults(func=_cmd_moduli)

    p = sub.add_parser("run", help="run a loading path from a TOML configuration")
    p.add_argument("config", help="TOML run configuration file")
    p.add_argument("--resume", action="store_true",
                   help="continue from the last finished increment (default: start afresh)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing run in the output folder (default: refuse to)")
    p.add_argument("--quiet", action="store_true", help="no progress display (default: progress on stderr)")
    p.add_argument("--engine", choices=ENGINES, default=None,
                   help="engine of the simulation method, overriding solver.engine of the configuration "
                        "(default: the configuration's, else newton)")
    p.add_argument("--tangential", choices=TANGENTIAL_VARIANTS, default=None,
                   help="hertz-mindlin tangential stiffness, overriding law.tangential of the configuration "
                        "(default: the configuration's, else mindlin-deresiewicz, the paper's)")
    _threads_option(p, "solver.threads of the configuration")
    p.set_defaults(func=_cmd_run, resumable="increments")

    p = sub.add_parser("analyze", help="tables and stage analyses of a run folder")
    p.add_argument("run_dir", help="output folder of 'granmech run'")
    p.add_argument("--json", action="store_true", help="print JSON (default: text)")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("reproduce", help="the paper's whole study: packings A, B, C, bonded and frictional, both "
                       "methods; figures, tables and report.html")
    p.add_argument("--out", required=True, help="output folder, created if missing (required)")
    p.add_argument("--quick", action="store_true",
                   help="coarser load increments, a few minutes (default: the paper's increments)")
    p.add_argument("--seed", type=_seed, default=0,
                   help=f"random seed, a whole number from 0 to {MAX_SEED} (default: %(default)s)")
    least = min(STUDY_MIN_PARTICLES.values())
    p.add_argument("--particles", type=_integer(least),
                   help=f"this many particles in every packing, at least {least}; the disks of A and B at least "
                        f"{STUDY_MIN_PARTICLES[2]}, the spheres of C at least {STUDY_MIN_PARTICLES[3]} (a smaller "
                        "number is raised to it) (default: the presets'); e.g. 1000 for the claims at a "
                        "representative size (about 30 minutes)")
    p.add_argument("--sizes", metavar="LIST",
                   help=f"the study at each size of a comma-separated list of at least {STUDY_MIN_SIZES} ('paper': "
                        f"the presets' numbers; or a number of particles, at least {least}, as --particles), e.g. "
                        "paper,1000: one folder per size and a report.html of each claim's verdicts side by side "
                        "(default: a single study)")
    p.add_argument("--engine", choices=("auto", *ENGINES), default="auto",
                   help="engine of the simulation runs: auto (newton for the bonded cases, relaxation for the "
                        "frictional ones), or newton (the paper's static method) or relaxation for every case "
                        "(default: %(default)s)")
    p.add_argument("--seeds", metavar="LIST",
                   help=f"the study as an ensemble: one study per seed of a list of seeds and ranges (e.g. 0-7; at "
                        f"least {MIN_SEEDS}, at most {MAX_SEEDS} seeds), each in DIR/seed<k>/, and DIR/report.html of "
                        "each claim over the seeds (verdict frequencies, "
                        "the deciding figure's 95 %% interval, an ensemble verdict) (default: a single study)")
    p.add_argument("--workers", type=_integer(1), metavar="N",
                   help="with --seeds: worker processes of the local Dask cluster, at most one per usable core "
                        f"({usable_cores()} here; more are capped to it, with a note) (default: the usable cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --seeds: the address of a running Dask scheduler (e.g. tcp://host:8786) instead of a "
                        "local cluster (default: a local cluster)")
    p.add_argument("--resume", action="store_true",
                   help="continue the study in --out: every case (with --seeds: every seed) finished with the same "
                        "settings is kept as it is, the others computed (default: a folder that holds a study is "
                        "refused)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the study in --out (only the files a study writes are removed; a folder of other "
                        "files is always refused)")
    p.add_argument("--paper-z", action="store_true",
                   help="with --seeds: also the claims at the paper's coordination number: packing C's compaction "
                        "friction and the bonded A's and B's bonding pressure span Z (the report's 'At the paper's "
                        "Z') (default: off)")
    p.add_argument("--quiet", action="store_true", help="no progress display (default: progress on stderr)")
    p.set_defaults(func=_cmd_reproduce, resumable="cases")

    p = sub.add_parser("sweep", help="ensembles: a grid of packings x seeds on dask.distributed; Table 1 "
                       "quantities and moduli with 95 %% confidence intervals, tables and figures")
    p.add_argument("sweep", help="TOML sweep file ([base], [grid], [output]; see docs/sweep.md)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask scheduler at ADDRESS, e.g. tcp://host:8786 (default: a local cluster)")
    p.add_argument("--workers", type=_integer(1), metavar="N",
                   help="worker processes of the local cluster, one thread each, at most one per usable core "
                        f"({usable_cores()} here; more are capped to it, with a note) (default: the usable cores)")
    p.add_argument("--resume", action="store_true",
                   help="skip the cases finished before (refused if the sweep file changed one) "
                        "(default: refuse a folder that holds a sweep)")
    p.add_argument("--quiet", action="store_true", help="no progress display (default: progress on stderr)")
    p.set_defaults(func=_cmd_sweep, resumable="cases")

    p = sub.add_parser("demo", help="built-in example (packing C, initial moduli by both methods)")
    p.add_argument("--seed", type=_seed, default=0,
                   help=f"random seed, a whole number from 0 to {MAX_SEED} (default: %(default)s)")
    p.add_argument("-o", "--output", metavar="FILE.npz",
                   help="where to write the packing, granmech's .npz (default: a new temporary folder)")
    p.add_argument("--quiet", action="store_true", help="no progress display (default: progress on stderr)")
    p.set_defaults(func=_cmd_demo)
    parser.commands = dict(sub.choices)  # (for the help an unknown option points to)
    return parser


def _stdout_to_devnull() -> None:
    """After a broken pipe: point stdout at /dev/null, so that the interpreter's own
    flush at exit finds nothing to fail on (the Python docs' note on SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):  # stdout is no file (captured, closed)
        pass


def main(argv=None) -> int:
    """Run the command line; returns the exit status (argparse's errors exit with 2).

    numpy's RuntimeWarnings (overflow, invalid value, ...) are not shown: every result
    a command prints is checked for finiteness and refused in one line when it is not,
    and the inputs that made them (diameters of 1e300 m, ...) are refused up front; a
    warning would only add lines of Python internals to stderr.  A closed stdout
    (``granmech analyze RUN | head -1``) ends quietly with status 141 (128 + SIGPIPE).
    """
    import warnings

    from .runtime.interrupts import install, is_interrupt

    parser = build_parser()
    args = parser.parse_args(argv)
    install()  # Ctrl-C inside compiled code ends here too, not in a SystemError
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            status = int(args.func(args) or 0)
        sys.stdout.flush()  # (here, where a broken pipe is caught, not at exit)
        return status
    except BrokenPipeError:
        _stdout_to_devnull()
        return 141
    except GranmechError as exc:
        print(f"granmech: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:  # a file the checks above could not foresee (full disk, ...)
        where = f"{_shown(exc.filename)}: " if getattr(exc, "filename", None) else ""
        print(f"granmech: error: {where}{_os_reason(exc)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, SystemError) as exc:
        if not is_interrupt(exc):
            raise
        _end_progress(getattr(args, "quiet", True))
        if hasattr(args, "resumable"):  # (what is saved): say how to go on -- the same command, --resume
            import shlex

            given = list(sys.argv[1:] if argv is None else argv)
            again = " ".join(shlex.quote(a) for a in given if a not in ("--resume", "--overwrite"))
            print(f'granmech: interrupted; the finished {args.resumable} are saved: resume with '
                  f'"granmech {again} --resume"', file=sys.stderr)
        else:
            print("granmech: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
