"""Aggregation of per-episode metrics and the results.csv / metrics.json files."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
from scipy import stats

from vorl_trl.env import EnvConfig
from vorl_trl.evaluation import (
    RESULTS_COLUMNS,
    EvalConfig,
    NearestAllocatorConfig,
    RandomExecutorConfig,
    evaluate,
    read_episode,
    summarize,
)
from vorl_trl.evaluation.aggregate import aggregate, write_results_csv

COLUMNS = (
    "setting, map_size, robots, dynamic_obstacles, allocator, executor, gate, runs, sr_mean, "
    "sr_std, el_success_mean, el_success_std, el_all_mean, el_all_std, overlap_mean, "
    "overlap_std, collisions_mean, blocked_mean, recoveries_mean, planner_share, switches_mean, "
    "wall_s, device"
).split(", ")


def test_summarize__mean_sample_std_and_student_t_interval():
    x = [1.0, 2.0, 4.0, 7.0]
    s = summarize(x)
    assert s["n"] == 4 and math.isclose(s["mean"], 3.5)
    assert math.isclose(s["std"], np.std(x, ddof=1))
    assert math.isclose(s["ci95"], stats.t.ppf(0.975, 3) * np.std(x, ddof=1) / 2)
    one = summarize([5.0])
    assert one["mean"] == 5.0 and math.isnan(one["std"]) and math.isnan(one["ci95"])
    assert math.isnan(summarize([])["mean"])


def test_aggregate__el_success_is_over_successes_only_and_nan_without_any():
    eps = [
        {"success": True, "t_star": 10, "el_all": 10},
        {"success": False, "t_star": None, "el_all": 40},
        {"success": True, "t_star": 20, "el_all": 20},
    ]
    for e in eps:
        e.update(
            overlap=0.0,
            collisions=0,
            blocked=0,
            recoveries=0,
            planner_share=0.0,
            switches=0.0,
            steps=e["el_all"],
            final_coverage=1.0,
            wall_s=0.1,
            wall_s_per_step=0.01,
        )
    agg = aggregate(eps)
    assert agg["el_success"]["mean"] == 15.0 and agg["el_success"]["n"] == 2
    assert math.isclose(agg["el_all"]["mean"], 70 / 3)
    assert math.isclose(agg["success"]["mean"], 2 / 3)
    none = aggregate([e for e in eps if not e["success"]])
    assert math.isnan(none["el_success"]["mean"]) and none["el_success"]["n"] == 0


def test_write_results_csv__exact_columns_and_nan_as_empty(tmp_path):
    assert list(RESULTS_COLUMNS) == COLUMNS
    row = {c: 1 for c in COLUMNS} | {"setting": "s", "el_success_mean": math.nan}
    path = write_results_csv(tmp_path / "results.csv", [row])
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == COLUMNS and rows[0]["el_success_mean"] == ""
    assert not list(tmp_path.glob("*.tmp"))  # written through a tmp file, then renamed


def test_evaluate__writes_results_metrics_and_records(tmp_path):
    env = EnvConfig(size=12, robots=2, dynamic_obstacles=2, max_steps=40)
    cfg = EvalConfig(runs=3, record=2, progress=False, env=env, executor=RandomExecutorConfig(),
                     allocator=NearestAllocatorConfig())  # fmt: skip
    row = evaluate(cfg, tmp_path)
    name = "s12_n2_d2_nearest_random"
    assert row["setting"] == name and row["gate"] == "none" and row["runs"] == 3
    with open(tmp_path / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and list(rows[0]) == COLUMNS and rows[0]["setting"] == name
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    setting = metrics["settings"][name]
    assert metrics["version"] and "student-t" in metrics["ci_method"]
    assert len(setting["episodes"]) == 3
    for key in ("success", "el_all", "overlap", "collisions", "el_success", "planner_share"):
        assert set(setting["aggregate"][key]) == {"mean", "std", "ci95", "n"}
    ep = setting["episodes"][0]
    for key in (
        "success",
        "t_star",
        "el_all",
        "overlap",
        "collisions",
        "blocked",
        "recoveries",
        "planner_share",
        "switches",
        "coverage",
        "wall_s",
        "wall_s_per_step",
        "device",
    ):
        assert key in ep, key
    assert len(ep["coverage"]) == ep["steps"] + 1
    assert math.isclose(
        float(rows[0]["el_all_mean"]), setting["aggregate"]["el_all"]["mean"], rel_tol=1e-5
    )
    for k in range(2):
        _, m = read_episode(tmp_path / "episodes" / name / f"episode_{k}.npz")
        assert m == setting["episodes"][k]
    assert not (tmp_path / "episodes" / name / "episode_2.npz").exists()
