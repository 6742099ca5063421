"""The run configuration's schema (granmech.runs.config): what it refuses, what it accepts.

Every bad configuration is refused with one line naming the key, the allowed range and
its unit; random documents (near the schema, random TOML, random bytes) raise nothing
but GranmechError; the examples and the configurations ``granmech reproduce`` builds
load; defaults resolve as declared; ``canonical`` round-trips.
"""

from __future__ import annotations

import copy
import glob
import json
import math
import os
import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from granmech.runs.config import SCHEMA, STOP_KEYS, RunConfig, canonical, config_from_dict, describe_schema, load_config
from granmech.errors import GranmechError
from granmech.runs.loading import CompressionPath, check_path
from granmech.runs.schema import REQUIRED

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the run configurations among the examples (sweep_*.toml are sweep files: tests/test_sweep.py)
EXAMPLES = [p for p in sorted(glob.glob(os.path.join(ROOT, "examples", "*.toml")))
            if not os.path.basename(p).startswith("sweep_")]

BASE = {"packing": {"preset": "A"}, "law": {"name": "bonded", "kn": 1.75e6, "ks": 8.8e5},
        "loading": {"confinement": 17250.0, "increment": 1000.0}, "output": {"folder": "out"}}
HERTZ = {"name": "hertz-mindlin", "shear_modulus": 2.1e9, "poisson_ratio": 0.1, "friction_angle": 15.0}
DELETE = object()


class Whole(dict):
    """A patch that replaces a whole section."""


def _patched(patch: dict) -> dict:
    raw = copy.deepcopy(BASE)
    for section, change in patch.items():
        if change is DELETE:
            raw.pop(section, None)
        elif isinstance(change, Whole):
            raw[section] = dict(change)
        elif isinstance(change, dict) and isinstance(raw.get(section), dict):
            for key, value in change.items():
                if value is DELETE:
                    raw[section].pop(key, None)
                else:
                    raw[section][key] = value
        else:
            raw[section] = change
    return raw


def _refusal(raw: dict, base: str = ".") -> str:
    with pytest.raises(GranmechError) as info:
        config_from_dict(raw, base)
    return str(info.value)


# ---------------------------------------------------------------- refused
N_M = "N/m"
BAD = [  # (patch of BASE, the key the message names, the unit it names or None)
    # [loading]
    ({"loading": {"initial_fraction": -3}}, "loading.initial_fraction", "dimensionless"),
    ({"loading": {"initial_fraction": 50}}, "loading.initial_fraction", "dimensionless"),
    ({"loading": {"initial_fraction": 0}}, "loading.initial_fraction", "dimensionless"),
    ({"loading": {"control": "strain", "increment": 1725}}, "loading.increment", "strain"),
    ({"loading": {"control": "strain", "increment": 0.011}}, "loading.increment", "strain"),
    ({"loading": {"increment": math.inf}}, "loading.increment", "Pa"),
    ({"loading": {"increment": 17250.5}}, "loading.increment", "Pa"),
    ({"loading": {"increment": -5.0}}, "loading.increment", "Pa"),
    ({"loading": {"increment": 0}}, "loading.increment", "Pa"),
    ({"loading": {"increment": math.nan}}, "loading.increment", "Pa"),
    ({"loading": {"increment": True}}, "loading.increment", "Pa"),
    ({"loading": {"increment": "1000"}}, "loading.increment", "Pa"),
    ({"loading": {"increment": math.inf, "allow_large_increment": True}}, "loading.increment", "Pa"),
    ({"loading": {"increment": DELETE}}, "loading.increment", "Pa"),
    ({"loading": {"confinement": DELETE}}, "loading.confinement", "Pa"),
    ({"loading": {"confinement": 0.0}}, "loading.confinement", "Pa"),
    ({"loading": {"confinement": -17250.0}}, "loading.confinement", "Pa"),
    ({"loading": {"confinement": math.inf}}, "loading.confinement", "Pa"),
    ({"loading": {"confinement": math.nan}}, "loading.confinement", "Pa"),
    ({"loading": {"confinement": "17 kPa"}}, "loading.confinement", "Pa"),
    ({"loading": {"max_stress_ratio": -2}}, "loading.max_stress_ratio", "dimensionless"),
    ({"loading": {"max_stress_ratio": 1}}, "loading.max_stress_ratio", "dimensionless"),
    ({"loading": {"max_stress_ratio": 0.5}}, "loading.max_stress_ratio", "dimensionless"),
    ({"loading": {"max_stress_ratio": math.nan}}, "loading.max_stress_ratio", "dimensionless"),
    ({"loading": {"max_axial_strain": -0.01}}, "loading.max_axial_strain", "strain"),
    ({"loading": {"max_axial_strain": 0}}, "loading.max_axial_strain", "strain"),
    ({"loading": {"max_axial_strain": False}}, "loading.max_axial_strain", "strain"),
    ({"loading": {"max_increments": 2.5}}, "loading.max_increments", "increments"),
    ({"loading": {"max_increments": 3.0}}, "loading.max_increments", "increments"),
    ({"loading": {"max_increments": 0}}, "loading.max_increments", "increments"),
    ({"loading": {"max_increments": math.inf}}, "loading.max_increments", "increments"),
    ({"loading": {"max_relaxations": -1}}, "loading.max_relaxations", "relaxations"),
    ({"loading": {"confinement_steps": -1}}, "loading.confinement_steps", "increments"),
    ({"loading": {"confinement_steps": 0}}, "loading.confinement_steps", "increments"),
    ({"loading": {"confinement_steps": 2.5}}, "loading.confinement_steps", "increments"),
    ({"loading": {"min_fraction": 0}}, "loading.min_fraction", "dimensionless"),
    ({"loading": {"min_fraction": 1.5}}, "loading.min_fraction", "dimensionless"),
    ({"loading": {"min_fraction": -0.1}}, "loading.min_fraction", "dimensionless"),
    ({"loading": {"post_peak_strain_increment": 0}}, "loading.post_peak_strain_increment", "strain"),
    ({"loading": {"post_peak_strain_increment": -1e-4}}, "loading.post_peak_strain_increment", "strain"),
    ({"loading": {"post_peak_strain_increment": 0.02}}, "loading.post_peak_strain_increment", "strain"),
    ({"loading": {"control": "Strain"}}, "loading.control", None),
    ({"loading": {"control": 1}}, "loading.control", None),
    ({"loading": {"continue_post_peak": 1}}, "loading.continue_post_peak", None),
    ({"loading": {"continue_post_peak": "yes"}}, "loading.continue_post_peak", None),
    ({"loading": {"control": "strain", "increment": 1e-4, "continue_post_peak": True}},
     "loading.continue_post_peak", None),  # it would do nothing
    ({"loading": {"allow_large_increment": "true"}}, "loading.allow_large_increment", None),
    ({"loading": {"max_strain": 3}}, "loading.max_strain", None),
    ({"loading": 3}, "loading", None),
    ({"loading": [{"confinement": 1.0}]}, "loading", None),
    # [solver]
    ({"solver": {"methods": ["simulation", "simulation"]}}, "solver.methods", None),
    ({"solver": {"methods": 3}}, "solver.methods", None),
    ({"solver": {"methods": []}}, "solver.methods", None),
    ({"solver": {"methods": ["dem"]}}, "solver.methods", None),
    ({"solver": {"methods": [1, 2]}}, "solver.methods", None),
    ({"solver": {"tolerance": math.nan}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"tolerance": math.inf}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"tolerance": 0}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"tolerance": 1}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"tolerance": -1e-6}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"tolerance": "1e-6"}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"tolerance": 1e-300}}, "solver.tolerance", "dimensionless"),  # below round-off
    ({"solver": {"tolerance": 9.9e-13}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"tolerance": 0.2}}, "solver.tolerance", "dimensionless"),
    ({"solver": {"max_iterations": True}}, "solver.max_iterations", "iterations"),
    ({"solver": {"max_iterations": 0}}, "solver.max_iterations", "iterations"),
    ({"solver": {"max_iterations": 2.5}}, "solver.max_iterations", "iterations"),
    ({"solver": {"tol": 1e-6}}, "solver.tol", None),
    # [law]
    ({"law": {"kn": "stiff"}}, "law.kn", N_M),
    ({"law": {"kn": -1.0}}, "law.kn", N_M),
    ({"law": {"kn": 0}}, "law.kn", N_M),
    ({"law": {"kn": math.inf}}, "law.kn", N_M),
    ({"law": {"ks": 0.0}}, "law.ks", N_M),
    ({"law": {"ks": True}}, "law.ks", N_M),
    ({"law": {"ks": DELETE}}, "law.ks", N_M),
    ({"law": {"name": "elastic"}}, "law.name", None),
    ({"law": {"name": DELETE}}, "law.name", None),
    ({"law": DELETE}, "law.name", None),
    ({"law": {"c2": 0.5}}, "law.c2", None),
    ({"law": Whole({**HERTZ, "kn": 1e6})}, "law.kn", None),
    ({"law": Whole({**HERTZ, "shear_modulus": 0})}, "law.shear_modulus", "Pa"),
    ({"law": Whole({**HERTZ, "shear_modulus": -2.1e9})}, "law.shear_modulus", "Pa"),
    ({"law": Whole({**HERTZ, "poisson_ratio": 0.5})}, "law.poisson_ratio", "dimensionless"),
    ({"law": Whole({**HERTZ, "poisson_ratio": -1.5})}, "law.poisson_ratio", "dimensionless"),
    ({"law": Whole({**HERTZ, "friction_angle": 90})}, "law.friction_angle", "degrees"),
    ({"law": Whole({**HERTZ, "friction_angle": -1})}, "law.friction_angle", "degrees"),
    ({"law": Whole({**HERTZ, "friction_angle": DELETE})}, "law.friction_angle", "degrees"),
    # [rotational]
    ({"rotational": {"rolling": -1.0}}, "rotational.rolling", "N m/rad"),
    ({"rotational": {"rolling": "0"}}, "rotational.rolling", "N m/rad"),
    ({"rotational": {"rolling": True}}, "rotational.rolling", "N m/rad"),
    ({"rotational": {"torsional": math.inf}}, "rotational.torsional", "N m/rad"),
    ({"rotational": {"spin": 1.0}}, "rotational.spin", None),
    # [packing]
    ({"packing": {"preset": "D"}}, "packing.preset", None),
    ({"packing": {"preset": 1}}, "packing.preset", None),
    ({"packing": {"file": "p.npz"}}, "packing.file", None),
    ({"packing": Whole()}, "packing.file", None),
    ({"packing": DELETE}, "packing.file", None),
    ({"packing": {"preset": DELETE, "file": "missing.npz"}}, "packing.file", None),
    ({"packing": {"preset": DELETE, "file": ""}}, "packing.file", None),
    ({"packing": {"preset": DELETE, "file": 3}}, "packing.file", None),
    ({"packing": {"seed": -1}}, "packing.seed", "dimensionless"),
    ({"packing": {"seed": True}}, "packing.seed", "dimensionless"),
    ({"packing": {"seed": 1.5}}, "packing.seed", "dimensionless"),
    ({"packing": {"seed": 2**64}}, "packing.seed", "dimensionless"),  # the command line's bound
    ({"packing": {"seed": 2**63}}, "packing.seed", "dimensionless"),
    # [output]
    ({"output": {"folder": ""}}, "output.folder", None),
    ({"output": {"folder": 3}}, "output.folder", None),
    ({"output": Whole()}, "output.folder", None),
    ({"output": {"folder": "out", "vtk": "yes"}}, "output.vtk", None),
    ({"output": {"folder": "out", "dir": "x"}}, "output.dir", None),
    ({"output": {"folder": "out", "checkpoint_every": 0}}, "output.checkpoint_every", "increments"),
    ({"output": {"folder": "out", "checkpoint_every": 2.5}}, "output.checkpoint_every", "increments"),
    # sections
    ({"solvers": {}}, "solvers", None),
    ({"increment": 3}, "increment", None),
    ({"\nbad\nsection": {}}, "bad", None),
]


def test_the_corpus_is_large():
    assert len(BAD) >= 50


@pytest.mark.parametrize("patch, key, unit", BAD, ids=[f"{k}-{i}" for i, (_, k, _) in enumerate(BAD)])
def test_bad_configs_are_refused_in_one_line_naming_key_and_unit(patch, key, unit):
    message = _refusal(_patched(patch))
    assert message.startswith("config: ")
    assert key in message
    if unit is not None:
        assert f"({unit}" in message, message
    assert len(message.splitlines()) == 1 and message.isprintable(), message


TOML_BAD = [  # (TOML text of the [loading] section after a valid rest, key, unit)
    ("confinement = 17250.0\nincrement = 1000.0\nmax_increments = 3.0\n", "loading.max_increments", "increments"),
    ("confinement = 17250.0\nincrement = 1000.0\nmax_stress_ratio = nan\n", "loading.max_stress_ratio",
     "dimensionless"),
    ("confinement = 17250.0\nincrement = inf\n", "loading.increment", "Pa"),
    ("confinement = 17250.0\nincrement = 1000.0\nconfinement_steps = -inf\n", "loading.confinement_steps",
     "increments"),
    ("confinement = 17250.0\ncontrol = \"strain\"\nincrement = 1725\n", "loading.increment", "strain"),
    ("confinement = 17250.0\nincrement = 1000.0\ncontinue_post_peak = 0\n", "loading.continue_post_peak", None),
    ("confinement = 17250.0\nincrement = 1000.0\nmax_relaxations = 1979-05-27\n", "loading.max_relaxations",
     "relaxations"),
    ("confinement = 17250.0\nincrement = 1000.0\n[loading.sub]\nx = 1\n", "loading.sub", None),
]
REST = '[packing]\npreset = "A"\n[law]\nname = "bonded"\nkn = 1.75e6\nks = 8.8e5\n[output]\nfolder = "out"\n'


@pytest.mark.parametrize("text, key, unit", TOML_BAD)
def test_bad_toml_values_are_refused(tmp_path, text, key, unit):
    path = tmp_path / "c.toml"
    path.write_text(REST + "[loading]\n" + text, encoding="utf-8")
    with pytest.raises(GranmechError) as info:
        load_config(str(path))
    message = str(info.value)
    assert message.startswith("config: ") and key in message and len(message.splitlines()) == 1
    if unit is not None:
        assert f"({unit}" in message


def test_messages_say_what_was_given_and_suggest_the_key_meant():
    message = _refusal(_patched({"loading": {"control": "strain", "increment": 1725}}))
    assert message == ('config: loading.increment: must be a number in (0, 1e-2] (strain, with control = "strain"), '
                       "got 1725; allow_large_increment = true lifts the limit")
    assert "did you mean tolerance?" in _refusal(_patched({"solver": {"tol": 1e-6}}))
    assert "did you mean max_axial_strain?" in _refusal(_patched({"loading": {"max_strain": 0.1}}))
    assert "did you mean solver?" in _refusal(_patched({"solvers": {}}))
    assert "a key of [loading]" in _refusal(_patched({"increment": 3}))
    assert 'did you mean "strain"?' in _refusal(_patched({"loading": {"control": "Strain"}}))
    assert "an integer" in _refusal(_patched({"loading": {"max_increments": 3.0}}))
    assert '"simulation" is given twice' in _refusal(_patched({"solver": {"methods": ["simulation"] * 2}}))
    assert "(0, 17250]" in _refusal(_patched({"loading": {"increment": 20000.0}}))
    assert "not a parameter of the hertz-mindlin law" in _refusal(_patched({"law": Whole({**HERTZ, "ks": 1.0})}))


def test_integers_too_long_to_print_are_refused_in_one_line():
    huge = 10 ** 5000  # str() refuses it (more than 4300 digits)
    message = _refusal(_patched({"loading": {"confinement": huge}}))
    assert message.startswith("config: loading.confinement:") and "about 5001 digits" in message
    assert "loading.max_increments" in _refusal(_patched({"loading": {"max_increments": -huge}}))


def test_keys_that_would_do_nothing_are_refused(tmp_path):
    """A seed with a packing file (nothing is generated), continue_post_peak under
    strain control (the compression is strain controlled already)."""
    (tmp_path / "p.npz").write_bytes(b"")
    file_cfg = _patched({"packing": Whole({"file": "p.npz", "seed": 3})})
    assert _refusal(file_cfg, str(tmp_path)) == ("config: packing.seed: only with packing.preset (a file is not "
                                                 "generated); drop it")
    message = _refusal(_patched({"loading": {"control": "strain", "increment": 1e-4, "continue_post_peak": True}}))
    assert message.startswith("config: loading.continue_post_peak: only with control = \"stress\"")
    with pytest.raises(GranmechError, match=r"^loading\.continue_post_peak: only with control"):
        CompressionPath(17250.0, control="strain", increment=1e-4, continue_post_peak=True)
    # what they are for is accepted, and so is one method given as a string
    config = config_from_dict(_patched({"packing": {"seed": 2**63 - 1},
                                        "loading": {"continue_post_peak": True},
                                        "solver": {"methods": "simulation", "tolerance": 1e-12}}))
    assert config.seed == 2**63 - 1 and config.path.continue_post_peak and config.methods == ("simulation",)
    assert canonical(config)["packing"] == {"preset": "A", "seed": 2**63 - 1}
    assert config_from_dict(canonical(config)) == config
    assert config_from_dict(_patched({"solver": {"tolerance": 0.1}})).tolerance == 0.1


def test_the_seed_bound_is_the_command_lines():
    from granmech import cli
    from granmech.generation import compaction as generation

    assert cli.MAX_SEED == generation.MAX_SEED == SCHEMA["packing"]["seed"].range.high
    assert "packing.seed" in _refusal(_patched({"packing": {"seed": generation.MAX_SEED + 1}}))


def test_a_path_built_in_python_gets_the_same_checks():
    with pytest.raises(GranmechError, match=r"^loading\.increment: must be a number in \(0, 1e-2\] \(strain"):
        CompressionPath(17250.0, control="strain", increment=1725.0)
    with pytest.raises(GranmechError, match=r"^loading\.initial_fraction: .*\(dimensionless\), got -3$"):
        CompressionPath(17250.0, increment=1000.0, initial_fraction=-3)
    with pytest.raises(GranmechError, match="loading.max_increments"):
        CompressionPath(17250.0, increment=1000.0, max_increments=2.5)
    with pytest.raises(GranmechError, match="loading.control"):
        CompressionPath(17250.0, control="displacement", increment=1000.0)
    with pytest.raises(TypeError):  # increment is required
        CompressionPath(17250.0)
    # the explicit opt-in lifts the upper limit of the increment, only that
    large = CompressionPath(17250.0, control="strain", increment=0.05, allow_large_increment=True)
    check_path(large)
    CompressionPath(17250.0, increment=50000.0, allow_large_increment=True)
    with pytest.raises(GranmechError, match="loading.increment"):
        CompressionPath(17250.0, increment=-1.0, allow_large_increment=True)


# ---------------------------------------------------------------- files
def test_unreadable_files_are_one_line_errors(tmp_path):
    cases = {}
    cases["missing"] = str(tmp_path / "missing.toml")
    cases["directory"] = str(tmp_path)
    (tmp_path / "latin1.toml").write_bytes('[output]\nfolder = "caf\xe9"\n'.encode("latin-1"))
    cases["non-utf8"] = str(tmp_path / "latin1.toml")
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)) * 4)
    cases["binary"] = str(tmp_path / "binary.toml")
    (tmp_path / "bad.toml").write_text("[loading\nconfinement = \n", encoding="utf-8")
    cases["invalid"] = str(tmp_path / "bad.toml")
    (tmp_path / "dup.toml").write_text("[loading]\nincrement = 1\nincrement = 2\n", encoding="utf-8")
    cases["duplicate"] = str(tmp_path / "dup.toml")
    (tmp_path / "nul.toml").write_bytes(b"[loading]\x00\n")
    cases["nul"] = str(tmp_path / "nul.toml")
    (tmp_path / "huge.toml").write_text("[packing]\nseed = " + "9" * 5000 + "\n", encoding="utf-8")
    cases["huge integer"] = str(tmp_path / "huge.toml")
    (tmp_path / "deep.toml").write_text("x = " + "[" * 50000 + "]" * 50000 + "\n", encoding="utf-8")
    cases["deep"] = str(tmp_path / "deep.toml")
    for what, path in cases.items():
        with pytest.raises(GranmechError) as info:
            load_config(path)
        message = str(info.value)
        assert message.startswith("config: ") and len(message.splitlines()) == 1, (what, message)
    with pytest.raises(GranmechError, match="no such file"):
        load_config(cases["missing"])
    with pytest.raises(GranmechError, match="is a directory"):
        load_config(cases["directory"])
    with pytest.raises(GranmechError, match="not UTF-8"):
        load_config(cases["non-utf8"])
    with pytest.raises(GranmechError, match="not valid TOML"):
        load_config(cases["invalid"])


def test_a_file_that_cannot_be_read_is_a_one_line_error(tmp_path, monkeypatch):
    """An OSError on reading (no permission: root reads any file, so the error is
    raised by a stand-in for open) is one line naming the file."""
    import builtins

    path = tmp_path / "c.toml"
    path.write_text(REST, encoding="utf-8")
    real_open = builtins.open

    def refusing(file, *args, **kwargs):
        if str(file) == str(path):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", refusing)
    with pytest.raises(GranmechError, match="cannot read") as info:
        load_config(str(path))
    assert len(str(info.value).splitlines()) == 1 and "Permission denied" in str(info.value)


def test_a_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "c.toml"
    path.write_bytes(b"\xef\xbb\xbf" + (REST + "[loading]\nconfinement = 1e4\nincrement = 1e3\n").encode())
    assert load_config(str(path)).path.confinement == 1e4


# ---------------------------------------------------------------- accepted
@pytest.mark.parametrize("example", EXAMPLES, ids=os.path.basename)
def test_the_examples_load_and_round_trip(example):
    config = load_config(example)
    assert isinstance(config, RunConfig)
    base = os.path.dirname(example)
    again = config_from_dict(canonical(config), base)
    assert again == config and canonical(again) == canonical(config)
    assert config.folder == os.path.join(base, config.source["output"]["folder"])


def test_there_are_examples():
    assert len(EXAMPLES) >= 2


def test_the_configurations_reproduce_builds_load(tmp_path):
    from granmech.generation.presets import get_preset
    from granmech.study.reproduce import CASES, _loading

    pfile = tmp_path / "p.npz"
    pfile.write_bytes(b"")
    for case in CASES:
        pre = get_preset(case.preset)
        for quick in (False, True):
            config = config_from_dict({  # as reproduce() builds it
                "packing": {"file": os.path.abspath(pfile)},
                "law": {"name": case.law, **pre.law_parameters(case.law)},
                "loading": _loading(case, pre.pressure, quick),
                "solver": {"methods": ["simulation", "uniform-strain"]},
                "output": {"folder": os.path.abspath(tmp_path / "runs" / case.name)},
            })
            assert config.path.confinement == pre.pressure and config.packing_file == str(pfile)
            assert config_from_dict(canonical(config)) == config


def test_defaults_resolve_as_declared():
    config = config_from_dict(copy.deepcopy(BASE))
    resolved = canonical(config)
    for section, keys in SCHEMA.items():
        for key in keys.values():
            if key.default is REQUIRED or key.default is None or key.name not in resolved[section]:
                continue
            expected = list(key.default) if isinstance(key.default, tuple) else key.default
            assert resolved[section][key.name] == expected, key.path
    assert config.path == CompressionPath(17250.0, increment=1000.0)
    assert config.seed == 0 and config.methods == ("simulation", "uniform-strain") and config.vtk is False
    assert config.tolerance == 1e-6 and config.max_iterations == 30 and config.checkpoint_every == 25
    assert config.rotational.rolling == 0.0 and config.rotational.torsional == 0.0
    assert config.path.max_stress_ratio == math.inf and config.path.max_axial_strain == 0.05
    assert set(resolved["loading"]) == set(SCHEMA["loading"])
    assert config.source == BASE


def test_accepted_forms():
    # integers where numbers are expected, inf to switch a criterion off, one method as a string
    config = config_from_dict(_patched({"loading": {"confinement": 17250, "increment": 1000,
                                                    "max_stress_ratio": math.inf, "max_axial_strain": math.inf},
                                        "solver": {"methods": "simulation"}, "rotational": {"rolling": 1}}))
    assert isinstance(config.path.confinement, float) and isinstance(config.path.increment, float)
    assert config.path.max_axial_strain == math.inf and config.methods == ("simulation",)
    assert config.rotational.rolling == 1.0
    # the largest increments the limits allow, and beyond them with the opt-in
    config_from_dict(_patched({"loading": {"increment": 17250.0}}))
    config_from_dict(_patched({"loading": {"control": "strain", "increment": 1e-2}}))
    config_from_dict(_patched({"loading": {"control": "strain", "increment": 0.05, "allow_large_increment": True}}))
    config = config_from_dict(_patched({"law": Whole(HERTZ), "loading": {"max_relaxations": 0}}))
    assert config.law_parameters == {**{k: v for k, v in HERTZ.items() if k != "name"},
                                     "tangential": "mindlin-deresiewicz"}


def test_canonical_is_json_and_round_trips(tmp_path):
    pfile = tmp_path / "p.npz"
    pfile.write_bytes(b"")
    raw = {"packing": {"file": "p.npz"}, "law": HERTZ, "rotational": {"rolling": 2.5},
           "loading": {"confinement": 69e3, "control": "strain", "increment": 2e-5, "max_axial_strain": math.inf,
                       "max_stress_ratio": 8},
           "solver": {"methods": ["uniform-strain"], "tolerance": 1e-8, "max_iterations": 50},
           "output": {"folder": "run", "vtk": True}}
    config = config_from_dict(raw, str(tmp_path))
    data = canonical(config)
    assert list(data) == ["packing", "law", "rotational", "loading", "solver", "output"]
    assert data["packing"] == {"file": "p.npz"}  # (no seed: a file is not generated)
    assert data["output"] == {"folder": "run", "vtk": True, "checkpoint_every": 25}
    assert data["loading"]["max_stress_ratio"] == 8.0 and isinstance(data["loading"]["max_stress_ratio"], float)
    text = json.dumps(data)
    assert "Infinity" in text
    back = config_from_dict(json.loads(text), str(tmp_path))
    assert back == config and canonical(back) == data
    assert config.packing_file == os.path.join(str(tmp_path), "p.npz")
    assert config.folder == os.path.join(str(tmp_path), "run")


def test_the_schema_is_documented_and_complete():
    from dataclasses import fields

    table = describe_schema()
    for section, keys in SCHEMA.items():
        for key in keys.values():
            assert f"`{key.path}`" in table
            assert key.doc
            if key.kind in ("number", "integer"):
                assert key.range is not None and key.unit, key.path
    assert list(SCHEMA["loading"]) == [f.name for f in fields(CompressionPath)]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) == sum(len(keys) for keys in SCHEMA.values())
    assert all(line.count(" | ") == 5 for line in rows)
    assert set(STOP_KEYS) <= {key.path for keys in SCHEMA.values() for key in keys.values()}


# ---------------------------------------------------------------- random documents
NAMES = [name for keys in SCHEMA.values() for name in keys] + ["x", "", "Loading", "kn ", "seed\n"]
SECTIONS = list(SCHEMA) + ["extra", "Packing", ""]
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=-3, max_value=3),
    st.integers(min_value=-10 ** 400, max_value=10 ** 400), st.just(-10 ** 1000),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1e-2, 0.5, 1.0, 17250.0, 1e300]),
    st.text(max_size=8), st.sampled_from(["A", "B", "C", "bonded", "hertz-mindlin", "stress", "strain",
                                          "simulation", "uniform-strain", "out", "inf", "nan"]),
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
    st.sampled_from(NAMES), inner, max_size=3), max_leaves=6)


@st.composite
def near_schema(draw):
    """A valid configuration with a few keys set, dropped or added at random."""
    raw = copy.deepcopy(BASE)
    if draw(st.booleans()):
        raw["law"] = dict(HERTZ)
    for _ in range(draw(st.integers(min_value=0, max_value=4))):
        section = draw(st.sampled_from(list(SCHEMA)) | st.sampled_from(list(SCHEMA)) | st.sampled_from(SECTIONS))
        action = draw(st.sampled_from(["set", "set", "set", "drop", "replace"]))
        if action == "replace":
            raw[section] = draw(values)
        elif action == "drop":
            table = raw.get(section)
            if isinstance(table, dict) and table:
                table.pop(draw(st.sampled_from(sorted(table))))
            else:
                raw.pop(section, None)
        else:
            table = raw.setdefault(section, {})
            if isinstance(table, dict):
                own = list(SCHEMA.get(section, NAMES))
                table[draw(st.sampled_from(own) | st.sampled_from(own) | st.sampled_from(NAMES))] = draw(values)
    return raw


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch in string.printable[:-5] or (ord(ch) > 127 and not 0xD800 <= ord(ch) <= 0xDFFF):
            out.append(ch)
        else:
            out.append(f"\\U{ord(ch):08x}" if not 0xD800 <= ord(ch) <= 0xDFFF else "?")
    return '"' + "".join(out) + '"'


def _toml_value(v) -> str | None:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, list):
        items = [_toml_value(x) for x in v]
        return "[" + ", ".join(x for x in items if x is not None) + "]"
    if isinstance(v, dict):
        items = [(k, _toml_value(x)) for k, x in v.items()]
        return "{" + ", ".join(f"{_toml_string(k)} = {x}" for k, x in items if x is not None) + "}"
    return None  # (TOML has no null)


def to_toml(raw: dict) -> str:
    top = [f"{_toml_string(k)} = {_toml_value(v)}" for k, v in raw.items()
           if not isinstance(v, dict) and _toml_value(v) is not None]
    lines = top[:]
    for section, table in raw.items():
        if isinstance(table, dict):
            lines.append(f"[{_toml_string(section)}]")
            lines += [f"{_toml_string(k)} = {_toml_value(v)}" for k, v in table.items() if _toml_value(v) is not None]
    return "\n".join(lines) + "\n"


FAST = settings(max_examples=200, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _only_granmech_errors(call, base="."):
    try:
        config = call()
    except GranmechError as exc:
        assert str(exc).startswith("config: ") and len(str(exc).splitlines()) == 1, str(exc)
    else:
        assert isinstance(config, RunConfig)
        assert config_from_dict(canonical(config), base) == config


@FAST
@given(raw=st.one_of(near_schema(), values, st.dictionaries(st.sampled_from(SECTIONS), values, max_size=4)))
def test_random_dicts_raise_only_granmech_errors(raw):
    _only_granmech_errors(lambda: config_from_dict(raw))


@FAST
@given(raw=near_schema())
def test_random_toml_documents_raise_only_granmech_errors(tmp_path, raw):
    path = tmp_path / "c.toml"
    path.write_text(to_toml(raw), encoding="utf-8")
    _only_granmech_errors(lambda: load_config(str(path)), str(tmp_path))


@FAST
@given(data=st.one_of(st.binary(max_size=200),
                      st.tuples(st.integers(min_value=0, max_value=len(REST)), st.binary(min_size=1, max_size=4))
                      .map(lambda t: REST.encode()[:t[0]] + t[1] + REST.encode()[t[0]:])))
def test_random_bytes_raise_only_granmech_errors(tmp_path, data):
    path = tmp_path / "c.toml"
    path.write_bytes(data)
    _only_granmech_errors(lambda: load_config(str(path)), str(tmp_path))


def test_the_configuration_page_is_the_declared_schema():
    """docs/configuration.md ends with describe_schema(): the page cannot drift from
    the declarations (regenerate it with the snippet in its first paragraph)."""
    from pathlib import Path

    from granmech.runs.config import describe_schema

    page = (Path(__file__).resolve().parents[1] / "docs" / "configuration.md").read_text(encoding="utf-8")
    assert page.rstrip().endswith(describe_schema().rstrip())


def test_a_relaxation_tolerance_of_a_state_that_is_not_static_is_refused_with_the_reason():
    """An unbalanced-force ratio above 1e-2 is not a static state (measured on YADE's 100
    spheres: 1e-2 took no fewer steps than 3e-3, and at 3e-2 the confinement itself ended
    200 Pa off its target); the key's range ends there, the engine's too, and both say why."""
    from granmech.engines.relaxation import RelaxationSolver
    from granmech.laws import HertzMindlin
    from granmech.runs.config import SCHEMA
    from granmech.runs.schema import check_value

    key = SCHEMA["solver"]["tolerance_relaxation"]
    assert check_value(key, 1e-2) == 1e-2 and check_value(key, 3e-3) == 3e-3
    with pytest.raises(GranmechError, match=r"in \[1e-8, 1e-2\].*got 0.05; beyond 1e-2 .* not a static one"):
        check_value(key, 0.05)
    with pytest.raises(GranmechError, match="not a static one"):
        RelaxationSolver(HertzMindlin(29e9, 0.2, 15.0), tolerance=0.05)


def test_an_inertial_number_of_a_dynamic_test_is_refused_with_the_reason():
    """The relaxation engine approximates the quasi-static path; beyond I = 1e-3 the
    loading is a dense flow (the grains' inertia shapes it), so the key's range ends
    there and the refusal says why."""
    from granmech.runs.config import SCHEMA
    from granmech.runs.schema import check_value

    key = SCHEMA["solver"]["inertial_number"]
    assert check_value(key, 1e-3) == 1e-3 and check_value(key, 1.5e-4) == 1.5e-4
    with pytest.raises(GranmechError, match=r"in \[1e-7, 1e-3\].*got 0.002; beyond 1e-3 .* not the quasi-static"):
        check_value(key, 2e-3)
