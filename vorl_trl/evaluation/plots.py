"""Experiment plots (PNG, matplotlib's Agg canvas; no pyplot state), built from the run dir's
files like the tables. Kinds (`PlotConfig.kind`):

- `bars`: a panel per metric, a bar per setting (labelled by the `series` axis), error bars ± std
  (`band: std`) or the 95 % CI;
- `curves`: a panel per metric (and a row per level of `facet`), the metric against the `value`
  of axis `x`, a line per level of `series`, a band of the 95 % CI (or ± std);
- `coverage`: normalised new coverage (c_t - c_0) / (1 - c_0), the share of the cells unknown at
  t = 0 that the team has seen by step t, against t; a curve per setting, mean and 95 % CI over
  the runs (an ended episode keeps its last value).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from vorl_trl.evaluation.aggregate import coverage_matrix
from vorl_trl.evaluation.tables import METRICS, Metric, RunSetting, load_run


def _stat(s: RunSetting, m: Metric, band: str) -> tuple[float, float]:
    agg = s.aggregate.get(m.agg) or {}
    mean = agg.get("mean")
    spread = agg.get("std" if band == "std" else "ci95")
    mean = math.nan if mean is None else mean * m.factor
    spread = 0.0 if spread is None or math.isnan(spread) else spread * m.factor
    return mean, spread


def _label(s: RunSetting, exp: dict[str, Any], series: str | None) -> str:
    if series is not None:
        return s.labels[series]
    varying = [a for a, levels in exp["axes"].items() if len(levels) > 1]
    return " / ".join(s.labels[a] for a in varying) or s.name


def _limits(ax, key: str) -> None:
    if key == "sr":
        ax.set_ylim(-0.02, 1.05)


def plot_bars(plot: dict, exp: dict, settings: list[RunSetting], path: Path) -> Path:
    keys = plot["metrics"]
    fig = Figure(figsize=(3.0 * len(keys) + 0.5, 3.4), layout="constrained")
    labels = [_label(s, exp, plot["series"]) for s in settings]
    colors = [f"C{i % 10}" for i in range(len(settings))]
    x = np.arange(len(settings))
    for i, key in enumerate(keys):
        m = METRICS[key]
        ax = fig.add_subplot(1, len(keys), i + 1)
        means, spreads = zip(*(_stat(s, m, plot["band"]) for s in settings), strict=True)
        ax.bar(x, means, yerr=spreads, capsize=4, color=colors)
        ax.set_xticks(x, labels, rotation=30 if max(map(len, labels)) > 6 else 0, ha="right")
        ax.set_title(m.md)
        ax.grid(axis="y", alpha=0.3)
        _limits(ax, key)
    fig.suptitle(
        f"{exp.get('title') or exp['name']} (± {'std' if plot['band'] == 'std' else '95 % CI'})"
    )
    fig.savefig(path, dpi=120)
    return path


def plot_curves(plot: dict, exp: dict, settings: list[RunSetting], path: Path) -> Path:
    keys, x_axis, series, facet = plot["metrics"], plot["x"], plot["series"], plot["facet"]
    facets = exp["axes"][facet] if facet else [None]
    if facet:  # the levels that have settings (experiment.select may keep only some)
        facets = [f for f in facets if any(s.labels[facet] == f for s in settings)] or facets
    lines = exp["axes"][series] if series else [None]
    fig = Figure(figsize=(3.4 * len(keys) + 0.5, 3.0 * len(facets) + 0.4), layout="constrained")
    for r, fv in enumerate(facets):
        for c, key in enumerate(keys):
            m = METRICS[key]
            ax = fig.add_subplot(len(facets), len(keys), r * len(keys) + c + 1)
            drawn = False  # a finite point on these axes (EL has none when no run succeeded)
            for j, lv in enumerate(lines):
                pts = [s for s in settings
                       if (fv is None or s.labels[facet] == fv) and (lv is None or s.labels[series] == lv)]  # fmt: skip
                pts.sort(key=lambda s: s.values[x_axis])
                if not pts:
                    continue
                xs = np.array([s.values[x_axis] for s in pts], dtype=float)
                mean, spread = (np.array(v, dtype=float)
                                for v in zip(*(_stat(s, m, plot["band"]) for s in pts), strict=True))  # fmt: skip
                lo, hi = np.maximum(mean - spread, 0.0), mean + spread  # every metric is >= 0
                if key == "sr":
                    hi = np.minimum(hi, 1.0)
                ax.plot(xs, mean, "o-", color=f"C{j % 10}", label=lv or "")
                ax.fill_between(xs, lo, hi, color=f"C{j % 10}", alpha=0.2, linewidth=0)
                drawn = drawn or bool(np.isfinite(mean).any())
            if not drawn:
                ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
            elif (
                len(set(s.values[x_axis] for s in settings)) > 2
                and min(s.values[x_axis] for s in settings) > 0
            ):
                ax.set_xscale("log", base=2)
                ticks = sorted({s.values[x_axis] for s in settings})
                ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
            ax.set_xlabel(x_axis)
            ax.set_title(m.md + (f" ({fv})" if fv else ""))
            ax.grid(alpha=0.3)
            _limits(ax, key)
            if r == 0 and c == 0 and series:
                ax.legend(fontsize="small")
    band = "± std" if plot["band"] == "std" else "95 % CI bands"
    fig.suptitle(f"{exp.get('title') or exp['name']} ({band})")
    fig.savefig(path, dpi=120)
    return path


def new_coverage(episodes: list[dict[str, Any]]) -> np.ndarray:
    """[runs, T] normalised new coverage (c_t - c_0) / (1 - c_0), ended episodes held."""
    cov = coverage_matrix(episodes)
    c0 = cov[:, :1]
    return (cov - c0) / np.maximum(1.0 - c0, 1e-12)


def mean_ci(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over axis 0 and the Student-t 95 % half-width (0 with a single run)."""
    n = x.shape[0]
    mean = x.mean(0)
    if n < 2:
        return mean, np.zeros_like(mean)
    return mean, stats.t.ppf(0.975, n - 1) * x.std(0, ddof=1) / math.sqrt(n)


def coverage_band(s: RunSetting) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95 % CI over t of a setting's normalised new coverage: from its episodes, or
    the band it carries (a published result keeps the band, not the episodes' curves)."""
    if s.coverage is not None:
        return np.asarray(s.coverage[0], dtype=float), np.asarray(s.coverage[1], dtype=float)
    return mean_ci(new_coverage(s.episodes))


def plot_coverage(plot: dict, exp: dict, settings: list[RunSetting], path: Path) -> Path:
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    for j, s in enumerate(settings):
        mean, ci = coverage_band(s)
        t = np.arange(mean.size)
        ax.plot(t, mean, color=f"C{j % 10}", label=_label(s, exp, plot["series"]))
        ax.fill_between(t, mean - ci, mean + ci, color=f"C{j % 10}", alpha=0.2, linewidth=0)
    ax.set_xlabel("step t")
    ax.set_ylabel("normalised new coverage")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("mean and 95 % CI over the runs", fontsize="medium")
    fig.suptitle(exp.get("title") or exp["name"])
    fig.savefig(path, dpi=120)
    return path


_KINDS = {"bars": plot_bars, "curves": plot_curves, "coverage": plot_coverage}


def render_plots(run_dir: str | Path) -> list[Path]:
    """Write every plot of an experiment run dir as `<name>.png`; their paths."""
    run_dir = Path(run_dir)
    exp, settings = load_run(run_dir)
    return [_KINDS[p["kind"]](p, exp, settings, run_dir / f"{p['name']}.png") for p in exp["plots"]]
