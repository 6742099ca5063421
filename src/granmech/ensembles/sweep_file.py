"""The sweep file (``granmech sweep SWEEP.toml``): its schema (the key tables, declared
once: :data:`BASE_KEYS`, :data:`OUTPUT_KEYS`), the checks of every key with a one-line
message, and :func:`load_sweep` / :func:`sweep_from_dict`, which resolve every case's full
configuration (a JSON-able dict) before anything runs.  The format is described in
``docs/sweep.md``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import numbers
import os
from dataclasses import dataclass, field, replace

from ..runs.config import canonical, config_from_dict, read_toml
from ..runs.config import SCHEMA as RUN_SCHEMA
from ..runs.schema import REQUIRED, Interval, Key, closest_name, show_value, suggest_name, check_value
from ..contacts import DEFAULT_CONTACT_TOLERANCE
from ..errors import GranmechError
from ..generation.compaction import MAX_SEED
from ..io import describe_extensions
from ..laws import TORSION_IN_2D
from ..hypotheses.registry import METHODS, estimate_moduli
from ..hypotheses.registry import SPRING_METHODS as ACTING


ORIGIN = "sweep: "


def _estimate(method: str):
    """The sweep's call of one method of :mod:`granmech.hypotheses.registry`."""

    def moduli(packing, contacts, state, law, options: dict):
        from ..laws import RotationalSprings

        springs = RotationalSprings(options["torsional"], options["rolling"])
        return estimate_moduli(packing, contacts, state, law, method,
                               rotational=springs if method in SPRING_METHODS else None,
                               geometric=bool(options["geometric"]) and method == "simulation")

    return moduli


#: The moduli methods of a sweep: name -> ``fn(packing, contacts, state, law, options)``
#: returning a :class:`~granmech.mechanics.moduli.ModuliResult` (``options``:
#: the case's ``rolling``, ``torsional``, ``geometric``): the hypotheses of
#: :data:`granmech.hypotheses.registry.METHODS`.
MODULI_METHODS = {m: _estimate(m) for m in METHODS}

#: the methods the rotational springs act in, in the registry's order
SPRING_METHODS = tuple(m for m in METHODS if m in ACTING)

#: the moduli of every method's columns ``<method>:<modulus>`` (2D and 3D): the
#: engineering moduli of :func:`~granmech.mechanics.moduli.engineering_moduli`, the
#: Voigt-average bulk and shear moduli K, G (Pa) and their ratio G/K
MODULI = ("E_xx", "E_yy", "E_zz", "G_yz", "G_zx", "G_xy", "nu_xy", "nu_xz", "nu_yx", "nu_yz", "nu_zx", "nu_zy",
          "K", "G", "G/K")

#: the Table 1 columns (:func:`granmech.study.report_info.packing_info`)
TABLE1 = ("n_particles", "dim", "periodic", "n_contacts", "n_contact_pairs", "coordination_number",
          "mechanical_coordination_number", "area_or_volume", "void_ratio", "rattlers", "mean_stress")

#: the columns of a loading path, ``run:<method>:<quantity>``
RUN_QUANTITIES = ("peak_stress_ratio", "peak_axial_strain", "increments", "status")


def _key(section: str, name: str, kind: str, doc: str, default: object = REQUIRED, range: str | None = None,
         unit: str = "", choices: tuple = (), law: str | None = None) -> Key:
    return Key(section, name, kind, doc, default, Interval.parse(range) if range else None, unit, tuple(choices),
               law)


_SEEDS = Interval(0, MAX_SEED, True, True, f"[0, {MAX_SEED}]")

_LAW_UNIT = "N/m; 2D: N/m per metre of thickness"

#: The keys of ``[base]`` (and of ``[grid]``, as lists): the options of ``granmech pack``,
#: of ``granmech moduli`` and the methods.  ``None`` defaults come from the preset, the
#: packing file or the law.
BASE_KEYS: dict[str, Key] = {k.name: k for k in (
    _key("base", "preset", "choice", "start from the paper's packing A, B or C (Table 1); the keys given "
         "override it", None, choices=("A", "B", "C")),
    _key("base", "packing", "path", f"read this packing file (by extension: {describe_extensions(last_frame=True)}) "
         "instead of generating one; relative to the sweep file", None),
    Key("base", "dim", "integer", "2 (disks) or 3 (spheres)", None, Interval.parse("[2, 3]"), "dimensions"),
    _key("base", "n", "integer", "number of particles", None, "[2, inf)", "particles"),
    Key("base", "diameter", "number", "diameter of the (large) particles", None, Interval(1e-9, 10.0, True, True,
        "[1e-09, 10]"), "m"),
    _key("base", "pressure", "number", "confining stress the packing is generated at", None, "(0, inf)", "Pa"),
    _key("base", "size_ratio", "number", "small/large diameter ratio of two sizes (default: the preset's, or 1)",
         None, "(0, 1]", "dimensionless"),
    _key("base", "small_fraction", "number", "number fraction of small particles (default: the preset's, or 0)",
         None, "[0, 1]", "dimensionless"),
    _key("base", "polydispersity", "number", "relative standard deviation of a uniform spread of the diameters "
         "(default: the preset's, or 0)", None, "[0, 0.5)", "dimensionless"),
    _key("base", "protocol", "choice", "generation: frictionless FIRE compaction, or compaction with the law's "
         "friction (default: the preset's, else frictionless)", None, choices=("frictionless", "frictional")),
    _key("base", "law", "choice", "contact law (default: the packing file's, else hertz-mindlin)", None,
         choices=("bonded", "hertz-mindlin")),
    _key("base", "kn", "number", "normal contact stiffness k_n", None, "(0, inf)", _LAW_UNIT, law="bonded"),
    _key("base", "ks", "number", "tangential contact stiffness k_s", None, "(0, inf)", _LAW_UNIT, law="bonded"),
    _key("base", "shear_modulus", "number", "particle shear modulus G", None, "(0, inf)", "Pa", law="hertz-mindlin"),
    _key("base", "poisson_ratio", "number", "particle Poisson ratio nu", None, "[0, 0.5)", "dimensionless",
         law="hertz-mindlin"),
    _key("base", "friction_angle", "number", "inter-particle friction angle (0: frictionless)", None, "[0, 90)",
         "degrees", law="hertz-mindlin"),
    _key("base", "tangential", "choice", "tangential stiffness variant", "mindlin-deresiewicz",
         choices=RUN_SCHEMA["law"]["tangential"].choices, law="hertz-mindlin"),
    _key("base", "contact_tolerance", "number", "relative gap below which two particles of a packing file touch",
         DEFAULT_CONTACT_TOLERANCE, "[0, 1e-2]", "dimensionless"),
    _key("base", "rolling", "number", "rolling spring G_r of the simulation method (Eqs. 5-6)", 0.0, "[0, inf)",
         "N m/rad; 2D: per metre"),
    _key("base", "torsional", "number", "torsional spring G_n of the simulation method (3D only)", 0.0, "[0, inf)",
         "N m/rad"),
    _key("base", "geometric", "boolean", "simulation method: add the geometric stiffness of the contact forces",
         False),
    _key("base", "methods", "methods", "the moduli methods, one column per method and modulus",
         ("uniform-strain", "simulation"), choices=tuple(MODULI_METHODS)),
    Key("base", "seed", "integer", "random seed of the generation when [grid] has no seeds", 0, _SEEDS,
        "dimensionless"),
)}

#: keys that describe a generation (refused with a packing file)
GENERATION_KEYS = ("preset", "dim", "n", "diameter", "pressure", "size_ratio", "small_fraction", "polydispersity",
                   "protocol", "seed")

#: [base] keys that are not grid keys (the methods make columns; seeds are [grid] seeds)
_NOT_SWEPT = ("methods", "seed")

#: the sections of [base.run]: a run configuration's, less those the case supplies
RUN_SECTIONS = ("loading", "solver", "rotational")

_CASE_SECTIONS = {"packing": "the case's packing", "law": "the case's law ([base] law keys)",
                  "output": "the case's (the run is summarised into its row)"}

_SEEDS_KEY = Key("grid", "seeds", "integer", "random seeds of the generation, one case each", REQUIRED, _SEEDS,
                 "dimensionless")

OUTPUT_KEYS: dict[str, Key] = {k.name: k for k in (
    _key("output", "folder", "path", "folder the sweep is written to, relative to the sweep file"),
    _key("output", "plot", "measures", "the columns to plot, one figure each (a list of columns: one figure "
         "with all of them), e.g. [\"uniform-strain:K\", \"simulation:G\"]", ()),
    _key("output", "x", "grid key", "the grid key on the x axis (default: the only grid key besides seeds)",
         None),
    _key("output", "log_x", "boolean", "logarithmic x axis", False),
    _key("output", "log_y", "boolean", "logarithmic y axis", False),
    _key("output", "fit", "boolean", "fit a power law y = a x^b to every plotted column (log-log least squares "
         "over all cases) and write fits.csv, fits.json", False),
    _key("output", "reference_exponent", "number", "draw a reference power law x^e through each figure's "
         "first point", None, "(-inf, inf)", "dimensionless"),
    _key("output", "reference_label", "label", "legend label of the reference power law", None),
)}


def _bad(where: str, problem: str) -> GranmechError:
    return GranmechError(f"{ORIGIN}{where}: {problem}")


def _unknown(section: str, name: str, vocabulary) -> GranmechError:
    return _bad(f"{section}.{name}", f"unknown key in [{section}]; {suggest_name(name, vocabulary)}")


def _expected_measure() -> str:
    return ("a column of results.csv: <method>:<modulus> (e.g. \"simulation:G\"), a Table 1 column "
            "(e.g. \"coordination_number\") or run:<method>:<quantity>")


@dataclass(frozen=True)
class Case:
    """One case of a sweep.

    Attributes
    ----------
    id : str
        Its name: a digest of its coordinates (the file ``cases/<id>.json``).
    coordinates : dict
        Its grid values (``seed`` included when generated), as results.csv's columns.
    config : dict
        Its full configuration (JSON-able): what a resume compares.
    task : dict
        What :func:`run_case` receives: ``config`` and the packing file's absolute path.
    """

    id: str
    coordinates: dict
    config: dict
    task: dict


@dataclass(frozen=True)
class Sweep:
    """A checked sweep: every case resolved, and the output settings.

    Attributes
    ----------
    cases : tuple of Case
        In grid order (the product of the grid's lists in file order, seeds innermost).
    grid_keys : tuple of str
        The swept keys besides the seeds (``run.<section>.<name>`` for a run's keys).
    seeded : bool
        Whether the cases are generated (they have a ``seed`` column).
    folder : str
        ``output.folder``, resolved against the sweep file's folder.
    plots : tuple of tuple of str
        The figures: the columns of each.
    x : str or None
        The grid key on the x axis.
    log_x, log_y, fit : bool
    reference_exponent : float or None
    reference_label : str or None
    source : dict
        The sweep file as read.
    """

    cases: tuple
    grid_keys: tuple
    seeded: bool
    folder: str
    plots: tuple = ()
    x: str | None = None
    log_x: bool = False
    log_y: bool = False
    fit: bool = False
    reference_exponent: float | None = None
    reference_label: str | None = None
    source: dict = field(default_factory=dict, compare=False)


def load_sweep(path: str) -> Sweep:
    """Read and check a sweep file (TOML, UTF-8); paths in it are relative to its folder.

    Raises
    ------
    GranmechError
        One line: a missing, unreadable or non-TOML file, or the first problem of its
        content (see :func:`sweep_from_dict`).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise GranmechError(f"{ORIGIN}no such file: {path}" if not os.path.exists(path)
                            else f"{ORIGIN}{path} is not a regular file; give a TOML sweep file")
    raw = read_toml(path, ORIGIN, path)
    return sweep_from_dict(raw, os.path.dirname(os.path.abspath(path)))


def _flat(table: dict, prefix: str = "") -> dict:
    """Nested tables as dotted keys (``run = {loading = {increment = [...]}}``)."""
    out = {}
    for name, value in table.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = value
    return out


def _grid_key(name: str, has_run: bool) -> Key:
    """The key a [grid] list's values are checked against."""
    if name == "seeds":
        return _SEEDS_KEY
    if name in BASE_KEYS and name not in _NOT_SWEPT:
        return replace(BASE_KEYS[name], section="grid")
    parts = name.split(".")
    if parts[0] == "run" and len(parts) == 3 and parts[1] in RUN_SECTIONS and parts[2] in RUN_SCHEMA[parts[1]]:
        if not has_run:
            raise _bad(f"grid.{name}", "sweeps a loading path's key, but [base.run] gives no loading path")
        return replace(RUN_SCHEMA[parts[1]][parts[2]], section=f"grid.run.{parts[1]}")
    if name in _NOT_SWEPT:
        why = "the methods are columns of every case" if name == "methods" else "give the seeds as grid.seeds"
        raise _bad(f"grid.{name}", f"cannot be swept: {why}")
    if parts[0] == "run" and len(parts) == 3 and parts[1] in RUN_SECTIONS:
        raise _bad(f"grid.{name}", f"unknown key of a run's [{parts[1]}]; "
                   f"{suggest_name(parts[2], RUN_SCHEMA[parts[1]])}")
    vocabulary = ["seeds", *(k for k in BASE_KEYS if k not in _NOT_SWEPT)]
    hint = suggest_name(name, vocabulary) if closest_name(name, vocabulary) else (
        f"a grid key is seeds, a key of [base] ({', '.join(vocabulary[1:])}) or run.<section>.<key> of the "
        "loading path")
    raise _bad(f"grid.{name}", f"not a key of [base]'s vocabulary; {hint}")


def _check_grid(raw_grid: object, base: dict, run_table: dict | None) -> dict:
    """{name: tuple of checked values} of [grid], in file order."""
    has_run = run_table is not None
    if raw_grid is None:
        return {}
    if not isinstance(raw_grid, dict):
        raise _bad("grid", f"must be a table ([grid]) of lists, got {show_value(raw_grid)}")
    grid = {}
    for name, values in _flat(raw_grid).items():
        key = _grid_key(name, has_run)
        if not isinstance(values, list):
            raise _bad(f"grid.{name}", f"must be a list of values (one case each), got {show_value(values)}; "
                       f"a single value belongs in [base]")
        if not values:
            raise _bad(f"grid.{name}", "is an empty list: the sweep would have no case; give at least one value")
        checked = tuple(check_value(key, v, ORIGIN) for v in values)
        twice = next((v for k, v in enumerate(checked) if v in checked[:k]), None)
        if twice is not None:
            raise _bad(f"grid.{name}", f"gives {show_value(twice)} twice")
        if name in base:
            raise _bad(f"base.{name}", "is swept in [grid] too; drop it from [base]")
        if name.startswith("run.") and name.split(".")[2] in (run_table.get(name.split(".")[1]) or {}):
            raise _bad(f"base.{name}", "is swept in [grid] too; drop it from [base.run]")
        if name == "seeds" and "seed" in base:
            raise _bad("base.seed", "the grid gives seeds; drop base.seed")
        grid[name] = checked
    return grid


def sweep_from_dict(raw: dict, base_dir: str = ".") -> Sweep:
    """Check a sweep given as a dict (as :mod:`tomllib` reads it) and resolve its cases.

    Parameters
    ----------
    raw : dict
        ``{"base": {...}, "grid": {...}, "output": {...}}``.
    base_dir : str
        Folder that ``base.packing`` and ``output.folder`` are relative to.

    Raises
    ------
    GranmechError
        For the first problem found, one line naming the key: an unknown section or
        key, a value out of its range, an empty grid list, a grid key that is not in
        [base]'s vocabulary, keys that contradict each other, a loading path the run
        configuration refuses.
    """
    if not isinstance(raw, dict):
        raise GranmechError(f"{ORIGIN}must be a table of sections (base, grid, output), got {show_value(raw)}")
    for section in raw:
        if section not in ("base", "grid", "output"):
            raise _bad(str(section), f"unknown section; {suggest_name(section, ('base', 'grid', 'output'))}")
    raw_base = raw.get("base", {})
    if not isinstance(raw_base, dict):
        raise _bad("base", f"must be a table ([base]), got {show_value(raw_base)}")
    run_table = raw_base.get("run")
    base = {}
    for name, value in raw_base.items():
        if name == "run":
            continue
        if name not in BASE_KEYS:
            raise _unknown("base", name, [*BASE_KEYS, "run"])
        base[name] = check_value(BASE_KEYS[name], value, ORIGIN)
    if run_table is not None:
        _check_run_table(run_table)
    grid = _check_grid(raw.get("grid"), base, run_table)
    output = _check_output(raw.get("output"))

    seeds = grid.pop("seeds", None)
    grid_keys = tuple(grid)
    files = {}
    cases = []
    for point in itertools.product(*grid.values()):
        values = dict(zip(grid_keys, point))
        given = {**base, **{k: v for k, v in values.items() if not k.startswith("run.")}}
        generated = "packing" not in given
        if not generated and seeds is not None:
            raise _bad("grid.seeds", "a packing file is read, not generated: drop the seeds")
        for seed in (seeds or (base.get("seed", 0),)) if generated else (None,):
            config, path = _case_config(given, values, seed, run_table, base_dir, files)
            coordinates = {**values, **({"seed": seed} if generated else {})}
            digest = hashlib.sha256(json.dumps(coordinates, sort_keys=True).encode()).hexdigest()[:16]
            cases.append(Case(f"case-{digest}", coordinates, config, {"config": config, "packing_path": path}))
    plots, x = _check_plots(output, grid, cases)
    return Sweep(tuple(cases), grid_keys, any("seed" in c.coordinates for c in cases),
                 os.path.join(base_dir, output["folder"]), plots, x, output["log_x"], output["log_y"], output["fit"],
                 output["reference_exponent"], output["reference_label"], raw)


def _check_run_table(run_table: object) -> None:
    if not isinstance(run_table, dict):
        raise _bad("base.run", f"must be a table ([base.run]) of a run configuration's sections, "
                   f"got {show_value(run_table)}")
    for section in run_table:
        if section in _CASE_SECTIONS:
            raise _bad(f"base.run.{section}", f"is {_CASE_SECTIONS[section]}; drop it")
        if section not in RUN_SECTIONS:
            raise _bad(f"base.run.{section}", f"unknown section of a loading path; "
                       f"{suggest_name(section, RUN_SECTIONS)}")
        if not isinstance(run_table[section], dict):
            raise _bad(f"base.run.{section}", f"must be a table ([base.run.{section}]), got "
                       f"{show_value(run_table[section])}")


def _check_output(raw_output: object) -> dict:
    if raw_output is None:
        raise _bad("output", "missing; give [output] folder = \"...\" (where the sweep is written)")
    if not isinstance(raw_output, dict):
        raise _bad("output", f"must be a table ([output]), got {show_value(raw_output)}")
    out = {}
    for name in raw_output:
        if name not in OUTPUT_KEYS:
            raise _unknown("output", name, OUTPUT_KEYS)
    for name, key in OUTPUT_KEYS.items():
        if name not in raw_output:
            if key.default is REQUIRED:
                raise _bad(key.path, f"missing; give a non-empty string: {key.doc}")
            out[name] = key.default
        elif key.kind == "measures":
            out[name] = _measures(raw_output[name])
        elif key.kind in ("grid key", "label"):
            value = raw_output[name]
            if not (isinstance(value, str) and value.strip()):
                raise _bad(key.path, f"must be a non-empty string, got {show_value(value)}")
            out[name] = value
        else:
            out[name] = check_value(key, raw_output[name], ORIGIN)
    return out


def _measures(value: object) -> tuple:
    """``output.plot``: a list of columns or of lists of columns -> tuple of tuples."""
    if not isinstance(value, list) or not value:
        raise _bad("output.plot", f"must be a non-empty list of columns (or of lists of columns, one figure each), "
                   f"got {show_value(value)}")
    figures = []
    for entry in value:
        names = entry if isinstance(entry, list) else [entry]
        if not names or not all(isinstance(n, str) and n for n in names):
            raise _bad("output.plot", f"each entry must be a column name or a non-empty list of them, "
                       f"got {show_value(entry)}")
        figures.append(tuple(names))
    return tuple(figures)


def _measure_vocabulary(cases) -> set:
    names = set(TABLE1) | {"wall_s"}
    for case in cases:
        names |= {f"{m}:{q}" for m in case.config["methods"] for q in MODULI}
        if case.config["run"] is not None:
            names |= {f"run:{m}:{q}" for m in case.config["run"]["solver"]["methods"] for q in RUN_QUANTITIES}
    return names


def _check_plots(output: dict, grid: dict, cases) -> tuple:
    plots = output["plot"]
    known = _measure_vocabulary(cases)
    for figure in plots:
        for name in figure:
            if name not in known:
                close = closest_name(name, sorted(known))
                hint = f"did you mean {json.dumps(close)}?" if close else f"give {_expected_measure()}"
                raise _bad("output.plot", f"{json.dumps(name)} is not a column of this sweep; {hint}")
            if name.endswith(":status") or name == "periodic":
                raise _bad("output.plot", f"{json.dumps(name)} is not a number")
    x = output["x"]
    swept = [k for k in grid if k != "seeds"]
    if x is not None and x not in swept:
        raise _bad("output.x", f"must be a swept grid key ({', '.join(swept) or 'the grid sweeps only seeds'}), "
                   f"got {show_value(x)}")
    if plots and x is None:
        if len(swept) != 1:
            raise _bad("output.x", "give the grid key to plot against: "
                       + (f"one of {', '.join(swept)}" if swept else "the grid sweeps no key besides seeds"))
        x = swept[0]
    power = [k for k in ("log_x", "fit", "reference_exponent") if output[k] not in (False, None)]
    if x is not None and power:
        bad = [v for v in grid[x] if not (isinstance(v, numbers.Real) and not isinstance(v, bool) and v > 0)]
        if bad:
            raise _bad(f"output.{power[0]}", f"needs positive numbers on the x axis; grid.{x} has {show_value(bad[0])}")
    if output["fit"] and not plots:
        raise _bad("output.fit", "fits the plotted columns: give output.plot")
    return plots, x


def _where(name: str, values: dict) -> str:
    return f"grid.{name} = {show_value(values[name])}" if name in values else f"base.{name}"


def _file_facts(path: str, files: dict) -> dict:
    """The digest, dimension and recorded law of a packing file (read once)."""
    if path not in files:
        from ..io import read_packing

        with open(path, "rb") as fh:
            digest = hashlib.sha256(fh.read()).hexdigest()
        pf = read_packing(path)
        law = pf.metadata.get("law") if isinstance(pf.metadata.get("law"), dict) else {}
        files[path] = {"sha256": digest, "dim": pf.packing.dim, "law": law}
    return files[path]


def _file_packing(given: dict, values: dict, base_dir: str, files: dict):
    """A case's packing read from base.packing: (its absolute path, dim, the packing
    entry of the configuration, the law's name, the law parameters the file records)."""
    extra = [k for k in GENERATION_KEYS if k in given]
    if extra:
        raise _bad(_where(extra[0], values), "a packing file is read, not generated: drop it, or drop "
                   "base.packing")
    path = os.path.join(base_dir, given["packing"])
    if not os.path.isfile(path):
        raise _bad(_where("packing", values), f"no such file: {path}")
    try:
        facts = _file_facts(path, files)
    except GranmechError as exc:
        raise _bad(_where("packing", values), str(exc)) from None
    dim = facts["dim"]
    packing = {"file": given["packing"], "sha256": facts["sha256"], "contact_tolerance": given.get(
        "contact_tolerance", DEFAULT_CONTACT_TOLERANCE)}
    law_name = given.get("law") or facts["law"].get("name") or "hertz-mindlin"
    stored = facts["law"].get("parameters") if facts["law"].get("name") == law_name else None
    defaults = stored if isinstance(stored, dict) else {}
    return path, dim, packing, law_name, defaults


def _generated_packing(given: dict, values: dict, seed):
    """A case's packing generated from the preset and the generation keys: (dim, the
    packing entry of the configuration, the law's name, the preset's law parameters)."""
    from ..generation.presets import get_preset

    if "contact_tolerance" in given:
        raise _bad(_where("contact_tolerance", values), "only with base.packing (a generated packing's "
                   "contacts are its own)")
    preset = get_preset(given["preset"]) if "preset" in given else None
    spec = {} if preset is None else preset.spec()
    spec.update({k: given[k] for k in GENERATION_KEYS if k in given and k not in ("preset", "seed")})
    for name in ("dim", "n", "diameter", "pressure"):
        if name not in spec:
            key = BASE_KEYS[name]
            raise _bad(key.path, f"missing; give {'an integer' if key.kind == 'integer' else 'a number'} in "
                       f"{key.range} ({key.unit}), or base.preset")
    spec.setdefault("size_ratio", 1.0)
    spec.setdefault("small_fraction", 0.0)
    spec.setdefault("polydispersity", 0.0)
    spec.setdefault("protocol", "frictionless")
    if "size_ratio" in given and spec["size_ratio"] != 1.0 and spec["small_fraction"] == 0.0:
        raise _bad(_where("size_ratio", values), "does nothing without small_fraction (the number fraction of "
                   "small particles)")
    if "small_fraction" in given and spec["small_fraction"] != 0.0 and spec["size_ratio"] == 1.0:
        raise _bad(_where("small_fraction", values), "does nothing without size_ratio (the small/large "
                   "diameter ratio): every particle would have the same size")
    dim = spec["dim"]
    packing = {"generate": {**spec, "initial_fraction": preset.initial_fraction if preset else None,
                            "seed": seed}}
    law_name = given.get("law") or "hertz-mindlin"
    defaults = preset.law_parameters(law_name) if preset else {}
    return dim, packing, law_name, defaults


def _case_config(given: dict, values: dict, seed, run_table, base_dir: str, files: dict) -> tuple[dict, str | None]:
    """The full configuration of one case (and its packing file's absolute path).

    ``given``: the [base] values with this grid point's over them; ``values``: the grid
    point (for the messages: a grid key is named with its value).
    """
    from ..laws import make_law

    if "packing" in given:
        path, dim, packing, law_name, defaults = _file_packing(given, values, base_dir, files)
    else:
        path = None
        dim, packing, law_name, defaults = _generated_packing(given, values, seed)
    own = [k for k in BASE_KEYS.values() if k.law == law_name]
    other = next((k for k in BASE_KEYS.values() if k.law not in (None, law_name) and k.name in given), None)
    if other is not None:
        raise _bad(_where(other.name, values), f"not a parameter of the {law_name} law (its parameters: "
                   f"{', '.join(k.name for k in own)})")
    parameters = {}
    for key in own:
        value = given.get(key.name, defaults.get(key.name, key.default))
        if value is None:
            raise _bad(key.path, f"missing; give a number in {key.range} ({key.unit}): the {law_name} law's "
                       f"{key.doc}")
        parameters[key.name] = value
    try:
        law = make_law(law_name, **parameters)
    except GranmechError as exc:
        raise _bad("base", str(exc)) from None
    if "generate" in packing:
        _check_generation(packing["generate"], law, values)

    methods = tuple(given.get("methods", BASE_KEYS["methods"].default))
    moduli = {"rolling": given.get("rolling", 0.0), "torsional": given.get("torsional", 0.0),
              "geometric": given.get("geometric", False)}
    idle = [k for k in ("rolling", "torsional") if moduli[k]]
    if idle and not set(methods) & set(SPRING_METHODS):
        raise _bad(_where(idle[0], values), f"acts in the {', '.join(SPRING_METHODS)} methods only; add one to "
                   "base.methods")
    if moduli["geometric"] and "simulation" not in methods:
        raise _bad(_where("geometric", values), "acts in the simulation method only; add it to base.methods")
    if dim == 2 and moduli["torsional"]:
        raise _bad(_where("torsional", values), TORSION_IN_2D)  # (the rule of run and moduli: laws.check_torsion)
    law_meta = {"name": law_name, "parameters": parameters}
    run = None
    if run_table is not None:
        run = _run_config(run_table, values, law_meta, packing, moduli, dim, base_dir)
    config = {"packing": packing, "law": law_meta, "methods": list(methods), "moduli": moduli, "run": run}
    return json.loads(json.dumps(config)), path


def _check_generation(spec: dict, law, values: dict) -> None:
    """The checks ``granmech pack`` makes before it generates anything."""
    import numpy as np

    from ..generation.feasibility import check_confinement, check_generation_cost
    from ..generation.compaction import make_radii

    if spec["protocol"] == "frictional" and not (0 < getattr(law, "friction_coefficient", math.inf) < math.inf):
        raise _bad(_where("protocol", values), "frictional compacts with friction: give a hertz-mindlin law with "
                   "a friction angle")
    try:  # (the estimate from the measured cost per particle: a case the machine cannot finish)
        check_generation_cost(spec["n"], spec["dim"], spec["protocol"], fix="use fewer particles")
    except GranmechError as exc:
        raise _bad(_where("n", values), str(exc)) from None
    radii = make_radii(spec["n"], spec["dim"], spec["diameter"], spec["size_ratio"], spec["small_fraction"])
    try:
        check_confinement(law, spec["pressure"], 2.0 * float(np.mean(radii)), spec["dim"], what="a pressure of")
    except GranmechError as exc:
        raise _bad(_where("pressure", values), str(exc)) from None


def _run_config(run_table: dict, values: dict, law_meta: dict, packing: dict, moduli: dict, dim: int,
                base_dir: str) -> dict:
    """The loading path of a case: a run configuration checked by granmech.runs.config,
    resolved (every default written out), less the sections the case supplies."""
    raw = {section: dict(table) if isinstance(table, dict) else table for section, table in run_table.items()}
    for name, value in values.items():
        if name.startswith("run."):
            _, section, key = name.split(".")
            raw.setdefault(section, {})[key] = value
    if "generate" in packing:  # (the generation's pressure)
        raw.setdefault("loading", {}).setdefault("confinement", packing["generate"]["pressure"])
    raw.setdefault("rotational", {"rolling": moduli["rolling"], "torsional": moduli["torsional"]})
    raw["packing"] = {"preset": "A"}  # (a stand-in: the case's packing replaces it)
    raw["law"] = {"name": law_meta["name"], **law_meta["parameters"]}
    raw["output"] = {"folder": "run"}
    try:
        config = config_from_dict(raw, base_dir)
    except GranmechError as exc:
        point = ", ".join(f"{k} = {show_value(v)}" for k, v in values.items())
        raise GranmechError(f"{ORIGIN}base.run{f' (at {point})' if point else ''}: "
                            f"{str(exc).removeprefix('config: ')}") from None
    if dim == 2 and config.rotational is not None and config.rotational.torsional:
        raise _bad("base.run.rotational.torsional", TORSION_IN_2D)
    resolved = canonical(config)
    return {section: resolved[section] for section in RUN_SECTIONS}
