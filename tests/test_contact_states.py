"""One definition of the contact states (docs/conventions.md, "Contact states"): the
fractions of an increment, the mobilisation histogram, and their history / stage columns."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from granmech.analysis import AT_CONE, MOBILISATION_BINS, contact_states, mobilisation
from granmech.contacts import ContactSet
from granmech.laws.base import ContactState
from granmech.mechanics.system import increment_contact_fractions


def _contacts(pairs, n=6):
    """A ContactSet of the (i, j, shift-x) triples ``pairs`` (geometry irrelevant here)."""
    c = len(pairs)
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    shift = np.zeros((c, 2), dtype=np.int64)
    shift[:, 0] = [p[2] for p in pairs]
    normal = np.tile([1.0, 0.0], (c, 1))
    return ContactSet(i, j, shift, normal, normal, np.zeros(c), np.ones(c), np.ones(c), n)


def _state(fn, sliding, lost):
    c = len(fn)
    return ContactState(np.array(fn, dtype=float), np.zeros((c, 2)), np.array(sliding), np.array(lost))


def test_increment_fractions_count_sliding_lost_and_new_by_pair_and_image():
    """Start: five contacts carry force (0-1, 1-2, 2-3, 3-4 and 0-5 through image +1) and
    one is lost (4-5).  End: 0-1 slid, 1-2 sticks, 2-3 carries none (lost), 3-4 left the
    list (lost), 0-5 is there only through another image (so lost, and its image new),
    4-5 carries force again (new), 1-3 is new.  Of the five: sliding 1/5, lost 3/5,
    new 3/5."""
    start = _contacts([(0, 1, 0), (1, 2, 0), (2, 3, 0), (3, 4, 0), (0, 5, 1), (4, 5, 0)])
    st0 = _state([1, 1, 1, 1, 1, 0], [False] * 6, [False] * 5 + [True])
    end = _contacts([(0, 1, 0), (1, 2, 0), (2, 3, 0), (0, 5, -1), (4, 5, 0), (1, 3, 0)])
    st1 = _state([1, 1, 0, 1, 1, 1], [True, False, False, False, False, False],
                 [False, False, True, False, False, False])
    sliding, lost, new = increment_contact_fractions(start, st0, end, st1)
    assert (sliding, lost, new) == pytest.approx((0.2, 0.6, 0.6), abs=1e-15)
    # no force-carrying contact at the start: zeros, not a division by zero
    assert increment_contact_fractions(start, _state([0] * 6, [False] * 6, [True] * 6), end, st1) == (0, 0, 0)


def test_mobilisation_histogram_and_the_cone_count():
    """|f_t| / (mu f_n) per contact, NaN without a normal force; the histogram's bins are
    fractions of the contacts with a normal force (summing to 1, the last bin closed at 1),
    and the DEM codes' count takes mobilisations of at least 0.999."""
    mu = 0.5
    fn = np.array([2.0, 2.0, 2.0, 2.0, 0.0, 2.0])
    ft = np.zeros((6, 3))
    ft[:, 1] = mu * fn * np.array([0.0, 0.05, 0.998, 1.0, 0.0, 0.55])
    m = mobilisation(fn, ft, mu)
    np.testing.assert_allclose(m[[0, 1, 2, 3, 5]], [0.0, 0.05, 0.998, 1.0, 0.55], rtol=1e-15)
    assert np.isnan(m[4])
    states = contact_states(fn, ft, np.array([False, False, False, True, False, False]), mu)
    hist = np.array(states["mobilisation"])
    assert len(hist) == MOBILISATION_BINS and hist.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(hist, [0.4, 0, 0, 0, 0, 0.2, 0, 0, 0, 0.4])
    assert states["at_cone"] == pytest.approx(1 / 5) and AT_CONE == 0.999
    assert states["sliding"] == pytest.approx(1 / 5)


def test_a_run_reports_the_contact_states_in_its_history_and_stages(tmp_path):
    """``granmech run`` of a frictional packing: every history row has the fractions of the
    increment (``sliding_fraction``, ``lost_fraction``, ``new_fraction``) recomputed here
    from the increment files by the one definition, the mobilisation histogram (summing to
    1) and the cone count at least the sliding share; stages.json has the same
    ``contact_states`` at its stages."""
    from conftest import generate, hm_law
    from granmech.io import write_packing
    from granmech.study.run_analysis import analyze_run
    from granmech.runs.folder import load_state
    from test_runs import _cli, _raw, _toml

    res = generate(2, 40, hm_law(2), seed=2)
    packing_file = tmp_path / "p.npz"
    write_packing(str(packing_file), res.packing, res.contacts, res.state)
    raw = _raw(packing_file, "run", max_stress_ratio=1.6)
    raw["solver"] = {"methods": ["simulation"]}
    raw["output"].update(vtk=False, checkpoint_every=1)
    (tmp_path / "run.toml").write_text(_toml(raw))
    proc = _cli(tmp_path / "run.toml")
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    mdir = tmp_path / "run" / "simulation"
    with open(mdir / "history.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 5
    previous = load_state(str(mdir / "increments" / "00000.npz"))[0]
    slid = 0.0
    for r in rows:
        ss = load_state(str(mdir / "increments" / f"{int(r['increment']):05d}.npz"))[0]
        expected = increment_contact_fractions(previous.contacts, previous.contact_state, ss.contacts,
                                               ss.contact_state)
        got = tuple(float(r[k]) for k in ("sliding_fraction", "lost_fraction", "new_fraction"))
        assert got == pytest.approx(expected, abs=1e-15), (r["increment"], r["message"], r["iterations"])
        hist = [float(r[f"mobilisation_{k}"]) for k in range(MOBILISATION_BINS)]
        assert sum(hist) == pytest.approx(1.0)
        on = ss.contact_state.normal_force > 0
        share = float(ss.contact_state.sliding[on].mean())
        assert float(r["at_cone_fraction"]) >= share - 1e-12  # a sliding contact is on the cone
        slid = max(slid, share)
        previous = ss
    assert slid > 0  # the path slides (the check above is not vacuous)
    stages = analyze_run(str(tmp_path / "run"))["simulation"]
    stored = json.loads((mdir / "stages.json").read_text())
    for key, stage in stages.items():
        cstates = stored[key]["contact_states"]
        assert cstates == stage["contact_states"] and sum(cstates["mobilisation"]) == pytest.approx(1.0)
