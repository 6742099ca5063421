"""The ``granmech`` command: a table of thin subcommands over the library.

Every subcommand validates its input and reports misuse as one line on stderr with
exit status 2 (never a traceback).

What lives here: :func:`build_parser` (every subcommand and option, with its help) and
:func:`main` (the entry point: errors to one line and an exit status);
:mod:`~granmech.cli.options` (argument types, law options, path checks, progress) and
:mod:`~granmech.cli.commands` (one function per subcommand).

May import: everything (the top layer of ``tests/test_architecture.py``, beside
:mod:`granmech.api`).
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
import sys  # noqa: E402

from ..engines.registry import ENGINES  # noqa: E402
from ..errors import GranmechError  # noqa: E402
from ..generation.compaction import MAX_SEED, make_radii  # noqa: E402  (largest --seed, declared once)
from ..generation.feasibility import MIN_PARTICLES, minimum_particles  # noqa: E402  (--n's limits)
from ..laws.hertz_mindlin import TANGENTIAL_VARIANTS  # noqa: E402
from .commands import (_cmd_analyze, _cmd_analyze_dem, _cmd_demo, _cmd_info, _cmd_moduli, _cmd_pack, _cmd_reproduce,  # noqa: E402
                       _cmd_run, _cmd_sweep)
from .options import (MAX_CONTACT_TOLERANCE, MAX_DIAMETER, MIN_DIAMETER, _add_law_arguments,  # noqa: E402
                      _contact_tolerance, _end_progress, _in_range, _integer, _non_negative, _os_reason, _Parser,
                      _positive, _seed, _shown, _threads_option, _version)


#: the help of --contact-tolerance
TOLERANCE_HELP = ("relative gap below which two particles touch: |l| <= (R_i + R_j)(1 + tol), "
                  f"dimensionless, in [0, {MAX_CONTACT_TOLERANCE:g}] (default: %(default)g)")


def build_parser() -> argparse.ArgumentParser:
    """The ``granmech`` parser: one subparser per command, each built by its ``_<command>_parser``."""
    parser = _Parser(prog="granmech", description="Micromechanics of granular solids "
                     "(Chang & Misra uniform strain theory and quasi-static simulation).")
    parser.add_argument("--version", action="version", version=f"granmech {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_pack_parser, _info_parser, _moduli_parser, _run_parser, _analyze_parser, _analyze_dem_parser,
                _reproduce_parser, _sweep_parser, _demo_parser):
        add(sub)
    parser.commands = dict(sub.choices)  # (for the help an unknown option points to)
    return parser


def _pack_parser(sub) -> None:
    """``granmech pack``: generate a packing."""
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
                        "granmech.generation.feasibility.GENERATION_COST) (default: refuse it)")
    _add_law_arguments(p, "hertz-mindlin", "the preset's; required without --preset")
    _threads_option(p)
    p.set_defaults(func=_cmd_pack)


def _packing_arguments(p) -> None:
    """The packing file and its frame, of ``info`` and ``moduli``."""
    p.add_argument("packing", help="packing file: .npz, YADE text .spheres/.txt/.dat, or LAMMPS dump "
                   ".dump/.lammpstrj or data file .data")
    p.add_argument("--frame", type=_integer(-(2**63)), metavar="N", help="frame of a LAMMPS dump: 0 the first, "
                   "negative from the end, -1 the last (default: the last)")


def _info_parser(sub) -> None:
    """``granmech info``: a packing's Table 1 quantities."""
    from ..contacts import DEFAULT_CONTACT_TOLERANCE

    p = sub.add_parser("info", help="Table 1 quantities of a packing")
    _packing_arguments(p)
    p.add_argument("--json", action="store_true",
                   help="print JSON (n_contact_pairs: contact pairs; n_contacts: Table 1's count, "
                        "the sum over particles, 2 x pairs) (default: text)")
    p.add_argument("--contact-tolerance", type=_contact_tolerance, default=DEFAULT_CONTACT_TOLERANCE,
                   help=TOLERANCE_HELP)
    p.set_defaults(func=_cmd_info)


def _moduli_parser(sub) -> None:
    """``granmech moduli``: a packing's stiffness and initial moduli."""
    from ..contacts import DEFAULT_CONTACT_TOLERANCE

    p = sub.add_parser("moduli", help="stiffness tensor and initial moduli of a packing")
    _packing_arguments(p)
    p.add_argument("--method", default="uniform-strain", metavar="METHOD[,METHOD...]",
                   help="uniform-strain (Eq. 8), static (forces from the stress through the fabric), particle "
                        "(each particle relaxed alone), pair (each contacting pair relaxed alone), simulation "
                        "(all particles relaxed), both (uniform-strain and simulation, as before), all, or a "
                        "comma-separated list; several are each compared with simulation, added if not listed "
                        "(default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print JSON (default: a table)")
    p.add_argument("--contact-tolerance", type=_contact_tolerance, default=DEFAULT_CONTACT_TOLERANCE,
                   help=TOLERANCE_HELP)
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


def _run_parser(sub) -> None:
    """``granmech run``: a loading path from a configuration."""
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


def _analyze_parser(sub) -> None:
    """``granmech analyze``: a run folder's tables and stages."""
    p = sub.add_parser("analyze", help="tables and stage analyses of a run folder")
    p.add_argument("run_dir", help="output folder of 'granmech run'")
    p.add_argument("--json", action="store_true", help="print JSON (default: text)")
    p.set_defaults(func=_cmd_analyze)


def _analyze_dem_parser(sub) -> None:
    """``granmech analyze-dem``: a LAMMPS/LIGGGHTS run analysed the paper's way."""
    p = sub.add_parser("analyze-dem", help="a LAMMPS/LIGGGHTS run's stress-strain path from its dumps, beside the "
                       "uniform strain model driven along the same strain path")
    p.add_argument("dump", help="the run's dump custom file (id, x y z, radius; many frames: docs/dem.md), or a "
                   "quoted pattern of one file per frame, 'run.*.dump' (the * LAMMPS's timestep)")
    p.add_argument("--contacts", required=True, metavar="LOCAL_DUMP",
                   help="its dump local of compute pair/local, at the same steps, columns named id1 id2 fnx fny fnz "
                        "ftx fty ftz dx dy dz (dump_modify colname; docs/dem.md) (required)")
    p.add_argument("--liggghts", metavar="KEYWORDS",
                   help="the contact dump is LIGGGHTS's: the keywords of its compute pair/gran/local, e.g. "
                        "pos,id,force_normal,force_tangential (its c_ID[k] columns in LIGGGHTS's documented order) "
                        "(default: a LAMMPS dump with named columns)")
    p.add_argument("--methods", default="uniform-strain", metavar="METHOD[,METHOD...]",
                   help="the hypotheses driven along the run's strain path: uniform-strain, particle, pair, "
                        "comma-separated (one folder each) (default: %(default)s)")
    p.add_argument("--timestep-size", type=float, metavar="DT",
                   help="the run's timestep (s): the particle rotations between frames from the dumped omegax omegay "
                        "omegaz (LAMMPS's spheres have no rotation vector) (default: none; rotations only from dumped "
                        "rotx roty rotz)")
    p.add_argument("--workers", type=_integer(1), metavar="N",
                   help="the frames on a local Dask cluster of N worker processes, one thread each, at most one per "
                        "usable core (default: every frame in this process, one after another)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="the frames on the Dask scheduler at ADDRESS, e.g. tcp://host:8786; its workers must see the "
                        "dumps at the same paths (default: none)")
    p.add_argument("--moduli", default="auto", metavar="auto|all|METHOD[,METHOD...]",
                   help="the hypotheses whose initial moduli the first frame gets (first_frame.json): auto is every "
                        "one, the simulation method's only up to 5000 particles (it factorizes the whole tangent), the "
                        "particle and pair hypotheses' up to 200,000 (they assemble it) "
                        "(default: %(default)s)")
    p.add_argument("--pressure", metavar="FILE",
                   help="the code's own pressure tensor to compare with, lines of step pxx pyy pzz pxy pxz pyz (Pa), "
                        "e.g. LAMMPS's compute pressure NULL pair written by fix print (default: none)")
    p.add_argument("--out", required=True, help="output folder, created if missing (required)")
    p.add_argument("--quiet", action="store_true", help="no progress display (default: progress on stderr)")
    _add_law_arguments(p, "hertz-mindlin", "required: the run's contact law")
    p.set_defaults(func=_cmd_analyze_dem)


def _reproduce_parser(sub) -> None:
    """``granmech reproduce``: the paper's study."""
    from ..ensembles.seeds import MAX_SEEDS, MIN_SEEDS
    from ..generation.presets import STUDY_MIN_PARTICLES, STUDY_MIN_SIZES
    from ..runtime.parallel import usable_cores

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


def _sweep_parser(sub) -> None:
    """``granmech sweep``: an ensemble on Dask."""
    from ..runtime.parallel import usable_cores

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


def _demo_parser(sub) -> None:
    """``granmech demo``: the built-in example."""
    p = sub.add_parser("demo", help="built-in example (packing C, initial moduli by both methods)")
    p.add_argument("--seed", type=_seed, default=0,
                   help=f"random seed, a whole number from 0 to {MAX_SEED} (default: %(default)s)")
    p.add_argument("-o", "--output", metavar="FILE.npz",
                   help="where to write the packing, granmech's .npz (default: a new temporary folder)")
    p.add_argument("--quiet", action="store_true", help="no progress display (default: progress on stderr)")
    p.set_defaults(func=_cmd_demo)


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

    from ..runtime.interrupts import install, is_interrupt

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
