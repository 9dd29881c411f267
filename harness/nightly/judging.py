"""The nightly metrics of an entry and their verdicts against thresholds and baseline.

Metrics (one row each in the table and in the history)
    ``<entry>.<norm>@dp=<dp>`` the L1 at every resolution (threshold: the finest only),
    ``<entry>.order(<norm>)``, ``<entry>.throughput`` (particle-steps per second of
    all the entry's runs together) and ``<entry>.failed_runs`` (runs not ``ok``; must
    be 0). A comparison adds the variant: ``<entry>.<variant>.<norm>@dp=<dp>``.

Verdicts
    An L1 fails above its ``max_l1`` or above ``(1 + l1_tolerance)`` times the
    baseline's value; an order fails below its ``min_order`` or more than
    ``order_tolerance`` below the baseline's; the throughput fails when the
    baseline's is more than ``max_slowdown`` times tonight's (only against a
    baseline from this host, unless ``throughput_same_host_only = false``); a metric
    without a value (a failed run, an order from too few runs) fails where it has a
    threshold or a baseline value. Cached runs keep the throughput they were
    measured with. With ``--accept`` the comparisons with the old baseline are only
    noted (the night replaces it), the absolute thresholds still hold, and the
    baseline becomes tonight's metrics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .suite import Entry

__all__ = ["Metric", "entry_metrics", "judge"]


@dataclass
class Metric:
    id: str
    entry: str
    kind: str  # l1 | order | throughput | failed_runs
    value: float
    unit: str = ""
    max: float | None = None      # absolute thresholds
    min: float | None = None
    baseline: float | None = None
    baseline_rule: str = ""       # how tonight compares with the baseline
    verdict: str = "pass"
    note: str = ""
    #: parameters of the check against the baseline
    tolerance: float = 0.0
    max_slowdown: float | None = None

    @property
    def threshold_text(self) -> str:
        parts = []
        if self.max is not None:
            parts.append(f"<= {self.max:.3g}")
        if self.min is not None:
            parts.append(f">= {self.min:.3g}")
        if self.kind == "throughput" and self.max_slowdown is not None:
            parts.append(f"slowdown <= {self.max_slowdown:g}x")
        return ", ".join(parts) or "-"


def entry_metrics(entry: Entry, datasets: dict[str, Any], runs: list) -> list[Metric]:
    """Metrics of one entry from its study/comparison Dataset(s)."""
    out: list[Metric] = []
    for lab in entry.labels:
        ds = datasets[lab]
        prefix = entry.name if entry.kind == "study" else f"{entry.name}.{lab}"
        dps = ds["dp"].values
        finest = len(dps) - 1  # sorted coarse to fine
        for n in entry.norms:
            for i, d in enumerate(dps):
                ok = str(ds["status"].values[i]) == "ok"
                v = float(ds[n].values[i]) if ok else math.nan
                out.append(Metric(f"{prefix}.{n}@dp={d:g}", entry.name, "l1", v, "1",
                                  max=entry.max_l1.get(n) if i == finest else None,
                                  baseline_rule="relative", tolerance=entry.l1_tolerance))
        if len(dps) >= 2:
            for n in entry.norms:
                o = float(ds["order"].sel(metric=n))
                out.append(Metric(f"{prefix}.order({n})", entry.name, "order", o, "1",
                                  min=entry.min_order.get(n), baseline_rule="absolute",
                                  tolerance=entry.order_tolerance))
    steps = sum(float(r.attrs.get("n_particles", 0)) * float(r.attrs.get("steps", 0))
                for r in runs if r.status == "ok")
    wall = sum(float(r.attrs.get("wall_time", 0.0)) for r in runs if r.status == "ok")
    thr = steps / wall if wall > 0 else math.nan
    out.append(Metric(f"{entry.name}.throughput", entry.name, "throughput", thr,
                      "particle-steps s-1", baseline_rule="ratio",
                      max_slowdown=entry.max_slowdown))
    bad = [r for r in runs if r.status != "ok"]
    note = "; ".join(f"{r.spec.variant or r.spec.scheme} dp={r.spec.dp:g} {r.status}: "
                     f"{r.reason}" for r in bad[:3])
    out.append(Metric(f"{entry.name}.failed_runs", entry.name, "failed_runs",
                      float(len(bad)), "runs", max=0.0, note=note))
    return out


def judge(m: Metric, baseline: dict[str, dict] | None, same_host: bool,
          accept: bool = False) -> Metric:
    """Set ``m.verdict`` (pass / FAIL) and its note from thresholds and the baseline."""
    reasons = []
    v = m.value
    finite = v is not None and math.isfinite(v)
    if m.max is not None and not (finite and v <= m.max):
        reasons.append(f"above the largest allowed {m.max:.3g}" if finite else "no value")
    if m.min is not None and not (finite and v >= m.min):
        reasons.append(f"below the smallest allowed {m.min:.3g}" if finite else "no value")
    b = (baseline or {}).get(m.id)
    soft = []  # baseline checks (informational when accepting)
    if b is not None and b.get("value") is not None and math.isfinite(float(b["value"])):
        bv = float(b["value"])
        m.baseline = bv
        if m.baseline_rule == "relative":
            limit = bv * (1.0 + m.tolerance) + 1e-14
            if not finite:
                soft.append("no value (baseline has one)")
            elif v > limit:
                soft.append(f"{v / bv:.2f}x the baseline (allowed {1 + m.tolerance:.2f}x)"
                            if bv > 0 else "above the baseline")
        elif m.baseline_rule == "absolute":
            if not finite:
                soft.append("no value (baseline has one)")
            elif v < bv - m.tolerance:
                soft.append(f"dropped {bv - v:.3f} below the baseline (allowed {m.tolerance:g})")
        elif m.baseline_rule == "ratio" and m.max_slowdown is not None:
            if same_host:
                if not finite or v <= 0:
                    soft.append("no throughput")
                elif bv / v > m.max_slowdown:
                    soft.append(f"{bv / v:.2f}x slower than the baseline "
                                f"(allowed {m.max_slowdown:g}x)")
            else:
                m.note = (m.note + "; " if m.note else "") + \
                    "baseline from another host: slowdown not gated"
    if accept and soft:
        m.note = (m.note + "; " if m.note else "") + "accepted: " + "; ".join(soft)
        soft = []
    reasons += soft
    if reasons:
        m.verdict = "FAIL"
        m.note = "; ".join(reasons) + (f"; {m.note}" if m.note else "")
    else:
        m.verdict = "pass"
    return m
