"""The limits of counts on the command line: the number each help states is accepted
(and the work begins), one below is refused with a message that states the same number."""

from __future__ import annotations

import re

import pytest

from conftest import cli_result
from granmech.cli import build_parser
from granmech.errors import GranmechError


class Began(Exception):
    """Raised by the monkeypatched expensive part: the argument checks passed."""


def _help(command: str, option: str) -> str:
    """The help of ``option`` of ``command``, on one line."""
    sub = build_parser().commands[command]
    action = next(a for a in sub._actions if option in a.option_strings)
    return " ".join(action.help.split())


def _stated(command: str, option: str, pattern: str) -> list[int]:
    match = re.search(pattern, _help(command, option))
    assert match, _help(command, option)
    return [int(g) for g in match.groups()]


def _refused(capsys, argv, number: int) -> str:
    rc, out, err = cli_result(capsys, *argv)
    assert rc == 2 and out == "" and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1
    assert re.search(rf"\b{number}\b", err), err
    return err


def _began(monkeypatch, target: str, argv) -> dict:
    """Run the command with ``target`` replaced by a recorder; its keyword arguments."""
    seen = {}

    def record(*args, **kwargs):
        seen.update(kwargs, args=args)
        raise Began

    monkeypatch.setattr(target, record)
    from granmech.cli import main

    with pytest.raises(Began):
        main([str(a) for a in argv])
    return seen


# ---------------------------------------------------------------- pack --n
PACK = ["--diameter", "1e-3", "--pressure", "1e3", "--law", "bonded", "--kn", "1e6", "--ks", "5e5", "--quiet"]


def test_pack_n_of_one_size_disks_and_spheres(capsys, monkeypatch, tmp_path):
    """'at least 2; ... (one size: 6 disks, 16 spheres)': 6 and 16 begin, 5 and 15 are
    refused with 6 and 16; below the absolute 2, argparse says 2."""
    least, disks, spheres = _stated("pack", "--n", r"at least (\d+);.*one size: (\d+) disks, (\d+) spheres")
    out = tmp_path / "p.npz"
    for dim, n in ((2, disks), (3, spheres)):
        _refused(capsys, ["pack", "--dim", dim, "--n", n - 1, *PACK, "-o", out], n)
        seen = _began(monkeypatch, "granmech.generation.compaction.generate_packing",
                      ["pack", "--dim", dim, "--n", n, *PACK, "-o", out])
        assert seen["args"][:2] == (n, dim)
    err = _refused(capsys, ["pack", "--dim", 2, "--n", least - 1, *PACK, "-o", out], least)
    assert "--n" in err
    assert not out.exists()


def test_pack_n_of_other_sizes_is_said_exactly(capsys, monkeypatch, tmp_path):
    """Two sizes 1:2, half each, and preset A's spread: the least count is computed for
    these sizes, stated in the refusal, and accepted."""
    from granmech.generation.compaction import make_radii
    from granmech.generation.feasibility import minimum_particles

    two = minimum_particles(2, lambda m: make_radii(m, 2, 1e-3, 0.5, 0.5))
    out = tmp_path / "p.npz"
    options = ["pack", "--dim", 2, "--size-ratio", 0.5, "--small-fraction", 0.5, *PACK, "-o", out]
    err = _refused(capsys, [*options, "--n", two - 1], two)
    assert f"at least {two} of these particles" in err
    _began(monkeypatch, "granmech.generation.compaction.generate_packing", [*options, "--n", two])
    from granmech.generation.presets import get_preset

    pre = get_preset("A")
    a = minimum_particles(2, lambda m: pre.radii(0, m), pre.initial_fraction)
    assert a > 6  # (its start cell is denser than the default, its largest disk larger)
    _refused(capsys, ["pack", "--preset", "A", "--n", a - 1, "--quiet", "-o", out], a)
    _began(monkeypatch, "granmech.generation.compaction.generate_packing", ["pack", "--preset", "A", "--n", a, "--quiet",
                                                                  "-o", out])


def test_the_generators_own_refusal_states_a_count_that_it_accepts():
    from granmech.generation.compaction import generate_packing, make_radii
    from granmech.laws import make_law

    law = make_law("bonded", kn=1e6, ks=5e5)
    with pytest.raises(GranmechError, match=r"use at least (\d+) particles") as refusal:
        generate_packing(10, 3, make_radii(10, 3, 1e-3), law, 1e3)
    n = int(re.search(r"use at least (\d+)", str(refusal.value)).group(1))
    assert n == 16
    with pytest.raises(GranmechError, match="use at least 16"):
        generate_packing(n - 1, 3, make_radii(n - 1, 3, 1e-3), law, 1e3)


# ---------------------------------------------------------------- reproduce
def test_reproduce_particles(capsys, monkeypatch, tmp_path):
    least, disks, spheres = _stated("reproduce", "--particles",
                                    r"at least (\d+); the disks of A and B at least (\d+), the spheres of C at "
                                    r"least (\d+)")
    from granmech.generation.presets import STUDY_MIN_PARTICLES

    assert (disks, spheres) == (STUDY_MIN_PARTICLES[2], STUDY_MIN_PARTICLES[3]) and least == min(disks, spheres)
    out = tmp_path / "study"
    _refused(capsys, ["reproduce", "--quick", "--particles", least - 1, "--quiet", "--out", out], least)
    seen = _began(monkeypatch, "granmech.study.reproduce.reproduce",
                  ["reproduce", "--quick", "--particles", least, "--quiet", "--out", out])
    assert seen["particles"] == least
    monkeypatch.undo()
    from granmech.study.reproduce import reproduce

    with pytest.raises(GranmechError, match=rf"--particles must be at least {least}\b"):
        reproduce(str(tmp_path / "api"), quick=True, particles=least - 1)


def test_reproduce_sizes(capsys, monkeypatch, tmp_path):
    count, least = _stated("reproduce", "--sizes", r"list of at least (\d+) .*a number of particles, at least (\d+)")
    out = tmp_path / "sizes"
    _refused(capsys, ["reproduce", "--sizes", f"paper,{least - 1}", "--quiet", "--out", out], least)
    fewer = ",".join(["paper"] + [str(1000 + k) for k in range(count - 2)])  # count - 1 sizes
    _refused(capsys, ["reproduce", "--sizes", fewer, "--quiet", "--out", out], count)
    sizes = ",".join(["paper", str(least)] + [str(1000 + k) for k in range(count - 2)])
    seen = _began(monkeypatch, "granmech.study.sizes.reproduce_sizes", ["reproduce", "--sizes", sizes, "--quiet",
                                                                      "--out", out])
    assert seen["args"][1] == [None, least] + [1000 + k for k in range(count - 2)]


def test_reproduce_seeds(capsys, monkeypatch, tmp_path):
    least, most = _stated("reproduce", "--seeds", r"at least (\d+), at most (\d+) seeds")
    out = tmp_path / "ens"
    fewer = ",".join(map(str, range(least - 1)))  # least - 1 seeds
    _refused(capsys, ["reproduce", "--seeds", fewer, "--quiet", "--out", out], least)
    _refused(capsys, ["reproduce", "--seeds", f"0-{most}", "--quiet", "--out", out], most)
    for text, count in ((f"0-{least - 1}", least), (f"0-{most - 1}", most)):
        seen = _began(monkeypatch, "granmech.ensembles.seeds.reproduce_seeds", ["reproduce", "--seeds", text, "--quiet",
                                                                          "--out", out])
        assert len(seen["args"][1]) == count


# ---------------------------------------------------------------- the study at its minimum
@pytest.mark.parametrize("letter", ["A", "B", "C"])
def test_the_studys_packings_generate_at_the_stated_minimum(letter):
    """``reproduce --particles N`` at the least N its help states: each letter's packing
    (its first case's, as the study makes it) is generated, C's spheres raised to theirs."""
    from granmech.generation.presets import STUDY_MIN_PARTICLES, get_preset
    from granmech.study.reproduce import Case, _generate

    least = min(STUDY_MIN_PARTICLES.values())
    pre, law, packing, contacts, state, info = _generate(Case(letter, "hertz-mindlin"), 0, least)
    assert packing.n_particles == max(least, STUDY_MIN_PARTICLES[get_preset(letter).dim])
    assert contacts.n_contacts > packing.n_particles
