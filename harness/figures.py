"""Figures of the report, drawn with matplotlib's object-oriented API on Agg.

Every function takes plain arrays (or a small dataclass of them) and returns a
:class:`matplotlib.figure.Figure` that is not registered with pyplot, so nothing
here touches a global backend or a display; :func:`to_png` renders a figure to
PNG bytes. The report module (:mod:`harness.report`) decides what to draw; this
module only draws it.

* :func:`convergence` -- log-log L1 against dp, one line per study or variant,
  the fitted ``C dp^p`` with its 95 % confidence band and a slope-one reference
  (the paper's Figs. 3-4);
* :func:`probe_series` -- probe time series against theory, settled window shaded;
  one code's or several codes' on one axis;
* :func:`particle_snapshot` -- particles coloured by speed and by pressure with
  fluid, free-surface, wall and piston particles told apart (the paper's Fig. 2);
* :func:`taylor_green_decay` -- peak speed against ``U e^{bt}``;
* :func:`throughput` -- particle-steps per second against particle count;
* :func:`benchmark_medians` -- pytest-benchmark medians with their IQR;
* :func:`metric_history` -- each nightly metric over the nights, with its threshold.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from matplotlib import colors as mcolors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

__all__ = [
    "ConvergenceSeries",
    "DecaySeries",
    "ProbeLine",
    "ThroughputSeries",
    "benchmark_medians",
    "convergence",
    "metric_history",
    "particle_snapshot",
    "probe_series",
    "taylor_green_decay",
    "throughput",
    "to_png",
]

#: resolution of the PNGs (pixels per inch); figures are sized for a ~1200 px page
DPI = 100


def to_png(fig: Figure, dpi: int = DPI) -> bytes:
    """Render *fig* to PNG bytes with the Agg canvas."""
    if fig.canvas is None or not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def _colours(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(max(n, 1))]


_LINESTYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "h")


def _tidy_log_axis(axis, values) -> None:
    """Plain numbers on a log axis; no minor labels when it spans more than a decade
    (they would collide)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size and v.max() / v.min() > 10.0:
        axis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
        axis.set_minor_formatter(NullFormatter())


def _finite_positive(a) -> np.ndarray:
    a = np.asarray(a, float)
    return np.isfinite(a) & (a > 0)


# --------------------------------------------------------------------------
# convergence (Figs. 3-4)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class ConvergenceSeries:
    """One line of a convergence plot.

    ``dp`` and ``err`` are the points; ``used`` marks those that entered the fit
    (finished ``ok``, finite and positive). ``order``/``ci_low``/``ci_high`` are
    the fitted slope and its 95 % interval, ``constant`` the C of ``C dp^p``
    (all NaN when there was no fit).
    """

    label: str
    dp: np.ndarray
    err: np.ndarray
    used: np.ndarray
    order: float = math.nan
    ci_low: float = math.nan
    ci_high: float = math.nan
    constant: float = math.nan


def convergence(title: str, ylabel: str, series: Sequence[ConvergenceSeries]) -> Figure:
    """Log-log error against dp, one line per series, with fit, band and slope 1."""
    many = len(series) > 6
    fig = Figure(figsize=(9.0 if many else 6.4, 4.6), layout="constrained")
    ax = fig.add_subplot()
    cols = _colours(len(series))
    all_x, all_y = [], []
    for i, s in enumerate(series):
        c = cols[i]
        dp, err = np.asarray(s.dp, float), np.asarray(s.err, float)
        good = _finite_positive(err) & _finite_positive(dp)
        used = np.asarray(s.used, bool) & good
        marker = _MARKERS[i % len(_MARKERS)]
        if np.isfinite(s.order):
            lab = f"{s.label}: p = {s.order:.2f}"
            if np.isfinite(s.ci_low) and np.isfinite(s.ci_high):
                lab += f" [{s.ci_low:.2f}, {s.ci_high:.2f}]"
        else:
            lab = f"{s.label} (no fit)"
        ax.plot(dp[used], err[used], marker=marker, ls="none", color=c, ms=6, label=lab)
        rest = good & ~used
        if rest.any():  # e.g. a diverged run that still has a norm
            ax.plot(dp[rest], err[rest], marker=marker, ls="none", mfc="none", color=c, ms=6)
        all_x.extend(dp[good])
        all_y.extend(err[good])
        if used.sum() >= 2 and np.isfinite(s.order) and np.isfinite(s.constant):
            lx = np.log(dp[used])
            x0, x1 = lx.min(), lx.max()
            pad = 0.06 * (x1 - x0)
            xs = np.exp(np.linspace(x0 - pad, x1 + pad, 50))
            ls = _LINESTYLES[(i // len(cols)) % len(_LINESTYLES)] if len(series) > 10 else "-"
            ax.plot(xs, s.constant * xs ** s.order, color=c, lw=1.4, ls=ls)
            if np.isfinite(s.ci_low) and np.isfinite(s.ci_high):
                # slopes at the interval's ends, pivoting about the centroid of the fit
                xm = float(lx.mean())
                ym = math.log(s.constant) + s.order * xm
                lo = np.exp(ym + s.ci_low * (np.log(xs) - xm))
                hi = np.exp(ym + s.ci_high * (np.log(xs) - xm))
                ax.fill_between(xs, np.minimum(lo, hi), np.maximum(lo, hi), color=c,
                                alpha=0.15 if len(series) <= 3 else 0.07, lw=0)
    if all_x:
        xs = np.array(all_x)
        ys = np.array(all_y)
        xr = np.array([xs.min(), xs.max()])
        if xr[1] == xr[0]:
            xr = xr * np.array([0.8, 1.25])
        # slope-one reference, drawn below the data through the coarsest dp
        y_anchor = 0.5 * ys.min()
        ax.plot(xr, y_anchor * (xr / xr[1]), color="0.35", ls=":", lw=1.5, label="slope 1")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _tidy_log_axis(ax.xaxis, all_x)
    ax.set_xlabel("particle spacing dp [m]")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=11)
    ax.grid(True, which="major", alpha=0.35)
    ax.grid(True, which="minor", alpha=0.12)
    handles, labels = ax.get_legend_handles_labels()
    if labels:
        if many:
            ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                      borderaxespad=0.0, frameon=False)
        else:
            ax.legend(fontsize=8, loc="best", framealpha=0.85)
    return fig


# --------------------------------------------------------------------------
# probes
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class ProbeLine:
    """One code's series on a probe panel: its label, sample times and values."""

    label: str
    t: np.ndarray
    values: np.ndarray


def probe_series(title: str, t: np.ndarray, panels: Sequence[dict],
                 window: tuple[float, float] | None = None) -> Figure:
    """Probe time series against theory.

    *panels* is a list of rows; each row is a dict with ``label`` (y axis),
    ``columns`` (a list of ``(column title, simulated, reference)``). ``simulated``
    is one array on the times *t*, or a sequence of :class:`ProbeLine` (several codes
    on one axis, each on its own times, each in its own colour); ``reference`` is on
    *t* (or None). The settled window ``(start, end)`` is shaded when given.
    """
    nrows = len(panels)
    ncols = max(len(r["columns"]) for r in panels)
    t = np.asarray(t, float)
    t0, t1 = (float(np.nanmin(t)), float(np.nanmax(t))) if t.size else (0.0, 1.0)
    for row in panels:  # several codes: the axis spans every code's times
        for _, sim, _ in row["columns"]:
            if not isinstance(sim, np.ndarray) and sim is not None:
                for line in sim:
                    lt = np.asarray(line.t, float)
                    if lt.size:
                        t0, t1 = min(t0, float(np.nanmin(lt))), max(t1, float(np.nanmax(lt)))
    shade = None
    if window is not None and window[0] < t1 and window[1] > t0:
        shade = (max(window[0], t0), min(window[1], t1))
    fig = Figure(figsize=(min(max(5.2 * ncols + 1.2, 9.5), 13.0), 1.9 * nrows + 0.9),
                 layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
    for r, row in enumerate(panels):
        for c in range(ncols):
            ax = axes[r][c]
            if c >= len(row["columns"]):
                ax.set_visible(False)
                continue
            head, sim, ref = row["columns"][c]
            if shade is not None:
                ax.axvspan(shade[0], shade[1], color="tab:green", alpha=0.10, lw=0,
                           label="settled window")
            if ref is not None:
                ax.plot(t, ref, color="k", ls="--", lw=1.1, label="theory")
            if isinstance(sim, np.ndarray) or sim is None:
                if sim is not None:
                    ax.plot(t, sim, color="tab:blue", lw=1.1, label="SPH")
            else:
                cols = _colours(len(sim))
                for k, line in enumerate(sim):
                    ax.plot(np.asarray(line.t, float), np.asarray(line.values, float),
                            color=cols[k], lw=1.0, ls=_LINESTYLES[k % len(_LINESTYLES)],
                            label=line.label)
            if r == 0:
                ax.set_title(head, fontsize=10)
            if c == 0:
                ax.set_ylabel(row["label"])
            if r == nrows - 1:
                ax.set_xlabel("time t [s]")
            ax.grid(True, alpha=0.3)
            if t1 > t0:
                ax.set_xlim(t0, t1)
    axes[0][0].legend(fontsize=8, loc="upper left", framealpha=0.85)
    fig.suptitle(title, fontsize=11)
    return fig


# --------------------------------------------------------------------------
# particle snapshots (Fig. 2)
# --------------------------------------------------------------------------

#: how each particle category is drawn: (marker, edge colour, edge width, legend label)
CATEGORY_STYLE: dict[str, tuple[str, str, float, str]] = {
    "fluid": ("o", "none", 0.0, "fluid"),
    "free_surface": ("o", "#e0007f", 1.1, "free-surface fluid"),
    "wall": ("s", "black", 0.7, "wall"),
    "piston": ("D", "#ff7f0e", 1.0, "piston"),
}


def _marker_area(dp: float | None, data_width: float, ax_width_in: float) -> float:
    if not dp or not math.isfinite(dp) or data_width <= 0:
        return 6.0
    diam_pt = 0.85 * dp / data_width * ax_width_in * 72.0
    return float(np.clip(diam_pt, 0.7, 9.0) ** 2)


def _draw_particles(ax, x, z, value, cats, cmap, norm, area, arrows=None):
    sc = None
    order = ("fluid", "free_surface", "wall", "piston")
    for name in order + tuple(sorted(set(cats) - set(order))):
        sel = cats == name
        if not sel.any():
            continue
        marker, edge, lw, _ = CATEGORY_STYLE.get(name, ("^", "0.3", 0.6, name))
        a = area * (1.6 if name == "free_surface" else 1.0)
        h = ax.scatter(x[sel], z[sel], c=value[sel], s=a, marker=marker, cmap=cmap, norm=norm,
                       edgecolors=edge, linewidths=lw * (0.5 if area < 4 else 1.0),
                       rasterized=True, zorder=3 if name != "fluid" else 2)
        if name == "fluid" or sc is None:
            sc = h
    if arrows is not None:
        ax_, az_, au, aw, length = arrows
        vmax = float(np.nanmax(np.hypot(au, aw))) if ax_.size else 0.0
        if ax_.size and vmax > 0 and length > 0:
            # the fastest particle's arrow is `length` long in data units
            ax.quiver(ax_, az_, au, aw, color="k", alpha=0.85, width=0.003, zorder=4,
                      angles="xy", scale_units="xy", scale=vmax / length, pivot="mid",
                      headwidth=3.5, headlength=4.0, headaxislength=3.5)
    ax.set_aspect("equal")
    return sc


def _arrows(x, z, u, w, idx: np.ndarray, n_max: int, extent: tuple[float, float]):
    """Velocity arrows of at most about *n_max* particles of *idx*, one per cell of
    an even grid over the region (so they spread evenly), each at most a cell long."""
    width, height = extent
    if idx.size == 0 or width <= 0 or height <= 0:
        return (np.zeros(0),) * 4 + (0.0,)
    cell = math.sqrt(width * height / max(n_max, 1))
    if idx.size > n_max:
        ix = np.floor((x[idx] - x[idx].min()) / cell).astype(np.int64)
        iz = np.floor((z[idx] - z[idx].min()) / cell).astype(np.int64)
        _, first = np.unique(ix * (iz.max() + 2) + iz, return_index=True)
        idx = idx[np.sort(first)]
    else:
        cell = math.sqrt(width * height / max(idx.size, 1))
    return x[idx], z[idx], u[idx], w[idx], 0.9 * cell


def _legend_handles(cats: np.ndarray) -> list:
    handles = []
    for name in ("fluid", "free_surface", "wall", "piston", *sorted(set(cats) - set(CATEGORY_STYLE))):
        n = int(np.count_nonzero(cats == name))
        if not n:
            continue
        marker, edge, lw, label = CATEGORY_STYLE.get(name, ("^", "0.3", 0.6, name))
        handles.append(Line2D([], [], ls="none", marker=marker, ms=7, mfc="0.8",
                              mec="0.8" if edge == "none" else edge, mew=max(lw, 0.5) * 1.3,
                              label=f"{label} ({n})"))
    return handles


def particle_snapshot(title: str, x, z, u, w, p, cats, dp: float | None = None,
                      time: float | None = None) -> Figure:
    """Particles coloured by |v| (with velocity vectors) and by pressure.

    *cats* holds one category name per particle (``fluid``, ``free_surface``,
    ``wall``, ``piston`` or any other name). A domain much wider than tall (a
    wave flume) is drawn as two full-width strips plus a close-up of its left
    end, where the piston, the bed and the free surface meet.
    """
    x, z, u, w, p = (np.asarray(a, float) for a in (x, z, u, w, p))
    cats = np.asarray(cats).astype(str)
    speed = np.hypot(u, w)
    fin = np.isfinite(x) & np.isfinite(z)
    x0, x1 = float(np.nanmin(x[fin])), float(np.nanmax(x[fin]))
    z0, z1 = float(np.nanmin(z[fin])), float(np.nanmax(z[fin]))
    width, height = max(x1 - x0, 1e-12), max(z1 - z0, 1e-12)
    pad = (dp or 0.0) * 1.0
    fluid_like = np.isin(cats, ("fluid", "free_surface"))

    def extend(data: np.ndarray, lo: float, hi: float) -> str:
        below, above = bool((data < lo).any()), bool((data > hi).any())
        return {(True, True): "both", (True, False): "min", (False, True): "max"}.get(
            (below, above), "neither")

    def norms():
        # colour limits from percentiles, so that a single splash or a spike at a wall
        # does not wash out the field; the colour bars show where values are clipped
        sp = speed[fluid_like & np.isfinite(speed)] if fluid_like.any() \
            else speed[np.isfinite(speed)]
        vmax = float(np.percentile(sp, 99.5)) if sp.size else 1.0
        vmax = vmax if vmax > 0 else (float(sp.max()) if sp.size and sp.max() > 0 else 1.0)
        snorm = mcolors.Normalize(0.0, vmax)
        s_ext = extend(sp, 0.0, vmax) if sp.size else "neither"
        # the fluid's pressure sets the scale; a wall or piston value beyond it saturates
        pf = p[np.isfinite(p) & fluid_like] if fluid_like.any() else p[np.isfinite(p)]
        pall = p[np.isfinite(p)]
        if pf.size:
            lo, hi = (float(v) for v in np.percentile(pf, [0.5, 99.5]))
            if hi <= lo:
                lo, hi = lo - 1.0, hi + 1.0
        else:
            lo, hi = -1.0, 1.0
        if lo < 0 < hi and min(-lo, hi) > 0.25 * max(-lo, hi):
            # a pressure about zero (Taylor-Green): diverging colours, symmetric limits
            m = max(-lo, hi)
            return snorm, s_ext, mcolors.Normalize(-m, m), extend(pall, -m, m), "RdBu_r"
        return snorm, s_ext, mcolors.Normalize(lo, hi), extend(pall, lo, hi), "plasma"

    snorm, s_ext, pnorm, p_ext, pcmap = norms()
    fluid_idx = np.flatnonzero(fluid_like & np.isfinite(u) & np.isfinite(w))
    when = f" at t = {time:.4g} s" if time is not None else ""
    handles = _legend_handles(cats)

    if width / height <= 3.0:
        fig = Figure(figsize=(12.0, 4.9 * min(max(height / width, 0.45), 1.0) + 1.0),
                     layout="constrained")
        ax1, ax2 = fig.subplots(1, 2)
        area = _marker_area(dp, width + 2 * pad, 4.6)
        arrows = _arrows(x, z, u, w, fluid_idx, 300, (width, height))
        s1 = _draw_particles(ax1, x, z, speed, cats, "viridis", snorm, area, arrows)
        s2 = _draw_particles(ax2, x, z, p, cats, pcmap, pnorm, area)
        for ax, sc, lab, ext in ((ax1, s1, "|v| [m/s]", s_ext), (ax2, s2, "p [Pa]", p_ext)):
            ax.set_xlim(x0 - pad, x1 + pad)
            ax.set_ylim(z0 - pad, z1 + pad)
            ax.set_xlabel("x [m]")
            fig.colorbar(sc, ax=ax, label=lab, shrink=0.9, extend=ext)
        ax1.set_ylabel("z [m]")
        ax1.set_title("velocity magnitude and vectors" + when, fontsize=10)
        ax2.set_title("pressure" + when, fontsize=10)
    else:
        strip = max(0.45, 10.4 * height / width)  # inches of one full-length strip
        fig = Figure(figsize=(12.5, 2 * (strip + 0.8) + 3.9 + 0.6), layout="constrained")
        gs = fig.add_gridspec(3, 2, height_ratios=[strip + 0.8, strip + 0.8, 3.9])
        top = fig.add_subplot(gs[0, :])
        mid = fig.add_subplot(gs[1, :], sharex=top)
        zoom_w = min(width, 2.5 * height)
        zl = fig.add_subplot(gs[2, 0])
        zr = fig.add_subplot(gs[2, 1], sharex=zl, sharey=zl)
        area_full = _marker_area(dp, width, 10.4)
        area_zoom = _marker_area(dp, zoom_w + 2 * pad, 4.8)
        s1 = _draw_particles(top, x, z, speed, cats, "viridis", snorm, area_full)
        s2 = _draw_particles(mid, x, z, p, cats, pcmap, pnorm, area_full)
        near = fluid_idx[x[fluid_idx] <= x0 + zoom_w + pad]
        s3 = _draw_particles(zl, x, z, speed, cats, "viridis", snorm, area_zoom,
                             _arrows(x, z, u, w, near, 250, (zoom_w, height)))
        s4 = _draw_particles(zr, x, z, p, cats, pcmap, pnorm, area_zoom)
        for ax in (top, mid):
            ax.set_xlim(x0 - pad, x1 + pad)
            ax.set_ylim(z0 - pad, z1 + pad)
            ax.set_ylabel("z [m]")
        mid.set_xlabel("x [m]")
        zl.set_xlim(x0 - pad, x0 + zoom_w + pad)
        zl.set_ylim(z0 - pad, z1 + pad)
        zl.set_ylabel("z [m]")
        for ax in (zl, zr):
            ax.set_xlabel("x [m]")
        for ax, sc, lab, ext in ((top, s1, "|v| [m/s]", s_ext), (mid, s2, "p [Pa]", p_ext),
                                 (zl, s3, "|v| [m/s]", s_ext), (zr, s4, "p [Pa]", p_ext)):
            fig.colorbar(sc, ax=ax, label=lab, pad=0.01, fraction=0.05 if ax in (zl, zr)
                         else 0.02, aspect=8 if ax in (top, mid) else 20, extend=ext)
        top.set_title("velocity magnitude" + when, fontsize=10)
        mid.set_title("pressure" + when, fontsize=10)
        zl.set_title("close-up near the piston: |v| and velocity vectors", fontsize=10)
        zr.set_title("close-up near the piston: pressure", fontsize=10)
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles),
                   fontsize=9, frameon=False)
    fig.suptitle(title, fontsize=11)
    return fig


# --------------------------------------------------------------------------
# Taylor-Green decay
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class DecaySeries:
    label: str
    t: np.ndarray
    peak: np.ndarray


def taylor_green_decay(title: str, series: Sequence[DecaySeries], velocity: float,
                       rate: float) -> Figure:
    """max|v| against ``U e^{bt}`` (left) and its relative error (right)."""
    fig = Figure(figsize=(12.0, 4.3), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    t_max = max((float(np.nanmax(s.t)) for s in series if np.size(s.t)), default=1.0)
    tt = np.linspace(0.0, t_max if t_max > 0 else 1.0, 200)
    ax1.plot(tt, velocity * np.exp(rate * tt), color="k", lw=1.5, ls="--",
             label=f"exact U e^(bt), b = {rate:.4g} 1/s")
    cols = _colours(len(series))
    any_err = False
    for i, s in enumerate(series):
        t, pk = np.asarray(s.t, float), np.asarray(s.peak, float)
        ok = np.isfinite(pk)
        m = _MARKERS[i % len(_MARKERS)]
        ax1.plot(t[ok], pk[ok], marker=m, ms=4, lw=1.0, color=cols[i], label=s.label)
        exact = velocity * np.exp(rate * t)
        rel = np.abs(pk - exact) / exact
        good = ok & (rel > 0)
        if good.any():
            any_err = True
            ax2.plot(t[good], rel[good], marker=m, ms=4, lw=1.0, color=cols[i], label=s.label)
    ax1.set_xlabel("time t [s]")
    ax1.set_ylabel("peak speed max|v| [m/s]")
    ax1.set_title("peak velocity decay", fontsize=10)
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8, framealpha=0.85)
    ax2.set_xlabel("time t [s]")
    ax2.set_ylabel("| max|v| - U e^(bt) | / U e^(bt)")
    ax2.set_title("relative error of the peak speed", fontsize=10)
    if any_err:
        ax2.set_yscale("log")
    ax2.grid(True, which="both", alpha=0.25)
    fig.suptitle(title, fontsize=11)
    return fig


# --------------------------------------------------------------------------
# performance
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class ThroughputSeries:
    label: str
    n: np.ndarray
    throughput: np.ndarray
    exponent: float = math.nan
    extra: dict = field(default_factory=dict)


def throughput(title: str, series: Sequence[ThroughputSeries]) -> Figure:
    """Particle-steps per second against particle count, log-log."""
    fig = Figure(figsize=(6.4 if len(series) <= 6 else 9.0, 4.4), layout="constrained")
    ax = fig.add_subplot()
    cols = _colours(len(series))
    for i, s in enumerate(series):
        n, th = np.asarray(s.n, float), np.asarray(s.throughput, float)
        order = np.argsort(n)
        n, th = n[order], th[order]
        lab = s.label
        if np.isfinite(s.exponent):
            lab += f" (cost exponent a = {s.exponent:.2f})"
        ax.plot(n, th, marker=_MARKERS[i % len(_MARKERS)], lw=1.2, color=cols[i], label=lab)
    ax.set_xscale("log")
    ax.set_yscale("log")
    _tidy_log_axis(ax.xaxis, np.concatenate([np.asarray(s.n, float) for s in series])
                   if series else [])
    ax.set_xlabel("particles N")
    ax.set_ylabel("particle-steps per second")
    ax.set_title(title, fontsize=11)
    ax.grid(True, which="both", alpha=0.25)
    if series:
        if len(series) > 6:
            ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
        else:
            ax.legend(fontsize=8, framealpha=0.85)
    return fig


def benchmark_medians(title: str, names: Sequence[str], medians: Sequence[float],
                      q1: Sequence[float], q3: Sequence[float],
                      sources: Sequence[str] | None = None) -> Figure:
    """Horizontal bars of pytest-benchmark medians (seconds) with their IQR."""
    n = len(names)
    fig = Figure(figsize=(9.0, 0.32 * n + 1.4), layout="constrained")
    ax = fig.add_subplot()
    med = np.asarray(medians, float)
    lo = np.clip(med - np.asarray(q1, float), 0, None)
    hi = np.clip(np.asarray(q3, float) - med, 0, None)
    y = np.arange(n)[::-1]
    srcs = list(sources) if sources is not None else [""] * n
    uniq = list(dict.fromkeys(srcs))
    cols = _colours(len(uniq))
    colour = [cols[uniq.index(s)] for s in srcs]
    ax.barh(y, med, xerr=np.vstack([lo, hi]), color=colour, alpha=0.85, capsize=2)
    ax.set_yticks(y, labels=list(names), fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("median time per call [s] (bars: interquartile range)")
    ax.set_title(title, fontsize=11)
    ax.grid(True, axis="x", which="both", alpha=0.25)
    if len(uniq) > 1:
        ax.legend(handles=[Line2D([], [], ls="none", marker="s", ms=8, color=cols[i], label=u)
                           for i, u in enumerate(uniq)], fontsize=8)
    return fig


# --------------------------------------------------------------------------
# nightly history
# --------------------------------------------------------------------------

def metric_history(title: str, nights: Sequence[str], panels: Sequence[dict]) -> Figure:
    """Small multiples of metric values over the nights.

    *nights* are the x tick labels in order; each panel is a dict with
    ``metric``, ``x`` (night indices), ``value``, ``threshold`` (array or None)
    and ``failed`` (bool array or None).
    """
    n = len(panels)
    ncols = min(3, n)
    nrows = int(math.ceil(n / ncols))
    fig = Figure(figsize=(4.2 * ncols + 0.6, 2.7 * nrows + 0.8), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    nn = len(nights)
    step = max(1, int(math.ceil(nn / 8)))
    ticks = list(range(0, nn, step))
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_visible(False)
            continue
        pnl = panels[k]
        x = np.asarray(pnl["x"], float)
        v = np.asarray(pnl["value"], float)
        ax.plot(x, v, marker="o", ms=4, lw=1.2, color="tab:blue", label="value")
        thr = pnl.get("threshold")
        if thr is not None:
            thr = np.asarray(thr, float)
            if np.isfinite(thr).any():
                ax.plot(x, thr, color="tab:red", ls="--", lw=1.1, drawstyle="steps-mid",
                        label="threshold")
        failed = pnl.get("failed")
        if failed is not None and np.any(failed):
            f = np.asarray(failed, bool)
            ax.plot(x[f], v[f], ls="none", marker="X", ms=9, color="tab:red", label="failed")
        ax.set_title(pnl["metric"], fontsize=9)
        ax.set_xticks(ticks, labels=[nights[i] for i in ticks], rotation=30, ha="right",
                      fontsize=7)
        ax.set_xlim(-0.5, nn - 0.5)
        ax.grid(True, alpha=0.3)
        if k == 0 or (failed is not None and np.any(failed)):
            ax.legend(fontsize=7, framealpha=0.85)
    fig.suptitle(title, fontsize=11)
    return fig
