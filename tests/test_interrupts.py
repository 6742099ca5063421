"""Ctrl-C anywhere ends a command with status 130 and one line (granmech.runtime.interrupts).

Before the fix, 7 of 12 Ctrl-C on a relaxation run ended in ``SystemError:
CPUDispatcher(<function _integrate ...>) returned a result with an exception set``
(status 1, a traceback): the interrupt landed in numba's call machinery.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import generate, hm_law, interruptible
from granmech.runtime import interrupts
from granmech.io import write_packing


def _sigint_self():
    os.kill(os.getpid(), signal.SIGINT)


@pytest.fixture
def installed():
    before = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupts.install()
    yield
    signal.signal(signal.SIGINT, before)


def test_an_interrupt_inside_a_compiled_block_is_raised_when_it_ends(installed):
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts.compiled():
            _sigint_self()
            time.sleep(0.01)  # (the handler has run: it only noted the interrupt)
            reached.append("end of block")
    assert reached == ["end of block"]
    # outside a block, Python's behaviour: raised at once
    with pytest.raises(KeyboardInterrupt):
        _sigint_self()
        time.sleep(0.01)
        reached.append("never")
    assert reached == ["end of block"]


def test_an_interrupt_while_an_increment_file_is_written_comes_after_the_file(installed, tmp_path, monkeypatch):
    """The increment file is the commit point: a Ctrl-C inside its zip write (it had left a
    half-open archive whose cleanup raised ValueError over the interrupt: exit 1 and a
    traceback, caught by the random-moment test below) is raised once the file is whole
    and in place."""
    from granmech.mechanics.system import Increment, start_state
    from granmech.runs.folder import load_state, save_state
    from granmech.runs.loading import DriverState

    res = generate(2, 40, hm_law(2), seed=1)
    ss = start_state(res.packing, res.contacts, res.state)
    d = ss.packing.dim
    rec = Increment(ss.stress, np.zeros((d, d)), 0.0, 1.0, 0.0, 0.0, 0, 0.0, True, "")
    real = np.savez_compressed

    def interrupted(*args, **kwargs):
        _sigint_self()
        time.sleep(0.01)  # (the signal arrives in the middle of the write)
        return real(*args, **kwargs)

    monkeypatch.setattr(np, "savez_compressed", interrupted)
    path = str(tmp_path / "00000.npz")
    with pytest.raises(KeyboardInterrupt):
        save_state(path, ss, DriverState(), rec)
    monkeypatch.setattr(np, "savez_compressed", real)
    back, _ = load_state(path)
    np.testing.assert_array_equal(back.packing.positions, ss.packing.positions)
    assert not os.path.exists(path + ".tmp")


def test_check_raises_a_noted_interrupt_at_once_and_nested_blocks_wait_for_the_outermost(installed):
    steps = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts.compiled():
            for k in range(5):
                interrupts.check()
                steps.append(k)
                if k == 2:
                    with interrupts.compiled():
                        _sigint_self()
                        time.sleep(0.01)
                    steps.append("after inner")  # the inner block does not raise it
    assert steps == [0, 1, 2, "after inner"]


def test_a_system_error_caused_by_an_interrupt_is_an_interrupt():
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("CPUDispatcher(...) returned a result with an exception set") from ki
    except SystemError as exc:
        assert interrupts.is_interrupt(exc)
        with pytest.raises(KeyboardInterrupt):
            interrupts.raise_if_interrupt(exc)
    assert not interrupts.is_interrupt(SystemError("another"))
    interrupts.raise_if_interrupt(ValueError("x"))  # (not an interrupt: nothing raised)


def test_ctrl_c_at_random_moments_of_a_relaxation_run_ends_with_130_and_one_line(tmp_path):
    """SIGINT 0-0.6 s after a relaxation run wrote its first increments, six times: each
    ends with status 130, one line naming the resume, and no traceback."""
    res = generate(3, 60, hm_law(3), seed=2)
    write_packing(str(tmp_path / "p.npz"), res.packing, res.contacts, res.state)
    config = tmp_path / "relax.toml"
    config.write_text("\n".join([
        '[packing]', 'file = "p.npz"',
        '[law]', 'name = "hertz-mindlin"', 'shear_modulus = 2.9e9', 'poisson_ratio = 0.2', 'friction_angle = 15.0',
        '[loading]', f'confinement = {json.dumps(float(abs(np.trace(res.stress)) / 3))}', 'control = "strain"',
        'increment = 5e-5', 'max_axial_strain = 0.2', 'max_increments = 50000',  # (never ends in the test)
        '[solver]', 'methods = ["simulation"]', 'engine = "relaxation"',
        '[output]', 'folder = "run"']) + "\n")
    rng = np.random.default_rng(5)
    for attempt in range(6):
        proc = interruptible([sys.executable, "-m", "granmech.cli", "run", str(config), "--quiet",
                              *(("--resume",) if attempt else ())],
                             cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        hist = tmp_path / "run" / "simulation" / "history.csv"
        start = hist.read_text().count("\n") if hist.exists() else 0
        deadline = time.time() + 600  # (a loaded machine: the interpreter, numba's cache)
        while proc.poll() is None and time.time() < deadline and (
                not hist.exists() or hist.read_text().count("\n") < start + 2):
            time.sleep(0.01)
        assert hist.exists() and hist.read_text().count("\n") >= start + 2, "the run wrote no increment in 600 s"
        time.sleep(float(rng.uniform(0.0, 0.6)))
        assert proc.poll() is None, "the run ended before it was interrupted"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert proc.returncode == 130, err
        assert len(lines) == 1 and lines[0].startswith("granmech: interrupted") and "--resume" in lines[0], err
