"""The house's architecture, from the imports: layers that import only downwards, no
import cycles, and a docstring on every package that says what lives there and what it
may import (issue 26).  Every import counts, also one deferred into a function."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "granmech"

#: the layers, bottom up; a module may import its own layer and the layers below.
#: A name is a module or a package (a package's modules are in its layer).
LAYERS = [
    ("errors", "version"),
    ("runtime",),
    ("packing", "contacts", "lattices", "order", "plausibility", "analysis", "uncertainty"),
    ("laws",),
    ("io",),
    ("mechanics",),
    ("engines",),
    ("hypotheses",),
    ("generation",),
    ("runs",),
    ("study",),
    ("ensembles",),
    ("api", "cli", "__init__"),
]

def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
        if parts == ["__init__"]:
            out["__init__"] = path
            continue
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _layer(module: str) -> int:
    top = module.split(".")[0]
    for k, names in enumerate(LAYERS):
        if top in names:
            return k
    raise AssertionError(f"granmech.{module} is in no layer of LAYERS: declare it")


def _imports(module: str, path: Path) -> set[str]:
    """The granmech modules ``module`` imports (relative to granmech; '__init__' for the
    package itself), every import statement of the file."""
    is_package = path.name == "__init__.py"
    here = ["granmech"] + ([] if module == "__init__" else module.split("."))
    if not is_package:
        here = here[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - (node.level - 1)] + ([node.module] if node.module else [])
                base = ".".join(base)
            else:
                base = node.module or ""
            # a submodule imported by name is that module; any other name, the module
            # it is imported from (not the package of a submodule: its __init__ runs,
            # but nothing is taken from it)
            subs = [f"{base}.{a.name}" for a in node.names]
            targets = [t for t in subs if t.removeprefix("granmech.") in MODULES]
            if len(targets) < len(subs):
                targets.append(base)
        else:
            continue
        for target in targets:
            if target == "granmech":
                found.add("__init__")
            elif target.startswith("granmech."):
                name = target.removeprefix("granmech.")
                while name not in MODULES and "." in name:
                    name = name.rsplit(".", 1)[0]
                if name in MODULES and name != module:
                    found.add(name)
    return found


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def test_every_module_is_in_a_layer():
    for module in MODULES:
        _layer(module)


def test_no_module_imports_from_a_higher_layer():
    upward = [f"granmech.{m} (layer {_layer(m)}) imports granmech.{t} (layer {_layer(t)})"
              for m, targets in GRAPH.items() for t in sorted(targets) if _layer(t) > _layer(m)]
    assert not upward, "\n".join(upward)


def test_there_is_no_import_cycle():
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_checker_sees_a_cycle_and_an_upward_import():
    """(The checks above could not fail if the import reader missed imports.)"""
    assert "mechanics.system" in GRAPH["engines.newton"]  # a module-level relative import
    # a deferred import inside a function is read too: the CLI's commands import lazily
    assert any(t.startswith("study.") for t in GRAPH["cli.commands"])
    assert _layer("engines.newton") > _layer("mechanics.system")


@pytest.mark.parametrize("package", sorted(m for m, p in MODULES.items() if p.name == "__init__.py"
                                           and m != "__init__"))
def test_every_package_says_what_lives_there_and_what_it_may_import(package):
    doc = ast.get_docstring(ast.parse(MODULES[package].read_text(encoding="utf-8"))) or ""
    assert "What lives here" in doc and "May import" in doc, package


#: no module over this many lines (issue 26: rooms a newcomer can read) ...
MAX_LINES = 800
#: ... except these, each waiting for its split, at most its present length (a ratchet:
#: a split lowers or removes its entry; none may grow, and no other may pass the limit)
OVERSIZED: dict[str, int] = {}


def test_no_module_grows_past_the_limit():
    over = {m: len(p.read_text(encoding="utf-8").splitlines()) for m, p in MODULES.items()}
    grown = [f"granmech.{m}: {n} lines (limit {OVERSIZED.get(m, MAX_LINES)})" for m, n in sorted(over.items())
             if n > OVERSIZED.get(m, MAX_LINES)]
    assert not grown, "\n".join(grown)
    stale = [m for m, limit in OVERSIZED.items() if over.get(m, 0) <= MAX_LINES]
    assert not stale, f"split already: drop {stale} from OVERSIZED"


#: no function over this many lines, docstring included (issue 26) -- except the compiled
#: kernels (numba: their structure is documented where they are) ...
MAX_FUNCTION_LINES = 80
#: ... and these, each at most its present length until it is split (a ratchet)
LONG_FUNCTIONS: dict[str, int] = {}


def _function_lengths() -> dict[str, int]:
    out = {}
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if any("jit" in ast.unparse(d) for d in node.decorator_list):
                continue
            key = f"{module}:{node.name}"
            out[key] = max(out.get(key, 0), node.end_lineno - node.lineno + 1)
    return out


def test_no_function_grows_past_the_limit():
    lengths = _function_lengths()
    grown = [f"granmech.{k}: {n} lines (limit {LONG_FUNCTIONS.get(k, MAX_FUNCTION_LINES)})"
             for k, n in sorted(lengths.items()) if n > LONG_FUNCTIONS.get(k, MAX_FUNCTION_LINES)]
    assert not grown, "\n".join(grown)
    stale = [k for k in LONG_FUNCTIONS if lengths.get(k, 0) <= MAX_FUNCTION_LINES]
    assert not stale, f"split already: drop {stale} from LONG_FUNCTIONS"
