""".ci/run: exactly the README's test command, and a run that tested nothing fails.

Facts: the README shows two commands, the second installs and runs every test
(``--all``), and .ci/run holds it verbatim; with ``pip`` and ``python`` replaced by
stand-ins that exit with a chosen status, .ci/run passes pytest's success and failure
through and turns its "no tests collected" (exit status 5) into a failure with one line.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _readme_test_command() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Two commands", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"^    (\S.*)$", section, flags=re.MULTILINE)
    assert len(commands) == 2, commands
    return commands[1]


def test_ci_runs_exactly_the_readmes_test_command():
    command = _readme_test_command()
    assert command == 'pip install ".[test]" && python -m pytest --all -n auto --dist loadfile'
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    assert command in lines


@pytest.mark.parametrize("pytest_status, expected", [(0, 0), (1, 1), (5, 1)])
def test_ci_fails_when_pytest_collects_nothing(tmp_path, pytest_status, expected):
    (tmp_path / ".ci").mkdir()
    shutil.copy(ROOT / ".ci" / "run", tmp_path / ".ci" / "run")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, status in (("pip", 0), ("python", pytest_status)):
        (bin_dir / name).write_text(f"#!/bin/sh\necho {name} \"$@\" >> \"{tmp_path}/calls\"\nexit {status}\n")
        (bin_dir / name).chmod(0o755)
    proc = subprocess.run(["bash", str(tmp_path / ".ci" / "run")], capture_output=True, text=True,
                          env={**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"})
    assert proc.returncode == expected, proc.stderr
    assert (tmp_path / "calls").read_text().splitlines() == ["pip install .[test]",
                                                                "python -m pytest --all -n auto --dist loadfile"]
    if pytest_status == 5:
        assert proc.stderr == "ci: failed: pytest collected no tests (exit status 5), so nothing was tested\n"
    else:
        assert proc.stderr == ""
