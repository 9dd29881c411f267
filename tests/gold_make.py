"""Writes the gold files of tests/test_gold.py: the reference backend's state after a few
steps of fixed cases, one small netCDF file each (tests/data/gold/).

    python tests/gold_make.py          # only after a change meant to alter the results
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import xarray as xr

from harness.resolve import make_spec
from harness.runner import run_spec

OUT = Path(__file__).resolve().parent / "data" / "gold"
FIELDS = ("x", "z", "u", "w", "p", "rho")
SHORT_FLUME = {"flume_length": 2.0, "probe_x": 1.0, "ramp_periods": 0.0}

#: name -> keyword arguments of make_spec
CASES = {
    "tg_standard": dict(case="taylor_green", scheme="standard", nx=16, t_end=0.05,
                        overrides={"perturbation": 0.1}),
    "tg_corrected": dict(case="taylor_green", scheme="corrected", nx=16, t_end=0.05,
                         overrides={"perturbation": 0.1}),
    "wm_SS": dict(case="wavemaker", scheme=None, variant="SS", dp=0.1, t_end=0.1,
                  overrides=SHORT_FLUME),
    "wm_case4": dict(case="wavemaker", scheme=None, variant="case4", dp=0.1, t_end=0.1,
                     overrides=SHORT_FLUME),
}


def final_state(name: str, **params) -> xr.Dataset:
    """The last snapshot and the step count of case ``name`` on the reference backend
    (``params``: scheme parameters over the case's, e.g. ``fastmath="off"``)."""
    kw = dict(CASES[name])
    kw["overrides"] = {**kw.get("overrides", {}), **params}
    spec = make_spec(kw.pop("case"), kw.pop("scheme") or "auto", output_times=(kw["t_end"],),
                     **kw)
    res = run_spec(spec, "numba")
    assert res.status == "ok", (name, res.reason)
    tree = res.tree
    ds = xr.Dataset({f: ("particle", np.asarray(tree[f].values[-1], np.float64))
                     for f in FIELDS})
    ds.attrs.update(case=name, steps=int(tree.attrs["steps"]),
                    t_reached=float(tree.attrs["t_reached"]))
    return ds


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    for name in sys.argv[1:] or CASES:
        final_state(name).to_netcdf(OUT / f"{name}.nc")
        print(name, (OUT / f"{name}.nc").stat().st_size, "bytes")
