"""Per-episode metrics of docs/spec.md section 2, their aggregates, and the run's output files.

Per episode (one world of the batch):

- `success`, `t_star` (the step the last frontier vanished; None for a failure), `el_all`
  (t_star, or T_max for a failure), `overlap` (Omega of eq. 1, from World.episode_metrics),
  `collisions` and `blocked` (totals over the robots), `coverage` (known fraction at t = 0..T);
- `recoveries`: recovery activations, total over the robots (see `rollout`);
- `planner_share`: planner robot-steps / active robot-steps of the episode;
- `switches`: branch changes per robot (total over the robots divided by N);
- `wall_s`: seconds of the batched steps the episode ran for (all `runs` worlds advance in one
  batched step, so this is the cost of the batch, not of one world alone); `wall_s_per_step`.

Aggregates over the episodes of a setting: `mean`, `std` (sample standard deviation, ddof=1),
`ci95` = the half-width t_{0.975, n-1} * std / sqrt(n) of the Student-t 95 % confidence interval
of the mean, and `n`. `el_success` aggregates t_star over the successful episodes only: with no
success its mean/std/ci95 are NaN (null in metrics.json, an empty cell in results.csv). Any
undefined statistic (std or ci95 with n = 1) is likewise NaN.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from vorl_trl.evaluation.files import atomic_write
from vorl_trl.evaluation.record import json_ready
from vorl_trl.evaluation.rollout import RolloutResult

RESULTS_COLUMNS = (
    "setting", "map_size", "robots", "dynamic_obstacles", "allocator", "executor", "gate", "runs",
    "sr_mean", "sr_std", "el_success_mean", "el_success_std", "el_all_mean", "el_all_std",
    "overlap_mean", "overlap_std", "collisions_mean", "blocked_mean", "recoveries_mean",
    "planner_share", "switches_mean", "wall_s", "device",
)  # fmt: skip

CI_METHOD = "student-t 95%: t_{0.975,n-1} * std / sqrt(n), std with ddof=1"

# Scalar per-episode metrics that get mean/std/ci95 (el_success is added from t_star).
_SCALARS = (
    "success",
    "el_all",
    "overlap",
    "collisions",
    "blocked",
    "recoveries",
    "planner_share",
    "switches",
    "steps",
    "final_coverage",
    "wall_s",
    "wall_s_per_step",
)

# Per-episode metrics of comm=limited (vorl_trl.env.comm.COUNTS and redundant_share): messages
# sent and lost ((sender, receiver) pairs in range, directly or relayed), cells sent, cells a
# robot observed that were new to it but known to the team (redundant coverage due to stale
# maps), new-to-itself cells, and reassignments to a goal a teammate holds (conflicting claims).
# Of executor=icbs (IcbsExecutor.episode_metrics): its calls, and those that fell back to the
# planner for running out of a budget or of the time limit.
EXTRA_SCALARS = ("messages_sent", "messages_lost", "cells_sent", "redundant_cells",
                 "own_new_cells", "conflicting_claims", "redundant_share",
                 "icbs_calls", "icbs_budget_fallbacks", "icbs_timeouts")  # fmt: skip


@dataclass
class Setting:
    """Identity of one evaluated setting (the first columns of results.csv)."""

    setting: str
    map_size: str
    robots: int
    dynamic_obstacles: int
    allocator: str
    executor: str
    gate: str
    runs: int
    device: str


def episode_metrics(result: RolloutResult, first: int = 0) -> list[dict[str, Any]]:
    """One JSON-ready dict per episode (see the module docstring); `episode` is the world's
    index in the seed's stream (`first` + its place in the batch: a setting split into parts
    with `world_offset` numbers its episodes on)."""
    m = result.metrics
    out = []
    for b, T in enumerate(result.steps.tolist()):
        success = bool(m["success"][b])
        robot_steps = int(result.robot_steps[b])
        out.append(
            {
                "episode": first + b,
                "success": success,
                "t_star": int(m["t_star"][b]) if success else None,
                "el_all": int(m["el_all"][b]),
                "overlap": float(m["overlap"][b]),
                "collisions": int(m["collisions"][b]),
                "blocked": int(m["blocked"][b]),
                "recoveries": int(result.recoveries[b]),
                "planner_share": int(result.planner_steps[b]) / robot_steps
                if robot_steps
                else math.nan,
                "switches": int(result.switches[b]) / result.robots,
                "steps": T,
                "final_coverage": float(result.coverage[b][-1]),
                "coverage": [round(float(c), 6) for c in result.coverage[b]],
                "wall_s": float(result.episode_wall[b]),
                "wall_s_per_step": float(result.episode_wall[b]) / T if T else math.nan,
                "device": result.device,
            }
        )
        for key, values in result.extra.items():  # the channel's counts (comm=limited), icbs's
            value = values[b]
            out[-1][key] = float(value) if np.issubdtype(values.dtype, np.floating) else int(value)
    return out


def summarize(values: Any) -> dict[str, float]:
    """mean, std (ddof=1), ci95 (Student-t half-width) and n of a 1-d sample; NaN when undefined."""
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    n = int(x.size)
    mean = float(x.mean()) if n else math.nan
    std = float(x.std(ddof=1)) if n > 1 else math.nan
    ci = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else math.nan
    return {"mean": mean, "std": std, "ci95": ci, "n": n}


def aggregate(episodes: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """metric -> summarize() over the episodes; `el_success` over the successful ones only."""
    agg = {key: summarize([e[key] for e in episodes]) for key in _SCALARS}
    for key in EXTRA_SCALARS:  # present for comm=limited only
        if episodes and key in episodes[0]:
            agg[key] = summarize([e[key] for e in episodes])
    agg["el_success"] = summarize([e["t_star"] for e in episodes if e["success"]])
    return agg


def results_row(setting: Setting, agg: dict[str, dict[str, float]], result: RolloutResult) -> dict:
    """The results.csv row of a setting. planner_share is pooled: planner robot-steps over all
    active robot-steps of the setting."""
    robot_steps = int(result.robot_steps.sum())
    row = asdict(setting)
    row.update({
        "sr_mean": agg["success"]["mean"], "sr_std": agg["success"]["std"],
        "el_success_mean": agg["el_success"]["mean"], "el_success_std": agg["el_success"]["std"],
        "el_all_mean": agg["el_all"]["mean"], "el_all_std": agg["el_all"]["std"],
        "overlap_mean": agg["overlap"]["mean"], "overlap_std": agg["overlap"]["std"],
        "collisions_mean": agg["collisions"]["mean"], "blocked_mean": agg["blocked"]["mean"],
        "recoveries_mean": agg["recoveries"]["mean"],
        "planner_share": int(result.planner_steps.sum()) / robot_steps if robot_steps else math.nan,
        "switches_mean": agg["switches"]["mean"],
        "wall_s": result.wall_s,
    })  # fmt: skip
    return {col: row[col] for col in RESULTS_COLUMNS}


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def write_results_csv(path: str | Path, rows: list[dict]) -> Path:
    """results.csv with exactly RESULTS_COLUMNS, written atomically (NaN as an empty cell)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(RESULTS_COLUMNS)
    for row in rows:
        writer.writerow([_cell(row[col]) for col in RESULTS_COLUMNS])
    return atomic_write(Path(path), buf.getvalue())


def write_json(path: str | Path, obj: Any) -> Path:
    """Strict JSON (NaN -> null), written atomically."""
    return atomic_write(Path(path), json.dumps(json_ready(obj), indent=1, allow_nan=False) + "\n")


def coverage_matrix(episodes: list[dict[str, Any]], length: int | None = None) -> np.ndarray:
    """[runs, T] coverage of each episode at t = 0..T-1, an ended episode held at its last value
    (T = the longest episode + 1 unless given)."""
    curves = [np.asarray(e["coverage"], dtype=np.float64) for e in episodes]
    T = length or max(len(c) for c in curves)
    out = np.empty((len(curves), T))
    for i, c in enumerate(curves):
        n = min(len(c), T)
        out[i, :n] = c[:n]
        out[i, n:] = c[n - 1]
    return out
