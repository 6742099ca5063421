"""The run configuration: one declared schema, one validator, one loader.

A run is configured by a TOML file (``granmech run CONFIG.toml``) with the sections
``[packing]``, ``[law]``, ``[rotational]``, ``[loading]``, ``[solver]`` and ``[output]``.
Every key is declared once here as a :class:`~granmech.runs.schema.Key` -- its type, its range (with open or
closed ends), its unit, its default and a one-line description -- except the keys of
``[loading]``, which are the fields of :class:`~granmech.runs.loading.CompressionPath`
(their metadata carries range, unit and description).  The loader, the error messages
and the documentation (:func:`describe_schema`) all come from these declarations;
:meth:`CompressionPath.__post_init__ <granmech.runs.loading.CompressionPath>` calls the same
validator (:func:`granmech.runs.loading.check_path`), so a path built in Python is checked as a file is.

Every problem is a :class:`~granmech.errors.GranmechError` of one line that names the
key, the allowed values (range and unit) and the value given::

    config: loading.increment: must be a number in (0, 1e-2] (strain, with control =
    "strain"), got 1725; allow_large_increment = true lifts the limit

Rules between keys:

* ``[packing]``: exactly one of ``file`` and ``preset``; ``seed`` only with ``preset``.
* ``loading.continue_post_peak = true`` only with ``control = "stress"``.
* ``[law]``: the keys of the law ``name`` chooses, all of them, and no other.
* ``loading.increment`` is a stress (Pa) at most the confinement for ``control =
  "stress"``, a strain at most 1e-2 for ``control = "strain"``; ``allow_large_increment
  = true`` lifts either upper limit.
* ``loading.max_stress_ratio`` and ``loading.max_axial_strain`` may be ``inf`` (TOML
  ``inf``): the criterion is off; ``max_increments`` always bounds a path.

Integers must be TOML integers (``3``, not ``3.0``); numbers may be integers or floats;
booleans are never numbers.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field

from ..engines.newton import PATH_METHODS
from ..engines.registry import ENGINES, INERTIAL_NUMBER, make_solver
from ..errors import GranmechError
from ..generation.compaction import MAX_SEED
from ..io import describe_extensions
from ..laws import LAWS, RotationalSprings, make_law
from ..laws.hertz_mindlin import TANGENTIAL_VARIANTS
from .loading import LOADING_KEYS, CompressionPath, check_loading
from .schema import (REQUIRED, Interval, Key, _bad, _key, _missing, _name, _quoted, check_value, closest_name,
                     show_value, suggest_name)

#: the keys a resumed run may change (its stop criteria); every other key of a resumed
#: run's configuration must be the one it started with
STOP_KEYS = ("loading.max_stress_ratio", "loading.max_axial_strain", "loading.max_increments")



_LAW_UNIT = "N/m; 2D: N/m per metre of thickness"
#: the seeds of a generated packing: the bound the command line's --seed has too
_SEEDS = Interval(0, MAX_SEED, True, True, f"[0, {MAX_SEED}]")

#: every key, by section and name, in the order of a configuration file
SCHEMA: dict[str, dict[str, Key]] = {section: {k.name: k for k in keys} for section, keys in {
    "packing": (
        _key("packing", "file", "path", f"packing file, by extension: {describe_extensions(last_frame=True)}; "
             "relative to the configuration file; or give preset", None),
        _key("packing", "preset", "choice", "generate this packing of Table 1 instead of reading a file", None,
             choices=("A", "B", "C")),
        Key("packing", "seed", "integer", "random seed of a generated packing (NumPy default_rng); only with "
            "preset", 0, _SEEDS, "dimensionless"),
    ),
    "law": (
        _key("law", "name", "choice", "contact law", choices=tuple(LAWS)),
        _key("law", "kn", "number", "normal contact stiffness k_n (Table 2)", range="(0, inf)", unit=_LAW_UNIT,
             law="bonded"),
        _key("law", "ks", "number", "tangential contact stiffness k_s (Table 2)", range="(0, inf)", unit=_LAW_UNIT,
             law="bonded"),
        _key("law", "shear_modulus", "number", "particle shear modulus G", range="(0, inf)", unit="Pa",
             law="hertz-mindlin"),
        _key("law", "poisson_ratio", "number", "particle Poisson ratio nu", range="[0, 0.5)", unit="dimensionless",
             law="hertz-mindlin"),
        _key("law", "friction_angle", "number", "inter-particle friction angle phi_mu (0: frictionless)",
             range="[0, 90)", unit="degrees", law="hertz-mindlin"),
        _key("law", "tangential", "choice", "tangential stiffness: the paper's Mindlin-Deresiewicz reduction "
             "(Eqs. 25, 29), or no-slip C2 k_n up to the Coulomb limit (as YADE, LIGGGHTS and LAMMPS)",
             "mindlin-deresiewicz", choices=TANGENTIAL_VARIANTS, law="hertz-mindlin"),
    ),
    "rotational": (
        _key("rotational", "rolling", "number", "rolling spring G_r of the contact couples (Eqs. 5-6); 0: off",
             0.0, "[0, inf)", "N m/rad; 2D: N m/rad per metre of thickness"),
        _key("rotational", "torsional", "number", "torsional spring G_n (3D only); 0: off", 0.0, "[0, inf)",
             "N m/rad"),
    ),
    "loading": tuple(LOADING_KEYS.values()),
    "solver": (
        _key("solver", "methods", "methods", "the methods to run, in this order (particle, pair: the kinematic "
             "hypotheses of docs/hypotheses.md)", ("simulation", "uniform-strain"),
             choices=PATH_METHODS),
        _key("solver", "tolerance", "number", "equilibrium tolerance: unbalanced force relative to the mean "
             "contact force (at least 1e-12: the relative residual cannot go below round-off)", 1e-6,
             "[1e-12, 1e-1]", "dimensionless"),
        _key("solver", "max_iterations", "integer", "Newton iterations of an increment before its step is halved",
             30, "[1, inf)", "iterations"),
        _key("solver", "engine", "choice", "engine of the simulation method: newton (exact equilibrium, the "
             "reference) or relaxation (matrix-free damped dynamics, for long frictional paths on large "
             "packings); uniform strain, particle and pair are solved exactly either way", "newton",
             choices=ENGINES),
        _key("solver", "tolerance_relaxation", "number", "relaxation engine: largest unbalanced-force ratio "
             "(mean unbalanced force / mean contact force) and relative stress error of a recorded state",
             1e-4, "[1e-8, 1e-2]", "dimensionless",
             note="beyond 1e-2 a recorded state is not a static one: its unbalanced forces are more than a "
                  "percent of the contact forces"),
        _key("solver", "inertial_number", "number", "relaxation engine: inertial number of the loading "
             "(quasi-static at most 1e-3; beyond, the path is a dense flow, not a quasi-static one)",
             INERTIAL_NUMBER, "[1e-7, 1e-3]", "dimensionless",
             note="beyond 1e-3 the grains' inertia shapes the path: a dynamic test, not the quasi-static one"),
        _key("solver", "polish", "boolean", "relaxation engine: finish every recorded state by Newton to "
             "solver.tolerance", False),
        _key("solver", "threads", "integer", "relaxation engine: threads of its compiled loops (absent: every "
             "usable core; a packing of fewer than 2000 pairs per thread runs on fewer). The results are the "
             "same bits on any count, so a resume may change it", None, "[1, inf)", "threads"),
    ),
    "output": (
        _key("output", "folder", "path", "folder the run is written to, relative to the configuration file"),
        _key("output", "vtk", "boolean", "also write the ParaView series (granmech.io.vtk)", False),
        _key("output", "checkpoint_every", "integer", "keep every this-many-th increment file (the others are "
             "recomputed from the checkpoint before them on demand)", 25, "[1, inf)", "increments"),
    ),
}.items()}



def _table(raw: dict, section: str, origin: str) -> dict:
    value = raw.get(section, {})
    if not isinstance(value, dict):
        raise _bad(section, f"must be a table ([{section}]), got {show_value(value)}", origin)
    for name in value:
        if name not in SCHEMA[section]:
            fix = suggest_name(name, SCHEMA[section])
            owners = [other for other, keys in SCHEMA.items() if name in keys]
            if owners and not closest_name(name, SCHEMA[section]):
                fix = f"{_name(name)} is a key of [{owners[0]}]"
            raise _bad(f"{section}.{_name(name)}", f"unknown key in [{section}]; {fix}", origin)
    return value


def _resolve(table: dict, keys, origin: str) -> dict:
    """Given values checked, absent ones defaulted (``REQUIRED`` ones refused)."""
    out = {}
    for key in keys:
        if key.name in table:
            out[key.name] = check_value(key, table[key.name], origin)
        elif key.default is REQUIRED:
            raise _missing(key, origin)
        else:
            out[key.name] = key.default
    return out


# ---------------------------------------------------------------- the configuration
@dataclass(frozen=True)
class RunConfig:
    """A checked run configuration (see :func:`config_from_dict`).

    Attributes
    ----------
    packing_file, preset, seed
        ``[packing]``: the file (resolved against the configuration file's folder) or
        the preset, and the seed.
    law_name, law_parameters
        ``[law]``: ``name`` and the law's parameters (floats, SI units).
    path : CompressionPath
        ``[loading]``.
    methods, tolerance, max_iterations, engine, tolerance_relaxation, inertial_number, polish, threads
        ``[solver]`` (``threads`` is not compared, nor written to a run's config.json: the
        results do not depend on it).
    folder, vtk, checkpoint_every
        ``[output]`` (``folder`` resolved against the configuration file's folder).
    rotational : RotationalSprings
        ``[rotational]``.
    source : dict
        The configuration as given (not compared: two that resolve alike are equal).
    """

    packing_file: str | None
    preset: str | None
    seed: int
    law_name: str
    law_parameters: dict
    path: CompressionPath
    methods: tuple
    tolerance: float
    max_iterations: int
    folder: str
    vtk: bool
    source: dict = field(default_factory=dict, compare=False)
    rotational: RotationalSprings | None = None
    checkpoint_every: int = 25
    engine: str = "newton"
    tolerance_relaxation: float = 1e-4
    inertial_number: float = INERTIAL_NUMBER
    polish: bool = False
    threads: int | None = field(default=None, compare=False)


def config_from_dict(raw: dict, base: str = ".") -> RunConfig:
    """Check a configuration given as a dict of sections and resolve its defaults.

    Parameters
    ----------
    raw : dict
        ``{section: {key: value}}``, as :mod:`tomllib` reads a configuration file.
    base : str
        Folder that ``packing.file`` and ``output.folder`` are relative to.

    Raises
    ------
    GranmechError
        For the first problem found, one line naming the key (see the module docstring).
    """
    origin = "config: "
    if not isinstance(raw, dict):
        raise GranmechError(f"config: must be a table of sections ({', '.join(SCHEMA)}), got {show_value(raw)}")
    for section in raw:
        if section not in SCHEMA:
            owners = [s for s, keys in SCHEMA.items() if section in keys]
            fix = f"a key of [{owners[0]}], not a section" if owners else suggest_name(section, SCHEMA)
            raise _bad(_name(section), f"unknown section; {fix}")
    tables = {section: _table(raw, section, origin) for section in SCHEMA}

    pack = tables["packing"]
    if ("file" in pack) == ("preset" in pack):
        raise _bad("packing", "give exactly one of packing.file (a packing file) or packing.preset "
                   f"({_quoted(SCHEMA['packing']['preset'].choices)})")
    if "file" in pack and "seed" in pack:
        raise _bad("packing.seed", "only with packing.preset (a file is not generated); drop it")
    packing = _resolve(pack, SCHEMA["packing"].values(), origin)
    packing_file = None
    if packing["file"] is not None:
        packing_file = os.path.join(base, packing["file"])
        if not os.path.isfile(packing_file):
            reason = "is a directory, not a packing file" if os.path.isdir(packing_file) else "no such file"
            raise _bad("packing.file", f"{reason}: {show_value(packing_file)}")

    law_table = tables["law"]
    name = check_value(SCHEMA["law"]["name"], law_table["name"]) if "name" in law_table else None
    if name is None:
        raise _missing(SCHEMA["law"]["name"])
    own = [k for k in SCHEMA["law"].values() if k.law == name]
    for key_name in law_table:
        key = SCHEMA["law"][key_name]
        if key.law is not None and key.law != name:
            raise _bad(key.path, f"not a parameter of the {name} law (its parameters: "
                       f"{', '.join(k.name for k in own)})")
    law_parameters = _resolve(law_table, own, origin)
    try:
        make_law(name, **law_parameters)
    except GranmechError as exc:  # the law's own checks (the schema should have caught it)
        raise _bad("law", str(exc)) from None

    rotational = _resolve(tables["rotational"], SCHEMA["rotational"].values(), origin)
    springs = RotationalSprings(rotational["torsional"], rotational["rolling"])

    load_table = tables["loading"]
    for key in SCHEMA["loading"].values():
        if key.default is REQUIRED and key.name not in load_table:
            raise _missing(key, origin)
    values = {k.name: load_table.get(k.name, k.default) for k in SCHEMA["loading"].values()}
    path = CompressionPath(**check_loading(values, origin))

    solver = _resolve(tables["solver"], SCHEMA["solver"].values(), origin)
    output = _resolve(tables["output"], SCHEMA["output"].values(), origin)
    return RunConfig(packing_file, packing["preset"], packing["seed"], name, law_parameters, path,
                     tuple(solver["methods"]), solver["tolerance"], solver["max_iterations"],
                     os.path.join(base, output["folder"]), output["vtk"], raw, springs, output["checkpoint_every"],
                     solver["engine"], solver["tolerance_relaxation"], solver["inertial_number"], solver["polish"],
                     solver["threads"])


def _shown_path(path: str) -> str:
    return path if path.isprintable() else show_value(path)


def load_config(path: str) -> RunConfig:
    """Read and check a run configuration file (TOML, UTF-8).

    Paths in it are relative to the file's folder.

    Raises
    ------
    GranmechError
        One line: a missing, unreadable or non-TOML file, or the first problem of its
        content (see :func:`config_from_dict`).
    """
    path = os.fspath(path)
    shown = _shown_path(path)
    if not os.path.exists(path):
        raise GranmechError(f"config: no such file: {shown}")
    if os.path.isdir(path):
        raise GranmechError(f"config: {shown} is a directory, not a configuration file")
    raw = read_toml(path, "config: ", shown)
    return config_from_dict(raw, os.path.dirname(os.path.abspath(path)))


def read_toml(path, prefix: str, shown: str) -> dict:
    """The table of a TOML file (a leading BOM allowed); every failure is one
    :class:`GranmechError` line, ``prefix`` first, naming the file as ``shown``."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise GranmechError(f"{prefix}cannot read {shown} ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GranmechError(f"{prefix}{shown} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                            f"{exc.start}); a TOML file is UTF-8") from None
    try:
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise GranmechError(f"{prefix}{shown} is not valid TOML ({' '.join(str(exc).split())})") from None
    except (ValueError, RecursionError) as exc:  # e.g. an integer of more than 4300 digits
        raise GranmechError(f"{prefix}{shown} cannot be read as TOML ({' '.join(str(exc).split())[:200]})") from None


# ---------------------------------------------------------------- output
def canonical(config: RunConfig) -> dict:
    """The fully resolved configuration, in the sections of the TOML file.

    Every key has its value, defaults included; ``packing.file`` and ``output.folder``
    are as given (relative to the configuration file).  JSON-able, except that a
    disabled stop criterion is the float ``inf``, which :func:`json.dump` writes as
    ``Infinity`` (and :func:`json.load` reads back).  ``config_from_dict(canonical(c),
    base)`` equals ``c`` for the ``base`` ``c`` was read with.
    """
    src = config.source if isinstance(config.source, dict) else {}

    def given(section: str, name: str, resolved):
        table = src.get(section)
        return table[name] if isinstance(table, dict) and isinstance(table.get(name), str) else resolved

    if config.packing_file is not None:  # (a seed only with a preset: a file is not generated)
        packing = {"file": given("packing", "file", config.packing_file)}
    else:
        packing = {"preset": config.preset, "seed": int(config.seed)}
    law = {"name": config.law_name}
    law.update({k.name: (str if k.kind == "choice" else float)(config.law_parameters[k.name])
                for k in SCHEMA["law"].values() if k.law == config.law_name and k.name in config.law_parameters})
    springs = config.rotational or RotationalSprings()
    kinds = {k.name: k.kind for k in SCHEMA["loading"].values()}
    convert = {"number": float, "integer": int, "boolean": bool, "choice": str}
    loading = {name: convert[kind](getattr(config.path, name)) for name, kind in kinds.items()}
    return {
        "packing": packing,
        "law": law,
        "rotational": {"rolling": float(springs.rolling), "torsional": float(springs.torsional)},
        "loading": loading,
        "solver": {"methods": list(config.methods), "tolerance": float(config.tolerance),
                   "max_iterations": int(config.max_iterations), "engine": str(config.engine),
                   "tolerance_relaxation": float(config.tolerance_relaxation),
                   "inertial_number": float(config.inertial_number), "polish": bool(config.polish)},
        "output": {"folder": given("output", "folder", config.folder), "vtk": bool(config.vtk),
                   "checkpoint_every": int(config.checkpoint_every)},
    }


def make_run_solver(solver: dict, law, method: str, rotational=None, threads: int | None = None):
    """The increment solver of ``method`` from a ``[solver]`` section: the one builder of
    a run's solver, for a run (:func:`canonical`'s section of its RunConfig) and for the
    replay of a run folder (its ``config.json``).  Absent keys take the schema's
    defaults; ``threads`` is not a key of the section (the results do not depend on it).
    """
    value = {name: solver.get(name, key.default) for name, key in SCHEMA["solver"].items() if name != "methods"}
    return make_solver(law, method, str(value["engine"]), float(value["tolerance"]), int(value["max_iterations"]),
                       rotational, float(value["tolerance_relaxation"]), float(value["inertial_number"]),
                       bool(value["polish"]), threads)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def describe_schema() -> str:
    """Every key as a row of a Markdown table: type, range, unit, default, description.

    The rules between keys follow the table.
    """
    kind_names = {"number": "number", "integer": "integer", "boolean": "boolean", "choice": "string",
                  "path": "string", "methods": "list of strings"}
    rows = ["| key | type | range | unit | default | description |", "|---|---|---|---|---|---|"]
    for keys in SCHEMA.values():
        for key in keys.values():
            if key.kind in ("choice", "methods"):
                allowed = _quoted(key.choices)
            elif key.range is not None:
                allowed = str(key.range)
            elif key.kind == "boolean":
                allowed = "true, false"
            else:
                allowed = "non-empty"
            if key.default is REQUIRED:
                default = "required" + (f" ({key.law})" if key.law else "")
            elif key.default is None:
                default = "—"
            elif isinstance(key.default, tuple):
                default = show_value(list(key.default))
            else:
                default = show_value(key.default)
            doc = (f"({key.law} law) " if key.law else "") + key.doc
            rows.append("| " + " | ".join(_cell(c) for c in (
                f"`{key.path}`", kind_names[key.kind], allowed, key.unit or "—", default, doc)) + " |")
    rules = [
        "",
        "Rules between keys:",
        "",
        "- `[packing]`: exactly one of `file` and `preset`; `seed` only with `preset` (a file is not "
        "generated).",
        '- `loading.continue_post_peak = true` only with `control = "stress"` (strain control follows the '
        "post-peak response already).",
        "- `[law]`: the parameters of the law `name` chooses, all of them and no other.",
        '- `loading.increment`: with `control = "stress"` a stress (Pa) at most `loading.confinement`; '
        'with `control = "strain"` a strain at most 1e-2; `allow_large_increment = true` lifts either limit.',
        "- `loading.max_stress_ratio`, `loading.max_axial_strain`: `inf` (TOML `inf`) turns the criterion "
        "off; `loading.max_increments` always bounds a path.",
        f"- A resumed run may change only {', '.join(f'`{k}`' for k in STOP_KEYS)}.",
        "- Integers are TOML integers (`3`, not `3.0`); booleans are never numbers.",
    ]
    return "\n".join(rows + rules) + "\n"


__all__ = ["RunConfig", "load_config", "config_from_dict", "canonical", "describe_schema", "make_run_solver",
           "STOP_KEYS", "SCHEMA"]
