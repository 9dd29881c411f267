"""Nightly verification of the Taylor-Green vortex (long; skipped by default).

Run with ``python3 -m pytest -m nightly``. Thresholds are the project's goals for
the corrected scheme (issue "Foundation"): L1 of |v| at or below 1e-3 at nx = 128
and t = 2 (Re = 100), with an observed order of at least one over nx = 32, 64, 128.
The standard scheme is characterised, not held to the goal: its error must simply
be finite and larger than the corrected one's at the finest resolution.
"""

from __future__ import annotations

import pytest

import harness

pytestmark = pytest.mark.nightly


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    out = tmp_path_factory.mktemp("tg_nightly")
    return {s: harness.verify("taylor_green", scheme=s, nx=[32, 64, 128], t_end=2.0, out=out)
            for s in ("standard", "corrected")}


def test_corrected_reaches_goal(studies):
    ds = studies["corrected"]
    assert (ds["status"].values == "ok").all()
    assert float(ds["l1_speed"].values[-1]) <= 1e-3
    assert float(ds["order"].sel(metric="l1_speed")) >= 1.0


def test_corrected_beats_standard(studies):
    std, cor = studies["standard"], studies["corrected"]
    assert float(cor["l1_speed"].values[-1]) < float(std["l1_speed"].values[-1])
