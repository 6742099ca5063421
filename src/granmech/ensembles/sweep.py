"""Ensembles: a grid of packings x seeds, their Table 1 quantities and moduli, with error bars.

``granmech sweep SWEEP.toml`` runs every case of a sweep file -- one packing generated
(or read), its Table 1 quantities (:func:`granmech.study.report_info.packing_info`), its
moduli by the chosen methods and, optionally, a loading path -- as one task each on
``dask.distributed``, then writes one row per case and, per grid point, the mean, the
sample standard deviation and the Student-t 95 % confidence interval over the seeds.
The file format and the outputs are described in ``docs/sweep.md``;
:func:`describe_sweep_schema` writes its key tables from the declarations below.

The parts, each usable alone:

* :func:`load_sweep` / :func:`sweep_from_dict` -- check a sweep file and resolve every
  case's full configuration (a JSON-able dict) before anything runs;
* :func:`run_case` -- the task: a pure function of one case's configuration that never
  raises (a failure is returned as data with its one-line message);
* :class:`SerialBackend` (in this process, one case after another) and
  :class:`DaskBackend` (a ``LocalCluster`` of processes, or a scheduler's address), each
  with one method ``map_unordered(fn, tasks)``; Dask is imported only inside the latter;
* :func:`run_sweep` -- the bookkeeping: one JSON file per finished case, written
  atomically (the commit point; ``resume`` skips it), then the tables and figures
  rebuilt from those files;
* :func:`mean_ci95`, :func:`summarize`, :func:`fit_power_law` -- the statistics.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import math
import numbers
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace

from ..runs.config import canonical, config_from_dict, read_toml
from ..runs.config import SCHEMA as RUN_SCHEMA
from ..runs.schema import REQUIRED, Interval, Key, _close, _show, _suggest, check_value
from ..contacts import DEFAULT_CONTACT_TOLERANCE
from ..runtime.csvfiles import write_rows
from ..errors import GranmechError
from ..runtime.interrupts import raise_if_interrupt
from ..runtime.locking import folder_lock
from ..generation.compaction import MAX_SEED
from ..io import describe_extensions
from ..laws import TORSION_IN_2D
from ..hypotheses.registry import METHODS, estimate_moduli
from ..hypotheses.registry import SPRING_METHODS as ACTING

ORIGIN = "sweep: "

# ---------------------------------------------------------------- moduli methods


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

# ---------------------------------------------------------------- the schema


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

# ---------------------------------------------------------------- messages


def _bad(where: str, problem: str) -> GranmechError:
    return GranmechError(f"{ORIGIN}{where}: {problem}")


def _unknown(section: str, name: str, vocabulary) -> GranmechError:
    return _bad(f"{section}.{name}", f"unknown key in [{section}]; {_suggest(name, vocabulary)}")


def _expected_measure() -> str:
    return ("a column of results.csv: <method>:<modulus> (e.g. \"simulation:G\"), a Table 1 column "
            "(e.g. \"coordination_number\") or run:<method>:<quantity>")


# ---------------------------------------------------------------- the sweep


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
                   f"{_suggest(parts[2], RUN_SCHEMA[parts[1]])}")
    vocabulary = ["seeds", *(k for k in BASE_KEYS if k not in _NOT_SWEPT)]
    hint = _suggest(name, vocabulary) if _close(name, vocabulary) else (
        f"a grid key is seeds, a key of [base] ({', '.join(vocabulary[1:])}) or run.<section>.<key> of the "
        "loading path")
    raise _bad(f"grid.{name}", f"not a key of [base]'s vocabulary; {hint}")


def _check_grid(raw_grid: object, base: dict, run_table: dict | None) -> dict:
    """{name: tuple of checked values} of [grid], in file order."""
    has_run = run_table is not None
    if raw_grid is None:
        return {}
    if not isinstance(raw_grid, dict):
        raise _bad("grid", f"must be a table ([grid]) of lists, got {_show(raw_grid)}")
    grid = {}
    for name, values in _flat(raw_grid).items():
        key = _grid_key(name, has_run)
        if not isinstance(values, list):
            raise _bad(f"grid.{name}", f"must be a list of values (one case each), got {_show(values)}; "
                       f"a single value belongs in [base]")
        if not values:
            raise _bad(f"grid.{name}", "is an empty list: the sweep would have no case; give at least one value")
        checked = tuple(check_value(key, v, ORIGIN) for v in values)
        twice = next((v for k, v in enumerate(checked) if v in checked[:k]), None)
        if twice is not None:
            raise _bad(f"grid.{name}", f"gives {_show(twice)} twice")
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
        raise GranmechError(f"{ORIGIN}must be a table of sections (base, grid, output), got {_show(raw)}")
    for section in raw:
        if section not in ("base", "grid", "output"):
            raise _bad(str(section), f"unknown section; {_suggest(section, ('base', 'grid', 'output'))}")
    raw_base = raw.get("base", {})
    if not isinstance(raw_base, dict):
        raise _bad("base", f"must be a table ([base]), got {_show(raw_base)}")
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
                   f"got {_show(run_table)}")
    for section in run_table:
        if section in _CASE_SECTIONS:
            raise _bad(f"base.run.{section}", f"is {_CASE_SECTIONS[section]}; drop it")
        if section not in RUN_SECTIONS:
            raise _bad(f"base.run.{section}", f"unknown section of a loading path; "
                       f"{_suggest(section, RUN_SECTIONS)}")
        if not isinstance(run_table[section], dict):
            raise _bad(f"base.run.{section}", f"must be a table ([base.run.{section}]), got "
                       f"{_show(run_table[section])}")


def _check_output(raw_output: object) -> dict:
    if raw_output is None:
        raise _bad("output", "missing; give [output] folder = \"...\" (where the sweep is written)")
    if not isinstance(raw_output, dict):
        raise _bad("output", f"must be a table ([output]), got {_show(raw_output)}")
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
                raise _bad(key.path, f"must be a non-empty string, got {_show(value)}")
            out[name] = value
        else:
            out[name] = check_value(key, raw_output[name], ORIGIN)
    return out


def _measures(value: object) -> tuple:
    """``output.plot``: a list of columns or of lists of columns -> tuple of tuples."""
    if not isinstance(value, list) or not value:
        raise _bad("output.plot", f"must be a non-empty list of columns (or of lists of columns, one figure each), "
                   f"got {_show(value)}")
    figures = []
    for entry in value:
        names = entry if isinstance(entry, list) else [entry]
        if not names or not all(isinstance(n, str) and n for n in names):
            raise _bad("output.plot", f"each entry must be a column name or a non-empty list of them, "
                       f"got {_show(entry)}")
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
                close = _close(name, sorted(known))
                hint = f"did you mean {json.dumps(close)}?" if close else f"give {_expected_measure()}"
                raise _bad("output.plot", f"{json.dumps(name)} is not a column of this sweep; {hint}")
            if name.endswith(":status") or name == "periodic":
                raise _bad("output.plot", f"{json.dumps(name)} is not a number")
    x = output["x"]
    swept = [k for k in grid if k != "seeds"]
    if x is not None and x not in swept:
        raise _bad("output.x", f"must be a swept grid key ({', '.join(swept) or 'the grid sweeps only seeds'}), "
                   f"got {_show(x)}")
    if plots and x is None:
        if len(swept) != 1:
            raise _bad("output.x", "give the grid key to plot against: "
                       + (f"one of {', '.join(swept)}" if swept else "the grid sweeps no key besides seeds"))
        x = swept[0]
    power = [k for k in ("log_x", "fit", "reference_exponent") if output[k] not in (False, None)]
    if x is not None and power:
        bad = [v for v in grid[x] if not (isinstance(v, numbers.Real) and not isinstance(v, bool) and v > 0)]
        if bad:
            raise _bad(f"output.{power[0]}", f"needs positive numbers on the x axis; grid.{x} has {_show(bad[0])}")
    if output["fit"] and not plots:
        raise _bad("output.fit", "fits the plotted columns: give output.plot")
    return plots, x


# ---------------------------------------------------------------- one case's configuration


def _where(name: str, values: dict) -> str:
    return f"grid.{name} = {_show(values[name])}" if name in values else f"base.{name}"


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


def _case_config(given: dict, values: dict, seed, run_table, base_dir: str, files: dict) -> tuple[dict, str | None]:
    """The full configuration of one case (and its packing file's absolute path).

    ``given``: the [base] values with this grid point's over them; ``values``: the grid
    point (for the messages: a grid key is named with its value).
    """
    from ..laws import make_law
    from ..generation.presets import get_preset

    path = None
    if "packing" in given:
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
    else:
        if "contact_tolerance" in given:
            raise _bad(_where("contact_tolerance", values), "only with base.packing (a generated packing's "
                       "contacts are its own)")
        preset = get_preset(given["preset"]) if "preset" in given else None
        spec = {} if preset is None else {
            "dim": preset.dim, "n": preset.n_particles, "diameter": preset.diameter, "size_ratio": preset.size_ratio,
            "small_fraction": preset.small_fraction, "pressure": preset.pressure, "protocol": preset.protocol,
            "polydispersity": getattr(preset, "polydispersity", 0.0)}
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

    from ..generation.compaction import check_confinement, check_generation_cost, make_radii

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
        point = ", ".join(f"{k} = {_show(v)}" for k, v in values.items())
        raise GranmechError(f"{ORIGIN}base.run{f' (at {point})' if point else ''}: "
                            f"{str(exc).removeprefix('config: ')}") from None
    if dim == 2 and config.rotational is not None and config.rotational.torsional:
        raise _bad("base.run.rotational.torsional", TORSION_IN_2D)
    resolved = canonical(config)
    return {section: resolved[section] for section in RUN_SECTIONS}


# ---------------------------------------------------------------- the task


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("granmech")
    except Exception:  # noqa: BLE001 -- not installed: the source's version
        from ..version import __version__

        return __version__


def run_case(task: dict) -> dict:
    """Compute one case: its packing, Table 1 quantities, moduli and loading path.

    A pure function of ``task`` (``{"config": ..., "packing_path": ...}`` of a
    :class:`Case`); it never raises for a failed case (Ctrl-C aside): the failure is
    returned as ``status = "error"`` with its one-line message.

    Returns
    -------
    dict
        ``status`` ("ok" or "error"), ``error`` (the message, "" when ok), ``values``
        (column -> number or text: :data:`TABLE1`, ``<method>:<modulus>``,
        ``run:<method>:<quantity>``), ``wall_s`` (s) and ``version`` (granmech's).
    """
    t0 = time.perf_counter()
    try:
        values, status, error = _case_values(task["config"], task.get("packing_path")), "ok", ""
    except GranmechError as exc:
        values, status, error = {}, "error", " ".join(str(exc).split())
    except Exception as exc:  # noqa: BLE001 -- an unforeseen failure of one case is that case's
        raise_if_interrupt(exc)  # (Ctrl-C inside compiled code: not this case's failure)
        values, status, error = {}, "error", f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    return {"status": status, "error": error, "values": values, "wall_s": time.perf_counter() - t0,
            "version": _version()}


def _case_packing(config: dict, path: str | None, law):
    """(packing, contacts, state) of a case: generated as ``granmech pack`` does, or
    read as ``granmech moduli`` reads a file."""
    import numpy as np

    if "generate" in config["packing"]:
        from ..generation.compaction import generate_packing, make_radii

        g = config["packing"]["generate"]
        rng = None if g["polydispersity"] == 0 else np.random.default_rng(g["seed"])
        radii = make_radii(g["n"], g["dim"], g["diameter"], g["size_ratio"], g["small_fraction"],
                           g["polydispersity"], rng=rng)
        res = generate_packing(g["n"], g["dim"], radii, law, g["pressure"], seed=g["seed"],
                               initial_fraction=g["initial_fraction"], protocol=g["protocol"])
        return res.packing, res.contacts, res.state
    from ..contacts import detect_contacts
    from ..io import read_packing
    from ..laws import check_overlaps

    pf = read_packing(path)
    contacts = detect_contacts(pf.packing, config["packing"]["contact_tolerance"])
    if contacts.n_contacts == 0:
        raise GranmechError(f"{config['packing']['file']}: the packing has no contacts")
    check_overlaps(contacts, pf.packing.radii, law.name)
    state = None
    if pf.state is not None and pf.contact_keys is not None and pf.metadata.get("law", {}).get("name") == law.name:
        keys = contacts.keys()
        if keys.shape == pf.contact_keys.shape and np.array_equal(keys, pf.contact_keys):
            state = pf.state
    return pf.packing, contacts, state if state is not None else law.initial_state(contacts, pf.packing.radii)


def moduli_columns(method: str, result) -> dict:
    """The ``<method>:<modulus>`` columns of one method's moduli (engineering, K, G, G/K).

    Raises
    ------
    GranmechError
        When a modulus is not finite (the packing is a mechanism).
    """
    from ..mechanics.moduli import isotropic_moduli

    iso = isotropic_moduli(result.voigt)
    moduli = {**result.moduli, "K": iso["bulk"], "G": iso["shear"], "G/K": iso["shear"] / iso["bulk"]}
    bad = sorted(k for k, v in moduli.items() if not math.isfinite(v))
    if bad:
        raise GranmechError(f"the {method} moduli {', '.join(bad)} are not finite (the stiffness matrix is "
                            "singular: the packing is a mechanism)")
    return {f"{method}:{k}": float(v) for k, v in moduli.items()}


def _case_values(config: dict, path: str | None) -> dict:
    from ..laws import make_law
    from ..study.report_info import packing_info

    law = make_law(config["law"]["name"], **config["law"]["parameters"])
    packing, contacts, state = _case_packing(config, path, law)
    info = packing_info(packing, contacts, state)
    values = {k: info[k] for k in TABLE1}
    for method in config["methods"]:
        result = MODULI_METHODS[method](packing, contacts, state, law, config["moduli"])
        values.update(moduli_columns(method, result))
    if config["run"] is not None:
        values.update(_loading_path(packing, contacts, state, config))
    return values


def _loading_path(packing, contacts, state, config: dict) -> dict:
    """Run the case's loading path as ``granmech run`` does (in a temporary folder) and
    keep, per method, its peak stress ratio, the axial strain there, its increments and
    its status."""
    from ..io import write_packing
    from ..runs.runner import run

    with tempfile.TemporaryDirectory(prefix="granmech-sweep-") as tmp:
        write_packing(os.path.join(tmp, "packing.npz"), packing, contacts, state, {"law": config["law"]})
        raw = {**config["run"], "packing": {"file": "packing.npz"},
               "law": {"name": config["law"]["name"], **config["law"]["parameters"]}, "output": {"folder": "run"}}
        run_config = config_from_dict(raw, tmp)
        statuses = run(run_config)
        out = {}
        for method in run_config.methods:
            with open(os.path.join(tmp, "run", method, "history.csv"), newline="", encoding="utf-8") as fh:
                rows = list(csv.DictReader(fh))
            out.update({f"run:{method}:{k}": v for k, v in peak(rows, packing.dim).items()})
            out[f"run:{method}:status"] = statuses[method]
    return out


def peak(rows: list[dict], dim: int) -> dict:
    """The peak of a history: its largest stress ratio over the deviatoric phases (all
    rows if it has none), the axial strain there (yy in 2D, zz in 3D) and the number of
    increments."""
    axial = "strain_yy" if dim == 2 else "strain_zz"
    loaded = [r for r in rows if r["phase"] in ("compression", "post-peak")] or rows
    ratios = [float(r["stress_ratio"]) for r in loaded]
    finite = [k for k, v in enumerate(ratios) if math.isfinite(v)]
    if not finite:
        return {"peak_stress_ratio": math.nan, "peak_axial_strain": math.nan, "increments": int(rows[-1]["increment"])}
    best = max(finite, key=lambda k: ratios[k])
    return {"peak_stress_ratio": ratios[best], "peak_axial_strain": float(loaded[best][axial]),
            "increments": int(rows[-1]["increment"])}


# ---------------------------------------------------------------- backends


class SerialBackend:
    """Every task in this process, one after another, in order."""

    workers = 1

    def map_unordered(self, fn, tasks: list):
        """Yield ``(index, fn(task))`` as each task finishes."""
        for index, task in enumerate(tasks):
            yield index, fn(task)


class DaskBackend:
    """Tasks on ``dask.distributed``: a ``LocalCluster`` of processes (one thread each),
    or the scheduler at ``scheduler`` (an address such as ``tcp://host:8786``).

    Parameters
    ----------
    scheduler : str, optional
        The scheduler's address; its workers must import the same granmech (and see
        the packing files at the same paths).
    workers : int, optional
        Worker processes of the local cluster (default: the usable cores), at most one
        per usable core (:func:`granmech.runtime.parallel.local_workers`: more are capped to
        the cores, and ``note`` says so).
    start_method : {"fork", "spawn", "forkserver"}, optional
        How the local cluster starts its workers (Dask's
        ``distributed.worker.multiprocessing-method``).  Default: ``fork`` on Linux --
        the workers start with granmech already imported: start-up, first imports and
        shut-down took 0.6 s against 11.7 s with ``spawn`` on a loaded 2-core machine --
        else Dask's setting (``spawn``).
        The local workers run without Dask's statistical profiler.
    log : str, optional
        A file that records the warnings and log records of Dask and the libraries
        under it (:func:`library_messages_to`), which never reach stderr; default: none
        recorded.
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None, start_method: str | None = None,
                 log: str | None = None):
        from ..runtime.parallel import local_workers

        if scheduler is not None and workers is not None:
            raise GranmechError("--workers sizes the local cluster; the scheduler at --scheduler has its own "
                                "workers: give one of them")
        self.scheduler = scheduler
        self.workers, self.note = local_workers(workers)
        self.start_method = start_method or ("fork" if sys.platform.startswith("linux") else None)
        self.log = log

    def _client(self):
        import logging

        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise GranmechError("granmech sweep runs its cases on dask.distributed, which is not installed: "
                                "pip install 'dask[distributed]'") from None
        if self.scheduler is not None:
            try:
                return Client(self.scheduler, timeout=20), None
            except (OSError, TimeoutError, ValueError) as exc:
                raise GranmechError(f"cannot connect to the Dask scheduler at {self.scheduler}: "
                                    f"{' '.join(str(exc).split())[:200]}") from None
        import dask

        # (the workers' statistical profiler samples the task's stack every 10 ms: it cost
        # 25-60 % more CPU per case, measured on 300-sphere cases as in bench_sweep.py)
        settings = {"distributed.worker.profile.enabled": False}
        if self.start_method:
            settings["distributed.worker.multiprocessing-method"] = self.start_method
        with dask.config.set(settings):
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
        return Client(cluster), cluster

    def map_unordered(self, fn, tasks: list):
        """Yield ``(index, result)`` as each task finishes; a task whose worker was lost
        (or that the scheduler could not run) yields :func:`lost_result`."""
        if not tasks:
            return
        with library_messages_to(self.log):
            from dask.distributed import as_completed

            client, cluster = self._client()
            try:
                futures = [client.submit(_without_warnings, fn, task, pure=False) for task in tasks]
                index = {future.key: k for k, future in enumerate(futures)}
                for future in as_completed(futures):
                    try:
                        result = future.result()
                    except Exception as exc:  # noqa: BLE001 -- the worker died, or the scheduler failed the task
                        result = lost_result(exc)
                    yield index[future.key], result
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()


def _without_warnings(fn, task):
    """``fn(task)`` in a worker, its Python warnings not shown (a worker's stderr is the
    terminal's; every result a task returns is checked for finiteness), its compiled
    loops on one thread: the workers are the parallelism (one process a core), and a
    parallel loop whose threads wait for cores the other workers hold is many times
    slower (measured: 100 spheres, 9 s instead of 0.25 s).  The results are the same
    bits on any thread count."""
    import warnings

    from ..runtime.threads import kernel_threads

    with warnings.catch_warnings(), kernel_threads(1):
        warnings.simplefilter("ignore")
        return fn(task)


#: The loggers of dask.distributed and the libraries under it: Dask's logging
#: configuration gives each its own stderr handler; asyncio's records would reach
#: stderr through Python's last-resort handler
LIBRARY_LOGGERS = ("distributed", "distributed.client", "distributed.gc", "tornado", "tornado.application",
                   "bokeh", "asyncio")


@contextlib.contextmanager
def library_messages_to(path: str | None):
    """Inside: the Python warnings of this process and the log records (WARNING and
    above) of :data:`LIBRARY_LOGGERS` go to the file ``path`` (appended, created with
    its folder on the first message) or nowhere -- never to stderr, where Dask's
    multi-line warnings (a "large graph", a worker "still alive after 3 s") would
    interleave with granmech's progress lines.  Worker processes forked inside inherit
    it.  Everything is restored on exit.
    """
    import logging
    import warnings

    if path is None:
        handler = logging.NullHandler()
    else:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        handler = logging.FileHandler(path, encoding="utf-8", delay=True)
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s: %(message)s"))
    handler.setLevel(logging.WARNING)
    saved = []
    for name in LIBRARY_LOGGERS:
        logger = logging.getLogger(name)
        saved.append((logger, logger.handlers[:], logger.propagate))
        logger.handlers = [handler]
        logger.propagate = False
    record = logging.getLogger("granmech.library_warnings")

    def show(message, category, filename, lineno, file=None, line=None):
        if path is not None:
            handler.handle(record.makeRecord(record.name, logging.WARNING, filename, lineno,
                                             f"{category.__name__}: {message}", None, None))

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = show
            yield
    finally:
        for logger, handlers, propagate in saved:
            logger.handlers = handlers
            logger.propagate = propagate
        handler.close()


def lost_result(exc: BaseException) -> dict:
    """The result of a task that did not come back (``status = "lost"``: a resume runs it
    again, since the failure is not the case's)."""
    return {"status": "lost", "error": f"the task did not come back ({type(exc).__name__}: "
            f"{' '.join(str(exc).split())[:200]})", "values": {}, "wall_s": math.nan, "version": _version()}


# ---------------------------------------------------------------- statistics


def mean_ci95(values) -> tuple[float, float, float, float]:
    """Mean, sample standard deviation (ddof = 1) and Student-t 95 % interval of the mean.

    ``mean -+ t_{0.975, n-1} s / sqrt(n)``, with the Student-t quantile of
    ``scipy.stats.t.ppf(0.975, n - 1)`` (computed by ``scipy.special.stdtrit``, the
    function it calls, without scipy.stats' second of import); the standard deviation
    and the interval are NaN for fewer than two values.

    Returns
    -------
    mean, std, low, high : float
    """
    import numpy as np
    from scipy.special import stdtrit

    x = np.asarray(values, dtype=float)
    n = len(x)
    if n == 0:
        return (math.nan,) * 4
    mean = float(x.mean())
    if n < 2:
        return mean, math.nan, math.nan, math.nan
    std = float(x.std(ddof=1))
    half = float(stdtrit(n - 1, 0.975)) * std / math.sqrt(n)
    return mean, std, mean - half, mean + half


def fit_power_law(x, y) -> dict:
    """Least squares of ``log y = log a + b log x``: the exponent b with its Student-t
    95 % interval (``b -+ t_{0.975, n-2} SE(b)``), and the prefactor a.

    Returns
    -------
    dict
        ``exponent``, ``ci95_low``, ``ci95_high``, ``prefactor``, ``n`` (points used:
        finite and positive); NaN where fewer than three points or one x.
    """
    import numpy as np
    from scipy.special import stdtrit

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    lx, ly = np.log(x[keep]), np.log(y[keep])
    n = int(keep.sum())
    if n < 3 or np.ptp(lx) == 0:
        return {"exponent": math.nan, "ci95_low": math.nan, "ci95_high": math.nan, "prefactor": math.nan, "n": n}
    sxx = float(((lx - lx.mean()) ** 2).sum())
    slope = float(((lx - lx.mean()) * (ly - ly.mean())).sum() / sxx)
    intercept = float(ly.mean() - slope * lx.mean())
    residual = ly - (intercept + slope * lx)
    half = float(stdtrit(n - 2, 0.975)) * math.sqrt(float((residual ** 2).sum()) / (n - 2) / sxx)
    return {"exponent": slope, "ci95_low": slope - half, "ci95_high": slope + half,
            "prefactor": math.exp(intercept), "n": n}


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def summarize(rows: list[dict], group_keys) -> list[dict]:
    """One row per grid point: ``<column>:mean``, ``:std``, ``:ci95_low``, ``:ci95_high``
    of every numeric column over the grid point's finished cases (status "ok"; NaN
    values left out), ``count`` (those cases) and ``failed`` (the others).

    Parameters
    ----------
    rows : list of dict
        results.csv's rows (:func:`result_rows`).
    group_keys : sequence of str
        The grid keys (not the seed): one summary row per combination present.
    """
    groups: dict = {}
    for row in rows:
        groups.setdefault(tuple(json.dumps(row[k]) for k in group_keys), []).append(row)
    skip = set(group_keys) | {"seed", "wall_s"}
    out = []
    for members in groups.values():
        ok = [r for r in members if r["status"] == "ok"]
        summary = {k: members[0][k] for k in group_keys}
        summary.update(count=len(ok), failed=len(members) - len(ok))
        columns = [c for c in (ok[0] if ok else {}) if c not in skip and all(_is_number(r.get(c)) for r in ok)]
        for column in columns:
            values = [float(r[column]) for r in ok if math.isfinite(float(r[column]))]
            mean, std, low, high = mean_ci95(values)
            summary.update({f"{column}:mean": mean, f"{column}:std": std, f"{column}:ci95_low": low,
                            f"{column}:ci95_high": high})
        out.append(summary)
    return out


# ---------------------------------------------------------------- the sweep's bookkeeping


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did: ``total`` cases, ``computed`` this time, ``skipped``
    (finished before), ``failed`` (recorded as errors), the ``seconds`` it took and the
    files it wrote."""

    total: int
    computed: int
    skipped: int
    failed: int
    seconds: float
    files: tuple
    first_error: str = ""


def _atomic_json(path: str, value) -> None:
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(value, fh, indent=1, default=str)  # (default: a TOML date of sweep.json)
    os.replace(tmp, path)


def _read_records(cases_dir: str) -> dict:
    """{case id: record} of the case files in ``cases_dir`` (temporary files ignored)."""
    records = {}
    if not os.path.isdir(cases_dir):
        return records
    for name in sorted(os.listdir(cases_dir)):
        if not (name.startswith("case-") and name.endswith(".json")):
            continue
        path = os.path.join(cases_dir, name)
        try:
            with open(path, encoding="utf-8") as fh:
                records[name[:-5]] = json.load(fh)
        except ValueError:
            raise GranmechError(f"{os.path.normpath(path)} is damaged (not valid JSON): delete it and resume (the "
                                "case is computed again)") from None
    return records


def _changed(stored: dict, new: dict, prefix: str = "") -> list[str]:
    if not (isinstance(stored, dict) and isinstance(new, dict)):
        return [prefix.rstrip(".") or "config"] if stored != new else []
    out = []
    for key in sorted(set(stored) | set(new), key=str):
        out += _changed(stored.get(key), new.get(key), f"{prefix}{key}.")
    return out


def _check_resume(sweep: Sweep, records: dict) -> None:
    """Refuse a resume that would keep a finished case computed with another configuration."""
    for case in sweep.cases:
        record = records.get(case.id)
        if record is None or record.get("config") == case.config:
            continue
        point = ", ".join(f"{k} = {_show(v)}" for k, v in case.coordinates.items()) or "the only case"
        keys = ", ".join(_changed(record.get("config"), case.config)[:4])
        raise GranmechError(f"--resume: the sweep file changed the configuration of a finished case ({point}) in "
                            f"{keys}; restore it, or give [output] another folder to start afresh")


def _done(record: dict | None) -> bool:
    return record is not None and record.get("status") in ("ok", "error")


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = round(seconds)
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


def run_sweep(sweep: Sweep, backend=None, resume: bool = False, progress=None) -> SweepOutcome:
    """Run every case of ``sweep`` not finished yet; write the case files, the tables
    and the figures into ``sweep.folder``.

    Parameters
    ----------
    sweep : Sweep
    backend : SerialBackend or DaskBackend, optional
        Where the tasks run (default: this process, one case after another).
    resume : bool
        Skip the cases whose result is in ``folder/cases/`` (those whose task did not
        come back run again); without it, a folder that holds case files is refused.
    progress : callable, optional
        ``progress(message, fraction)`` after each case: cases done/total, failures,
        elapsed time and the estimated time left.

    Raises
    ------
    GranmechError
        A folder with a sweep in it and no ``resume``, or a resume whose sweep file
        changes a finished case's configuration, or a folder another process works in
        (:func:`granmech.runtime.locking.folder_lock`).
    """
    if os.path.exists(sweep.folder) and not os.path.isdir(sweep.folder):
        raise GranmechError(f"output.folder {os.path.normpath(sweep.folder)} is a file, not a folder")
    with folder_lock(sweep.folder, "sweep"):
        return _run_sweep(sweep, backend, resume, progress)


def _run_sweep(sweep: Sweep, backend, resume: bool, progress) -> SweepOutcome:
    """:func:`run_sweep`, with the sweep folder locked."""
    backend = backend or SerialBackend()
    t0 = time.perf_counter()
    cases_dir = os.path.join(sweep.folder, "cases")
    records = _read_records(cases_dir)
    if records and not resume:
        raise GranmechError(f"{os.path.normpath(sweep.folder)} holds a sweep already ({len(records)} case files): "
                            "add --resume to continue it, or give [output] another folder")
    if resume:
        _check_resume(sweep, records)
    try:
        os.makedirs(cases_dir, exist_ok=True)
        _atomic_json(os.path.join(sweep.folder, "sweep.json"), sweep.source)
    except OSError as exc:
        raise GranmechError(f"cannot write the sweep folder {os.path.normpath(sweep.folder)}: "
                            f"{exc.strerror or exc}") from None
    todo = [case for case in sweep.cases if not _done(records.get(case.id))]
    skipped = len(sweep.cases) - len(todo)
    failed = sum(1 for c in sweep.cases if records.get(c.id, {}).get("status") == "error")
    total, computed = len(sweep.cases), 0
    try:
        for index, result in backend.map_unordered(run_case, [case.task for case in todo]):
            case = todo[index]
            record = {"case": case.id, "coordinates": case.coordinates, "config": case.config, **result}
            _atomic_json(os.path.join(cases_dir, f"{case.id}.json"), record)
            records[case.id] = record
            computed += 1
            failed += result["status"] != "ok"
            if progress is not None:
                elapsed = time.perf_counter() - t0
                eta = elapsed / computed * (len(todo) - computed)
                progress(f"sweep: {skipped + computed}/{total} cases done, {failed} failed, elapsed "
                         f"{_clock(elapsed)}, ETA {_clock(eta)}", (skipped + computed) / max(total, 1))
    finally:
        files = write_outputs(sweep, records)
    errors = [records[c.id]["error"] for c in sweep.cases if records.get(c.id, {}).get("status") not in (None, "ok")]
    return SweepOutcome(total, computed, skipped, len(errors), time.perf_counter() - t0, tuple(files),
                        errors[0] if errors else "")


# ---------------------------------------------------------------- tables and figures


def result_rows(sweep: Sweep, records: dict) -> list[dict]:
    """results.csv's rows, in the sweep's case order (cases without a record left out):
    the grid keys, ``seed`` (of generated packings), ``status``, ``error``, the values, ``wall_s``, ``version``,
    ``case`` and ``config`` (JSON)."""
    rows = []
    for case in sweep.cases:
        record = records.get(case.id)
        if record is None:
            continue
        row = {k: case.coordinates[k] for k in sweep.grid_keys}
        if sweep.seeded:
            row["seed"] = case.coordinates.get("seed")
        row.update(status=record["status"], error=record["error"])
        row.update(record["values"])
        row.update(wall_s=record["wall_s"], version=record["version"], case=case.id,
                   config=json.dumps(case.config, sort_keys=True))
        rows.append(row)
    return rows


def _columns(rows: list[dict], tail=("wall_s", "version", "case", "config")) -> list[str]:
    """Every column of the rows, in first-seen order, the ``tail`` columns last."""
    seen = {}
    for row in rows:
        for key in row:
            if key not in tail:
                seen.setdefault(key, None)
    return [*seen, *tail] if rows else []


def _write_csv(path: str, rows: list[dict], columns: list[str]) -> None:
    """``rows`` (dicts) as a CSV table of ``columns``, written atomically; a missing
    value (a key absent, None or NaN) is an empty cell (:mod:`granmech.runtime.csvfiles`)."""
    write_rows(path, columns, ([row.get(c) for c in columns] for row in rows), atomic=True)


def _write_parquet(path: str, rows: list[dict], columns: list[str]) -> bool:
    """results.parquet, when pyarrow is importable (numbers typed, text as strings)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    table = {}
    for column in columns:
        values = [row.get(column) for row in rows]
        present = [v for v in values if v is not None]
        if present and all(_is_number(v) for v in present):
            kind = pa.int64() if all(isinstance(v, numbers.Integral) for v in present) else pa.float64()
        elif present and all(isinstance(v, bool) for v in present):
            kind = pa.bool_()
        else:
            kind, values = pa.string(), [None if v is None else str(v) for v in values]
        table[column] = pa.array(values, type=kind)
    tmp = f"{path}.{os.getpid()}.tmp"
    pq.write_table(pa.table(table), tmp)
    os.replace(tmp, path)
    return True


def write_outputs(sweep: Sweep, records: dict) -> list[str]:
    """Rebuild results.csv (and .parquet), summary.csv, the figures and fits from the
    case records; returns the paths written."""
    rows = result_rows(sweep, records)
    written = []
    if not rows:
        return written
    columns = _columns(rows)
    path = os.path.join(sweep.folder, "results.csv")
    _write_csv(path, rows, columns)
    written.append(path)
    if _write_parquet(os.path.join(sweep.folder, "results.parquet"), rows, columns):
        written.append(os.path.join(sweep.folder, "results.parquet"))
    summary = summarize(rows, sweep.grid_keys)
    path = os.path.join(sweep.folder, "summary.csv")
    _write_csv(path, summary, _columns(summary, tail=()))
    written.append(path)
    if sweep.plots:
        written += write_figures(sweep, rows, summary)
    return written


def _series(sweep: Sweep) -> list[str]:
    """The grid keys that split a figure into series (all but x)."""
    return [k for k in sweep.grid_keys if k != sweep.x]


def _fits(sweep: Sweep, rows: list[dict]) -> list[dict]:
    ok = [r for r in rows if r["status"] == "ok"]
    split = _series(sweep)
    out = []
    for figure in sweep.plots:
        for measure in figure:
            groups: dict = {}
            for r in ok:
                groups.setdefault(tuple(r[k] for k in split), []).append(r)
            for label, members in groups.items():
                fit = fit_power_law([r[sweep.x] for r in members], [r.get(measure, math.nan) for r in members])
                out.append({"measure": measure, "series": ", ".join(f"{k} = {v}" for k, v in zip(split, label)),
                            **fit})
    return out


def _slug(names) -> str:
    return "__".join(re.sub(r"[^A-Za-z0-9_.-]+", "_", n.replace("/", "_over_")) for n in names)


def _unit(measure: str) -> str:
    name = measure.rsplit(":", 1)[-1]
    if measure.count(":") == 1 and name[:2] in ("E_", "G_") or name in ("K", "G"):
        return " (Pa)"
    return {"mean_stress": " (Pa)", "area_or_volume": " (m^2 or m^3)", "wall_s": " (s)"}.get(name, "")


def write_figures(sweep: Sweep, rows: list[dict], summary: list[dict]) -> list[str]:
    """One PNG per ``output.plot`` entry: the grid points' means with 95 % error bars
    against ``output.x``, the fitted power laws and the reference one; fits.csv and
    fits.json with ``output.fit``."""
    import numpy as np
    from matplotlib.figure import Figure  # (saved by the Agg canvas, without pyplot: no global state)

    fits = _fits(sweep, rows) if sweep.fit else []
    written = []
    folder = os.path.join(sweep.folder, "figures")
    os.makedirs(folder, exist_ok=True)
    split = _series(sweep)
    parts = sweep.x.split(".")
    x_key = RUN_SCHEMA[parts[1]][parts[2]] if parts[0] == "run" else BASE_KEYS[sweep.x]
    numeric = all(_is_number(s[sweep.x]) for s in summary)
    categories = list(dict.fromkeys(s[sweep.x] for s in summary))
    for figure in sweep.plots:
        fig = Figure(figsize=(6.4, 4.6))
        ax = fig.subplots()
        first = None
        for measure in figure:
            groups: dict = {}
            for s in summary:
                groups.setdefault(tuple(s[k] for k in split), []).append(s)
            for label, members in groups.items():
                pts = [(s[sweep.x], s.get(f"{measure}:mean", math.nan), s.get(f"{measure}:ci95_low", math.nan),
                        s.get(f"{measure}:ci95_high", math.nan)) for s in members if s["count"]]
                pts = [p for p in pts if math.isfinite(p[1])]
                if not pts:
                    continue
                xs = [p[0] if numeric else categories.index(p[0]) for p in pts]
                ys = [p[1] for p in pts]
                err = [[p[1] - p[2] if math.isfinite(p[2]) else 0.0 for p in pts],
                       [p[3] - p[1] if math.isfinite(p[3]) else 0.0 for p in pts]]
                name = measure + (f" ({', '.join(f'{k} = {v}' for k, v in zip(split, label))})" if split else "")
                line = ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, linestyle="none", label=name)
                first = first or (xs[0], ys[0])
                fit = next((f for f in fits if f["measure"] == measure
                            and f["series"] == ", ".join(f"{k} = {v}" for k, v in zip(split, label))), None)
                if fit is not None and math.isfinite(fit["exponent"]):
                    grid = np.geomspace(min(xs), max(xs), 50)
                    ax.plot(grid, fit["prefactor"] * grid ** fit["exponent"], "--",
                            color=line.lines[0].get_color(),
                            label=f"{name}: fitted exponent {fit['exponent']:.3f} [{fit['ci95_low']:.3f}, "
                                  f"{fit['ci95_high']:.3f}]")
        if sweep.reference_exponent is not None and first is not None and numeric:
            xs = sorted(s[sweep.x] for s in summary)
            grid = np.geomspace(xs[0], xs[-1], 50) if sweep.log_x else np.linspace(xs[0], xs[-1], 50)
            e = sweep.reference_exponent
            ax.plot(grid, first[1] * (grid / first[0]) ** e, ":", color="0.3",
                    label=sweep.reference_label or f"reference: x^{e:.4g}")
        ax.set_xscale("log" if sweep.log_x else "linear")
        ax.set_yscale("log" if sweep.log_y else "linear")
        if not numeric:
            ax.set_xticks(range(len(categories)), [str(c) for c in categories])
        ax.set_xlabel(sweep.x + (f" ({x_key.unit})" if x_key.unit else ""))
        ax.set_ylabel(", ".join(figure) + _unit(figure[0]))
        ax.set_title("mean and 95 % confidence interval over the seeds", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(folder, _slug(figure) + ".png")
        fig.savefig(path, dpi=120)
        written.append(path)
    if sweep.fit:
        path = os.path.join(sweep.folder, "fits.csv")
        _write_csv(path, fits, ["measure", "series", "exponent", "ci95_low", "ci95_high", "prefactor", "n"])
        _atomic_json(os.path.join(sweep.folder, "fits.json"), fits)
        written += [path, os.path.join(sweep.folder, "fits.json")]
    return written


# ---------------------------------------------------------------- documentation


def describe_sweep_schema() -> str:
    """The keys of ``[base]`` and ``[output]`` as Markdown tables (docs/sweep.md)."""
    def allowed(key: Key) -> str:
        if key.kind in ("choice", "methods"):
            return ", ".join(f'"{c}"' for c in key.choices)
        if key.range is not None:
            return str(key.range)
        return {"boolean": "true, false", "measures": "column names", "grid key": "a swept key"}.get(
            key.kind, "non-empty")

    def default(key: Key) -> str:
        if key.default is REQUIRED:
            return "required"
        if key.default is None or key.default == ():
            return "—"
        return _show(list(key.default) if isinstance(key.default, tuple) else key.default)

    kinds = {"choice": "string", "path": "string", "methods": "list of strings", "grid key": "string",
             "label": "string", "measures": "list of strings (or of lists)"}
    lines = []
    for title, keys in (("[base]", BASE_KEYS), ("[output]", OUTPUT_KEYS)):
        lines += [f"Keys of `{title}`:", "", "| key | type | range | unit | default | description |",
                  "|---|---|---|---|---|---|"]
        for key in keys.values():
            doc = (f"({key.law} law) " if key.law else "") + key.doc
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in (
                f"`{key.name}`", kinds.get(key.kind, key.kind), allowed(key), key.unit or "—", default(key),
                doc)) + " |")
        lines.append("")
    return "\n".join(lines)


__all__ = [
    "BASE_KEYS",
    "MODULI_METHODS",
    "OUTPUT_KEYS",
    "Case",
    "DaskBackend",
    "SerialBackend",
    "Sweep",
    "SweepOutcome",
    "describe_sweep_schema",
    "fit_power_law",
    "load_sweep",
    "mean_ci95",
    "moduli_columns",
    "peak",
    "result_rows",
    "run_case",
    "run_sweep",
    "summarize",
    "sweep_from_dict",
    "write_outputs",
]
