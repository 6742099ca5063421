"""Shared fixtures: small generated packings (session scoped) and the reference data.

The generated packings are small (60-150 particles) and their seeds were chosen so
that each generation takes about a second; everything expensive is built once.
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

from granmech.generation.compaction import generate_packing, make_radii
from granmech.laws import HertzMindlin, LinearBonded

#: The YADE reference data (``data/yade/``, a copy of the project's shared reference
#: data: see its README) ships with the repository, so a fresh clone runs every test.
DATA_DIR = Path(__file__).resolve().parents[1] / "data" / "yade"

# Table 2 parameters
KN, KS = 17.5e5, 8.8e5
P2D, P3D = 17.25e3, 69e3
D2D, D3D = 12.7e-3, 0.6e-3


def bonded_law():
    return LinearBonded(KN, KS)


def hm_law(dim: int):
    """Table 2 Hertz-Mindlin parameters: packings A/B (2D) and C (3D)."""
    return HertzMindlin(2.1e9, 0.1, 15.0) if dim == 2 else HertzMindlin(29e9, 0.2, 15.0)


def radii_for(dim: int, n: int, seed: int) -> np.ndarray:
    """Two-size disks (ratio 1.4, half each: no crystallisation) or polydisperse spheres."""
    if dim == 2:
        return make_radii(n, 2, D2D, 1.0 / 1.4, 0.5)
    return make_radii(n, 3, D3D, polydispersity=0.2, rng=np.random.default_rng(seed))


def generate(dim: int, n: int, law, seed: int):
    return generate_packing(n, dim, radii_for(dim, n, seed), law, P2D if dim == 2 else P3D, seed=seed)


def interruptible(popen_args: list, **kwargs) -> subprocess.Popen:
    """``subprocess.Popen(popen_args, **kwargs)`` whose child may be interrupted by SIGINT
    even when this process ignores it.  A background job of a non-interactive shell
    (``python -m pytest ... &``) ignores SIGINT, and its children inherit that: a test's
    Ctrl-C would not reach the run (measured: a run went on to its end with status 0,
    another past the test's 120 s).  The child gets SIGINT's default disposition, the
    parent its own back."""
    before = signal.getsignal(signal.SIGINT)
    if before is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        return subprocess.Popen(popen_args, **kwargs)
    finally:
        if before is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def cli_result(capsys, *argv):
    """``granmech.cli.main(argv)`` -> (exit status, stdout, stderr); argparse's
    SystemExit counts as an exit status."""
    from granmech.cli import main

    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="session")
def data_dir() -> Path:
    # no skip: the data is part of the repository, and a missing file is a failure
    assert (DATA_DIR / "yade_N100_13digits.spheres").exists(), f"reference data missing from {DATA_DIR}"
    return DATA_DIR


@pytest.fixture(scope="session")
def gen2d_bonded():
    """80 two-size disks at 17.25 kPa, bonded law (Table 2, packing A/B values)."""
    return generate(2, 80, bonded_law(), seed=1)


@pytest.fixture(scope="session")
def gen3d_bonded():
    """60 polydisperse spheres at 69 kPa, bonded law; this seed has rattlers."""
    return generate(3, 60, bonded_law(), seed=1)


@pytest.fixture(scope="session")
def gen2d_hm():
    """80 two-size disks at 17.25 kPa, Hertz-Mindlin (G = 2.1 GPa, nu = 0.1, 15 deg)."""
    return generate(2, 80, hm_law(2), seed=1)


@pytest.fixture(scope="session")
def gen3d_hm():
    """60 polydisperse spheres at 69 kPa, Hertz-Mindlin (G = 29 GPa, nu = 0.2, 15 deg)."""
    return generate(3, 60, hm_law(3), seed=1)


@pytest.fixture(scope="session")
def generated(gen2d_bonded, gen3d_bonded, gen2d_hm, gen3d_hm):
    """All four small packings with their laws, keyed by (dim, law name)."""
    return {
        (2, "bonded"): (gen2d_bonded, bonded_law()),
        (3, "bonded"): (gen3d_bonded, bonded_law()),
        (2, "hertz-mindlin"): (gen2d_hm, hm_law(2)),
        (3, "hertz-mindlin"): (gen3d_hm, hm_law(3)),
    }


# ---------------------------------------------------------------- slow tests
# ``@pytest.mark.slow`` marks a test that takes a minute or more of CPU (a whole study,
# a long loading path, an example run to its end).  ``python -m pytest`` -- the
# developer's run -- deselects them (reported as "deselected", never "skipped"), unless
# tests are named by node id (``file.py::test``) or ``-m`` chooses by marker;
# ``python -m pytest --all`` -- the README's test command, which .ci/run calls -- runs
# every test, and fails if any test was skipped (CI runs every test).


def pytest_addoption(parser):
    parser.addoption("--all", action="store_true", default=False, dest="run_all",
                     help="run every test, the slow ones too, and fail if any is skipped (the README's test "
                          "command; .ci/run) (default: the slow tests are deselected)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("run_all") or config.getoption("markexpr") or any("::" in a for a in config.args):
        return
    slow = [item for item in items if item.get_closest_marker("slow") is not None]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if item.get_closest_marker("slow") is None]
        config._granmech_slow_deselected = len(slow)


_skipped = []


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        _skipped.append(report.nodeid)


def pytest_sessionfinish(session, exitstatus):
    if session.config.getoption("run_all") and _skipped and exitstatus == 0:
        session.exitstatus = 1


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    deselected = getattr(config, "_granmech_slow_deselected", 0)
    if deselected:
        terminalreporter.write_line(f"{deselected} slow test{'s' if deselected > 1 else ''} deselected: "
                                    "python -m pytest --all runs every test")
    if config.getoption("run_all") and _skipped:
        n = len(_skipped)
        terminalreporter.write_line(f"FAILED: --all runs every test, and {n} {'was' if n == 1 else 'were'} skipped "
                                    f"(first: {_skipped[0]})", red=True)
