"""The report's figures (matplotlib, Agg, written as SVG through renderer.fsutil).

SVGs are made reproducible (fixed hash salt, no date), so an unchanged run writes the same
bytes.  Every figure function takes plain numbers and a path, and returns what it fitted,
so the numbers in the HTML and in report.json are the ones drawn.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib
import matplotlib.ticker
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from renderer.fsutil import atomic_path

matplotlib.rcParams["svg.hashsalt"] = "cs184-report"
COLORS = {"ours": "#1f6fb4", "mitsuba": "#d1495b"}
FONT = {"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 9}


@dataclass(frozen=True)
class Series:
    """One renderer's error series: samples per pixel, the error at each, and the seconds
    each render took."""

    label: str
    spp: Sequence[float]
    error: Sequence[float]
    seconds: Sequence[float]
    color: str = "#333333"


def fit_loglog_slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log y against log x over the points where both are > 0
    (NaN with fewer than two)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def _figure(width: float, height: float, ncols: int = 1) -> tuple[Figure, list]:
    with matplotlib.rc_context(FONT):
        fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
        FigureCanvasAgg(fig)
        axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    return fig, axes


def _spaced_log_ticks(axis, values: Sequence[float]) -> None:
    """Plain labels that never overprint on a log axis: at 1, 2, 5 × 10^k where the values
    span under two decades (every integer multiple under half a decade), else at the
    decades only; minor ticks unlabelled.  (LogFormatter with labelOnlyBase=False labels
    every minor tick, which run together on a short axis.)"""
    v = _positive(values)
    v = v[np.isfinite(v)]
    span = math.log10(v.max() / v.min()) if v.size else 0.0
    subs = (1.0,) if span >= 2 else (1.0, 2.0, 5.0) if span >= 0.5 else tuple(range(1, 10))
    axis.set_major_locator(matplotlib.ticker.LogLocator(base=10, subs=subs))
    axis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x:g}"))
    axis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def _save(fig: Figure, path: str | os.PathLike) -> None:
    with matplotlib.rc_context(FONT), atomic_path(path) as tmp:
        fig.savefig(tmp, format="svg", metadata={"Date": None})


def _positive(values: Sequence[float]) -> np.ndarray:
    v = np.asarray(values, float)
    return np.where(v > 0, v, np.nan)


def convergence(path: str | os.PathLike, series: Sequence[Series], *,
                ylabel: str = "relMSE") -> dict[str, float]:
    """Two panels: error against spp (log-log, fitted slope per series, the −1 guide) and
    error against seconds (the equal-time comparison).  Returns {label: slope}."""
    fig, (ax_spp, ax_time) = _figure(8.4, 3.3, ncols=2)
    slopes = {}
    for s in series:
        slope = fit_loglog_slope(s.spp, s.error)
        slopes[s.label] = slope
        y = _positive(s.error)
        ax_spp.plot(s.spp, y, "o-", color=s.color, label=f"{s.label} (slope {slope:+.2f})")
        ax_time.plot(_positive(s.seconds), y, "o-", color=s.color, label=s.label)
    first = next((s for s in series if np.isfinite(_positive(s.error)).any()), None)
    if first is None:  # a black image: every error is 0, nothing to put on log axes
        for ax in (ax_spp, ax_time):
            ax.text(0.5, 0.5, "every error is 0\n(the image is black)", ha="center",
                    va="center", transform=ax.transAxes)
            ax.set_axis_off()
        _save(fig, path)
        return slopes
    if first is not None:
        x = np.asarray(first.spp, float)
        y0 = _positive(first.error)
        k = int(np.flatnonzero(np.isfinite(y0))[0])
        ax_spp.plot(x, y0[k] * x[k] / x, ":", color="#888888", label="slope −1")
    for ax, xlabel in ((ax_spp, "samples per pixel"), (ax_time, "median render seconds")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        _spaced_log_ticks(ax.yaxis, [e for s in series for e in s.error])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best")
    if first is not None:  # the spp axis is labelled at the rendered counts, nothing else
        ax_spp.set_xscale("log", base=2)
        ax_spp.set_xticks(list(first.spp), [str(int(n)) for n in first.spp])
        ax_spp.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    _spaced_log_ticks(ax_time.xaxis, [t for s in series for t in s.seconds])
    ax_spp.set_title("error against samples")
    ax_time.set_title("error against time")
    _save(fig, path)
    return slopes


def light_samples(path: str | os.PathLike, counts: Sequence[int], error: Sequence[float],
                  seconds: Sequence[float]) -> None:
    """Error and render time against samples per area light (-l, on a log axis); the
    error on a linear axis, since it often changes by less than a decade."""
    fig, (ax,) = _figure(4.8, 3.2)
    ax.plot(counts, _positive(error), "o-", color=COLORS["ours"], label="relMSE")
    ax.set_xscale("log", base=2)
    ax.set_xticks(list(counts), [str(int(n)) for n in counts])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:.3g}"))
    ax.set_xlabel("samples per area light (-l)")
    ax.set_ylabel("relMSE against Mitsuba", color=COLORS["ours"])
    ax.grid(True, which="both", alpha=0.3)
    twin = ax.twinx()
    twin.plot(counts, seconds, "s--", color="#555555", label="seconds")
    twin.set_ylabel("render seconds")
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper center")
    _save(fig, path)
