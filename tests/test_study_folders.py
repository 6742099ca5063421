"""A study's folder has a run's contract (granmech.runtime.folders): refuse, resume, overwrite.

Before (measured on the landed code): ``reproduce`` on a folder of other files, or on a
finished study, recomputed everything and overwrote report.html; an interrupted study
started again from zero.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from granmech import cli
from granmech.errors import GranmechError
from granmech.runtime.folders import MARKER
from granmech.study.reproduce import Case, reproduce

#: a minute of CPU in all (three small studies): run by ``python -m pytest --all`` (CI)
pytestmark = pytest.mark.slow

#: Two cheap cases (bonded B and C at 16 particles, quick): about 25 s here
CASES = (Case("B", "bonded"), Case("C", "bonded"))
OPTIONS = dict(quick=True, particles=16, cases=CASES, beyond=False)


def _files(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``folder``: its bytes and its modification time (ns)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            out[str(path.relative_to(folder))] = (path.read_bytes(), path.stat().st_mtime_ns)
    return out


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> tuple[Path, dict]:
    """The two-case study, uninterrupted."""
    out = tmp_path_factory.mktemp("whole") / "study"
    return out, reproduce(str(out), **OPTIONS)


def test_an_interrupted_study_resumes_keeping_its_finished_case_bit_for_bit(tmp_path, whole):
    out = tmp_path / "study"

    def stop_at_second_case(message, fraction=None):
        if message.startswith("[2/"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        reproduce(str(out), progress=stop_at_second_case, **OPTIONS)
    first = {k: v for k, v in _files(out).items() if "B-bonded" in k}
    assert any(k.startswith("runs/B-bonded/") for k in first) and any(k.startswith("figures/") for k in first)
    assert not (out / "report.html").exists()
    # without --resume or --overwrite: refused, nothing touched
    with pytest.raises(GranmechError, match="holds a study already: add --resume"):
        reproduce(str(out), **OPTIONS)
    # with other settings: refused, naming them
    with pytest.raises(GranmechError, match=r"other settings \(particles differ\)"):
        reproduce(str(out), resume=True, **{**OPTIONS, "particles": 20})
    seen = []
    summary = reproduce(str(out), resume=True, progress=lambda m, f=None: seen.append(m), **OPTIONS)
    assert any("B-bonded: finished before: kept" in m for m in seen)
    after = _files(out)
    assert {k: after[k] for k in first} == first  # bytes and modification times: not rewritten
    # the resumed study is the uninterrupted one: every claim and table the same
    _, reference = whole
    assert [(c["key"], c["verdict"], c["measured"]) for c in summary["claims"]] == \
        [(c["key"], c["verdict"], c["measured"]) for c in reference["claims"]]
    assert summary["table1"] == reference["table1"] and summary["table3"] == reference["table3"]
    for name in ("runs/C-bonded/simulation/history.csv", "runs/B-bonded/simulation/history.csv"):
        assert (out / name).read_bytes() == (whole[0] / name).read_bytes()
    # a resume of the finished study recomputes no case and keeps every case's file
    again = reproduce(str(out), resume=True, **OPTIONS)
    kept = _files(out)
    assert all(kept[k] == after[k] for k in after if k.startswith(("runs/", "packings/", "figures/")))
    assert again["claims"] == summary["claims"]


def test_a_folder_of_other_files_is_refused_even_with_overwrite(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("my work")
    for flags in ({}, {"overwrite": True}, {"resume": True}):
        with pytest.raises(GranmechError, match=r"holds files that are not a granmech study's \(thesis.tex\)"):
            reproduce(str(out), **OPTIONS, **flags)
    assert sorted(os.listdir(out)) == ["thesis.tex"]


def test_overwrite_replaces_only_what_a_study_writes(tmp_path, whole):
    out = tmp_path / "study"
    import shutil

    shutil.copytree(whole[0], out)
    (out / "runs" / "B-bonded" / "simulation" / "history.csv").write_text("damaged")
    summary = reproduce(str(out), overwrite=True, **OPTIONS)
    assert [c["verdict"] for c in summary["claims"]] == [c["verdict"] for c in whole[1]["claims"]]
    assert (out / "runs" / "B-bonded" / "simulation" / "history.csv").read_bytes() == \
        (whole[0] / "runs" / "B-bonded" / "simulation" / "history.csv").read_bytes()


def test_a_damaged_record_and_a_study_of_an_earlier_version_are_one_line(tmp_path, whole):
    import shutil

    out = tmp_path / "study"
    shutil.copytree(whole[0], out)
    (out / MARKER).write_text("{not json")
    with pytest.raises(GranmechError, match="is damaged .* use --overwrite"):
        reproduce(str(out), resume=True, **OPTIONS)
    (out / MARKER).unlink()  # (an earlier version's study: no record)
    with pytest.raises(GranmechError, match="without its record .* use --overwrite"):
        reproduce(str(out), resume=True, **OPTIONS)


def test_a_study_another_process_works_in_is_refused(tmp_path):
    out = tmp_path / "busy"
    code = ("import sys, time; from granmech.runtime.locking import folder_lock\n"
            "with folder_lock(sys.argv[1]):\n    print('locked', flush=True); time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        with pytest.raises(GranmechError, match=rf"in use by another granmech process \(pid {proc.pid}"):
            reproduce(str(out), **OPTIONS)
    finally:
        proc.kill()
        proc.wait()


def test_the_cli_says_how_to_resume_an_interrupted_study(tmp_path, monkeypatch, capsys):
    import granmech.study.reproduce as rep

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rep, "_study", interrupted)
    code = cli.main(["reproduce", "--quick", "--out", str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 130
    assert err == (f'granmech: interrupted; the finished cases are saved: resume with "granmech reproduce --quick '
                   f'--out {tmp_path / "s"} --quiet --resume"')
    assert cli.main(["reproduce", "--quick", "--out", str(tmp_path / "s"), "--resume", "--overwrite"]) == 2
    assert "give one" in capsys.readouterr().err
