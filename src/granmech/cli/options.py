"""The command line's vocabulary: argument types that refuse a bad value with one line
(numbers, ranges, seeds, thread counts), the contact-law options and the law they make,
the checks of input and output paths, and the progress display on stderr.
"""

from __future__ import annotations

import os
import argparse
import math
import shutil
import re
import sys
import time

from ..errors import GranmechError
from ..runtime.folders import os_reason as _os_reason
from ..runtime.folders import shown_path as _shown
from ..generation.compaction import MAX_SEED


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
            width = shutil.get_terminal_size((120, 24)).columns  # (a longer line wraps: no redraw)
            sys.stderr.write("\r\033[K" + bar + message[:max(20, width - len(bar) - 1)])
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
    from ..laws import make_law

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


# ------------------------------------------------------------------ main
def _version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("granmech")
    except (ImportError, PackageNotFoundError):
        from ..version import __version__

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
