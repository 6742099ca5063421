"""The code reproduces the frozen reference states (tests/reference_states.py says how
they were made and how to regenerate them on purpose)."""

from __future__ import annotations

import numpy as np
import pytest

from reference_states import CASES, FOLDER, FORCE_TOLERANCE, STRESS_TOLERANCE, run_case


@pytest.mark.parametrize("name", CASES)
def test_reference_states_are_reproduced(name):
    """Every increment of the case: the same contacts (pairs and periodic images), the same
    sliding and lost flags, the normal and tangential forces to 1e-8 of the mean normal
    force and the stress to 1e-9 of its largest component."""
    path = FOLDER / f"{name}.npz"
    assert path.exists(), f"{path} is missing: python tests/reference_states.py {name}"
    with np.load(path) as z:
        ref = {k: z[k] for k in z.files}
    got = run_case(name)
    n = int(ref["increments"])
    assert int(got["increments"]) == n and n >= 6
    frictional = not name.startswith("bonded")
    slid = 0
    for k in range(1, n + 1):
        assert np.array_equal(got[f"{k}_pairs"], ref[f"{k}_pairs"]), k
        scale = float(np.abs(ref[f"{k}_normal_force"]).mean())
        for key in ("normal_force", "tangential_force"):
            assert np.abs(got[f"{k}_{key}"] - ref[f"{k}_{key}"]).max() <= FORCE_TOLERANCE * scale, (k, key)
        assert np.array_equal(got[f"{k}_sliding"], ref[f"{k}_sliding"]), k
        assert np.array_equal(got[f"{k}_lost"], ref[f"{k}_lost"]), k
        sig = ref[f"{k}_stress"]
        assert np.abs(got[f"{k}_stress"] - sig).max() <= STRESS_TOLERANCE * np.abs(sig).max(), k
        slid += int(ref[f"{k}_sliding"].sum())
    # the frictional cases exercise sliding (a frozen state without it would check little)
    assert (slid > 0) == frictional
