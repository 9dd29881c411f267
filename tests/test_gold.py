"""The reference backend against small gold files: its state after a few steps of four
fixed cases (Taylor-Green and a 2 m flume, both schemes) as written by
``tests/gold_make.py`` right after the physics was rewritten once for every backend
(a rewrite whose results were bit-identical to the code before it on seven TG and
wavemaker runs of both CPU backends). A change to any equation, its order of
operations or the time loop shows here; rewrite the gold files only for a change meant
to alter the results, and say so in its commit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from tests.gold_make import CASES, FIELDS, final_state

GOLD = Path(__file__).resolve().parent / "data" / "gold"
#: relative to each field's largest magnitude: round-off between machines and compilers
#: and of later changes that reordered a few operations (measured 2026-12-23, largest
#: field difference per file: 6.4e-14 to 1.6e-13, both with the default fast-math loops
#: and with the exact ones, ``fastmath=off``), far below any change of the physics (a
#: 1e-9 change of one field is caught, below)
RTOL = 1e-11


def differences(gold: xr.Dataset, got: xr.Dataset) -> dict[str, float]:
    """max |got - gold| / max |gold| per field, and the step counts' difference."""
    out = {f: float(np.max(np.abs(got[f].values - gold[f].values))
                    / max(float(np.max(np.abs(gold[f].values))), 1e-300)) for f in FIELDS}
    out["steps"] = float(abs(int(got.attrs["steps"]) - int(gold.attrs["steps"])))
    return out


def test_the_comparison_catches_a_change_of_one_part_in_a_billion():
    gold = xr.open_dataset(GOLD / "tg_corrected.nc").load()
    changed = gold.copy(deep=True)
    changed["u"] = changed["u"] * (1.0 + 1e-9)
    assert differences(gold, changed)["u"] > RTOL
    assert max(differences(gold, gold).values()) == 0.0


@pytest.mark.parametrize("name", sorted(CASES))
def test_reference_reproduces_its_gold_file(name):
    with xr.open_dataset(GOLD / f"{name}.nc") as gold:
        gold = gold.load()
    got = final_state(name)
    assert got.sizes["particle"] == gold.sizes["particle"]
    diff = differences(gold, got)
    assert diff.pop("steps") == 0.0, "another number of steps"
    bad = {f: d for f, d in diff.items() if d > RTOL}
    assert not bad, f"{name}: fields off the gold file (relative): {bad}"

