"""Experiment plots (PNG, matplotlib's Agg canvas; no pyplot state), built from the run dir's
files like the tables. Kinds (`PlotConfig.kind`):

- `bars`: a panel per metric, a bar per setting (labelled by the `series` axis), error bars ± std
  (`band: std`) or the 95 % CI;
- `curves`: a panel per metric (and a row per level of `facet`), the metric against the `value`
  of axis `x`, a line per level of `series`, a band of the 95 % CI (or ± std);
- `coverage`: normalised new coverage (c_t - c_0) / (1 - c_0), the share of the cells unknown at
  t = 0 that the team has seen by step t, against t; a curve per setting, mean and 95 % CI over
  the runs (an ended episode keeps its last value).

Titles say what ran, from results.csv: the preset's heading (its title without the world it
names in parentheses) and the values every setting shares (map, N, D, runs), a panel the ones
its settings share; an axis that sets N or D is plotted at the values run (a scaled preset's
D = 32 level ran with fewer obstacles). Error bars and bands stop at the ends of the metric's
range (SR and Ω in [0, 1], shares in [0, 100] %, counts >= 0). Colours: Okabe-Ito.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from vorl_trl.evaluation.aggregate import coverage_matrix
from vorl_trl.evaluation.tables import METRICS, Metric, RunSetting, load_run
from vorl_trl.palette import series_colour

# the range of each metric's values, in the table's unit (error bars and bands stop at its ends)
RANGES: dict[str, tuple[float, float]] = {
    "sr": (0.0, 1.0), "overlap": (0.0, 1.0), "planner_share": (0.0, 100.0),
    "final_coverage": (0.0, 100.0), "redundant": (0.0, 100.0),
}  # fmt: skip
# results.csv columns that say what ran, as a title writes them
RUN_FIELDS = (("map_size", "{}"), ("robots", "N = {}"), ("dynamic_obstacles", "D = {}"),
              ("runs", "{} runs"))  # fmt: skip
# an experiment axis that sets one of these sets the results.csv column (scaled: the value run)
OVERRIDE_COLUMNS = {"env.dynamic_obstacles": "dynamic_obstacles", "env.robots": "robots"}


def metric_range(key: str) -> tuple[float, float]:
    """(low, high) of a metric's values (counts and lengths: [0, inf))."""
    return RANGES.get(key, (0.0, math.inf))


def clipped_band(mean, spread, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) = mean -/+ spread, cut to the metric's range."""
    lo_end, hi_end = metric_range(key)
    mean, spread = np.asarray(mean, dtype=float), np.asarray(spread, dtype=float)
    return np.maximum(mean - spread, lo_end), np.minimum(mean + spread, hi_end)


def _map(value: str) -> str:
    return f"{value}x{value}" if value.isdigit() else value


def as_run(settings: list[RunSetting], fields=RUN_FIELDS) -> str:
    """The values of `fields` that all `settings` share, e.g. "16x16, N = 4, D = 6, 3 runs"."""
    parts = []
    for column, fmt in fields:
        values = {str(s.row.get(column, "")) for s in settings}
        if len(values) == 1 and (value := values.pop()):
            parts.append(fmt.format(_map(value) if column == "map_size" else value))
    return ", ".join(parts)


def heading(exp: dict[str, Any]) -> str:
    """The preset's title without a closing parenthesis (where presets name their world: a
    scaled or overridden run is another one)."""
    title = exp.get("title") or exp["name"]
    return re.sub(r"\s*\([^()]*\)\s*$", "", title) or title


def figure_title(exp: dict[str, Any], settings: list[RunSetting], band: str = "") -> str:
    """Heading, then what ran (and the scale, when the preset's worlds were scaled)."""
    ran = as_run(settings)
    scale = float(exp.get("scale") or 1.0)
    ran += (", " if ran else "") + f"worlds scaled x{scale:g}" if scale != 1.0 else ""
    return f"{heading(exp)}\n" + (f"as run: {ran}" if ran else "") + (f" ({band})" if band else "")


def run_values(exp: dict[str, Any], settings: list[RunSetting], axis: str) -> dict[str, float]:
    """setting -> the value of `axis` as run: the results.csv column the axis sets (N, D)
    when it sets one, else the preset's level value."""
    overrides = {s["setting"]: s.get("overrides", []) for s in exp.get("settings", [])}
    for key, column in OVERRIDE_COLUMNS.items():
        def sets(s: RunSetting, key: str = key) -> bool:
            value = s.values.get(axis)
            return value is not None and any(
                o.startswith(f"{key}=") and _float(o.split("=", 1)[1]) == float(value)
                for o in overrides.get(s.name, [])
            )

        if settings and all(sets(s) for s in settings):
            return {s.name: _float(s.row.get(column)) for s in settings}
    return {s.name: float(s.values[axis]) for s in settings}


def _float(text: Any) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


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
    return ", ".join(_part(a, s.labels[a]) for a in varying) or s.name


def _part(axis: str, label: str) -> str:
    """A level's label, with its axis' name when the label is a bare number ("D = 6")."""
    return f"{axis} = {label}" if _float(label) == _float(label) else label


def _limits(ax, key: str) -> None:
    if key == "sr":
        ax.set_ylim(-0.02, 1.05)


def plot_bars(plot: dict, exp: dict, settings: list[RunSetting], path: Path) -> Path:
    bars_figure(plot, exp, settings).savefig(path, dpi=120)
    return path


def bars_figure(plot: dict, exp: dict, settings: list[RunSetting]) -> Figure:
    keys = plot["metrics"]
    fig = Figure(figsize=(max(3.0 * len(keys) + 0.5, 6.0), 3.6), layout="constrained")
    labels = [_label(s, exp, plot["series"]) for s in settings]
    colors = [series_colour(i) for i in range(len(settings))]
    x = np.arange(len(settings))
    for i, key in enumerate(keys):
        m = METRICS[key]
        ax = fig.add_subplot(1, len(keys), i + 1)
        means, spreads = (np.array(v, dtype=float)
                          for v in zip(*(_stat(s, m, plot["band"]) for s in settings), strict=True))  # fmt: skip
        lo, hi = clipped_band(means, spreads, key)
        ax.bar(x, means, yerr=np.stack([means - lo, hi - means]), capsize=4, color=colors)
        ax.set_xticks(x, labels, rotation=30 if max(map(len, labels)) > 6 else 0, ha="right")
        ax.set_title(m.md)
        ax.grid(axis="y", alpha=0.3)
        _limits(ax, key)
    band = "± std" if plot["band"] == "std" else "± 95 % CI"
    fig.suptitle(figure_title(exp, settings, band + ", cut to the metric's range"))
    return fig


def plot_curves(plot: dict, exp: dict, settings: list[RunSetting], path: Path) -> Path:
    curves_figure(plot, exp, settings).savefig(path, dpi=120)
    return path


def curves_figure(plot: dict, exp: dict, settings: list[RunSetting]) -> Figure:
    keys, x_axis, series, facet = plot["metrics"], plot["x"], plot["series"], plot["facet"]
    facets = exp["axes"][facet] if facet else [None]
    if facet:  # the levels that have settings (experiment.select may keep only some)
        facets = [f for f in facets if any(s.labels[facet] == f for s in settings)] or facets
    lines = exp["axes"][series] if series else [None]
    fig = Figure(figsize=(3.4 * len(keys) + 0.5, 3.1 * len(facets) + 0.6), layout="constrained")
    xv = run_values(exp, settings, x_axis)
    as_set = any(xv[s.name] != s.values[x_axis] for s in settings)  # the axis' values as run
    shared = as_run(settings)
    for r, fv in enumerate(facets):
        panel = [s for s in settings if fv is None or s.labels[facet] == fv]
        local = as_run(panel, RUN_FIELDS[:3])  # what this row of panels shares beyond the figure
        local = ", ".join(p for p in local.split(", ") if p and p not in shared.split(", "))
        for c, key in enumerate(keys):
            m = METRICS[key]
            ax = fig.add_subplot(len(facets), len(keys), r * len(keys) + c + 1)
            drawn = False  # a finite point on these axes (EL has none when no run succeeded)
            for j, lv in enumerate(lines):
                pts = [s for s in settings
                       if (fv is None or s.labels[facet] == fv) and (lv is None or s.labels[series] == lv)]  # fmt: skip
                pts.sort(key=lambda s: xv[s.name])
                if not pts:
                    continue
                xs = np.array([xv[s.name] for s in pts], dtype=float)
                mean, spread = (np.array(v, dtype=float)
                                for v in zip(*(_stat(s, m, plot["band"]) for s in pts), strict=True))  # fmt: skip
                lo, hi = clipped_band(mean, spread, key)
                ax.plot(xs, mean, "o-", color=series_colour(j), label=lv or "")
                ax.fill_between(xs, lo, hi, color=series_colour(j), alpha=0.2, linewidth=0)
                drawn = drawn or bool(np.isfinite(mean).any())
            if not drawn:
                ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
            elif len(set(xv.values())) > 2 and min(xv.values()) > 0:
                ax.set_xscale("log", base=2)
                ticks = sorted(set(xv.values()))
                ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
            ax.set_xlabel(x_axis + (" (as run)" if as_set else ""))
            if local:  # the row's settings as run, then the preset's level
                title = f"{m.md}: {local}" + (f" (level {fv})" if fv else "")
            else:
                title = m.md + (f" ({fv})" if fv else "")
            ax.set_title(title, fontsize="medium")
            ax.grid(alpha=0.3)
            _limits(ax, key)
            if r == 0 and c == 0 and series:
                ax.legend(fontsize="small")
    band = "± std" if plot["band"] == "std" else "95 % CI bands"
    fig.suptitle(figure_title(exp, settings, band))
    return fig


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
        lo, hi = np.clip(mean - ci, 0.0, 1.0), np.clip(mean + ci, 0.0, 1.0)  # a share of cells
        ax.plot(t, mean, color=series_colour(j), label=_label(s, exp, plot["series"]))
        ax.fill_between(t, lo, hi, color=series_colour(j), alpha=0.2, linewidth=0)
    ax.set_xlabel("step t")
    ax.set_ylabel("normalised new coverage")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("mean and 95 % CI over the runs", fontsize="medium")
    fig.suptitle(figure_title(exp, settings))
    fig.savefig(path, dpi=120)
    return path


_KINDS = {"bars": plot_bars, "curves": plot_curves, "coverage": plot_coverage}


def render_plots(run_dir: str | Path) -> list[Path]:
    """Write every plot of an experiment run dir as `<name>.png`; their paths."""
    run_dir = Path(run_dir)
    exp, settings = load_run(run_dir)
    return [_KINDS[p["kind"]](p, exp, settings, run_dir / f"{p['name']}.png") for p in exp["plots"]]
