"""Experiments without Hydra: expansion, selection, scaling, the run dir, tables and plots."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from vorl_trl.env import EnvConfig
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation import RESULTS_COLUMNS, EvalConfig
from vorl_trl.evaluation.aggregate import coverage_matrix
from vorl_trl.evaluation.config import AxisConfig, ExperimentConfig, LevelConfig, PlotConfig
from vorl_trl.evaluation.experiment import (
    apply_scale,
    check_experiment,
    expand,
    run_experiment,
)
from vorl_trl.evaluation.plots import new_coverage
from vorl_trl.evaluation.tables import load_reference, paper_row


def _exp(**kw) -> ExperimentConfig:
    axes = [
        AxisConfig("map", [LevelConfig("40", ["env.size=40"], None, {"map_size": "40", "agents": "4"})]),
        AxisConfig("method", [
            LevelConfig("VORL-A*", ["executor=astar"], None, {"method": "VORL-A*"}),
            LevelConfig("VORL-RL", ["executor=rl"], None, {"method": "VORL-RL"}),
        ]),
        AxisConfig("D", [
            LevelConfig("8", ["env.dynamic_obstacles=8"], 8, {"dynamic_obstacles": "8"}),
            LevelConfig("16", ["env.dynamic_obstacles=16"], 16, {"dynamic_obstacles": "16"}),
        ]),
    ]  # fmt: skip
    return ExperimentConfig(name="t", axes=axes, reference="paper_table1_executors.csv", **kw)


def test_expand__is_the_product_of_the_axes_in_order():
    specs = expand(_exp())
    assert [tuple(s.labels.values()) for s in specs] == [
        ("40", "VORL-A*", "8"), ("40", "VORL-A*", "16"), ("40", "VORL-RL", "8"), ("40", "VORL-RL", "16"),
    ]  # fmt: skip
    assert specs[1].overrides == ["env.size=40", "executor=astar", "env.dynamic_obstacles=16"]
    assert specs[1].paper == {
        "map_size": "40",
        "agents": "4",
        "method": "VORL-A*",
        "dynamic_obstacles": "16",
    }
    assert specs[1].values["D"] == 16
    assert len(expand(ExperimentConfig(name="one"))) == 1


def test_expand__select_keeps_the_named_levels_only():
    assert [s.labels["method"] for s in expand(_exp(select=["VORL-RL"]))] == ["VORL-RL"] * 2
    specs = expand(_exp(select=["method=VORL-A*", "16"]))
    assert [(s.labels["method"], s.labels["D"]) for s in specs] == [("VORL-A*", "16")]
    with pytest.raises(ConfigError, match="'VORL-X' is no level"):
        check_experiment(_exp(select=["VORL-X"]))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"metrics": ["sr", "speed"]}, "unknown metric 'speed'"),
        ({"reference": "nope.csv"}, "no reference file 'nope.csv'"),
        ({"plots": [PlotConfig(kind="pie")]}, "kind must be one of"),
        ({"plots": [PlotConfig(kind="curves", x="method")]}, "needs a value"),
        ({"plots": [PlotConfig(kind="bars", series="colour")]}, "'colour' is not an axis"),
        ({"scale": 0.0}, "scale must be > 0"),
    ],
)
def test_check_experiment__bad_fields_fail_with_one_line(change, message):
    exp = _exp()
    for key, value in change.items():
        setattr(exp, key, value)
    with pytest.raises(ConfigError, match=message) as err:
        check_experiment(exp)
    assert "\n" not in str(err.value)


def test_check_experiment__paper_keys_must_be_columns_of_the_reference():
    exp = _exp()
    exp.axes[0].levels[0].paper = {"size": "40"}
    with pytest.raises(ConfigError, match="'size' is not a column"):
        check_experiment(exp)


def test_apply_scale__shrinks_sides_and_keeps_the_obstacle_density():
    cfg = apply_scale(EvalConfig(env=EnvConfig(size=80, robots=16, dynamic_obstacles=64)), 0.3)
    assert (cfg.env.size, cfg.env.robots, cfg.env.dynamic_obstacles) == (24, 16, 6)
    cfg = apply_scale(EvalConfig(env=EnvConfig(size=20, dynamic_obstacles=2)), 0.1)
    assert (cfg.env.size, cfg.env.dynamic_obstacles) == (8, 1)
    assert (
        apply_scale(EvalConfig(env=EnvConfig(dynamic_obstacles=0)), 0.5).env.dynamic_obstacles == 0
    )


def test_reference__paper_rows_are_found_by_their_keys():
    rows = load_reference("paper_table1_executors.csv")
    row = paper_row(
        rows,
        {"map_size": "80", "agents": "16", "dynamic_obstacles": "32", "method": "VORL-EXPLORE"},
    )
    assert (row["sr_mean"], row["el_mean"]) == ("0.96", "184.47")
    assert paper_row(rows, {"method": "nobody"}) is None
    gate = load_reference("paper_table2_gate_severe_traffic.csv")
    assert paper_row(gate, {"variant": "VORL_Adapt (Cold)"})["planner_share_pct"] == "37.8"


def _tiny_cfgs(n: int) -> list[EvalConfig]:
    return [
        EvalConfig(runs=3, record=1, progress=False, env=EnvConfig(size=12, robots=2, dynamic_obstacles=d, max_steps=20))
        for d in (1, 3)[:n]
    ]  # fmt: skip


def test_run_experiment__writes_rows_tables_and_plots_with_the_paper_beside(tmp_path):
    exp = ExperimentConfig(
        name="mini",
        title="Mini",
        reference="paper_table1_executors.csv",
        metrics=["sr", "el", "overlap", "planner_share"],
        axes=[
            AxisConfig("D", [
                LevelConfig("8", [], 8, {"map_size": "40", "agents": "4", "method": "VORL-A*", "dynamic_obstacles": "8"}),
                LevelConfig("16", [], 16, {"map_size": "40", "agents": "4", "method": "nobody"}),
            ])
        ],
        plots=[PlotConfig("bars", "bars", ["sr", "overlap"], series="D", band="std"),
               PlotConfig("curves", "curves", ["sr", "el"], x="D"),
               PlotConfig("cov", "coverage")],
    )  # fmt: skip
    specs = expand(exp)
    cfgs = _tiny_cfgs(2)
    cfgs[0].animate, cfgs[0].tensorboard = 1, True
    for c in cfgs:
        c.validate()
    lines: list[str] = []
    outputs = run_experiment(exp, specs, cfgs, tmp_path, log=lines.append)
    assert len(outputs) == 2 and len(lines) == 3
    with open(tmp_path / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["dynamic_obstacles"] for r in rows] == ["1", "3"] and tuple(
        rows[0]
    ) == RESULTS_COLUMNS
    assert not (tmp_path / "results.partial.csv").exists()
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics["settings"]) == {r["setting"] for r in rows}
    md = (tmp_path / "table.md").read_text()
    assert (
        "| D | SR | SR paper | EL | EL paper | Ω | Ω paper | π_plan (%) | π_plan (%) paper | runs |"
        in md
    )
    assert "0.91 ± 0.07" in md and "170.5 ± 10.2" in md  # the paper's VORL-A* 40x40 D=8
    assert md.count("–") >= 3  # no paper row for "nobody"
    tex = (tmp_path / "table.tex").read_text()
    assert r"\begin{tabular}{lrrrrrrrrr}" in tex and r"0.91 $\pm$ 0.07" in tex and "±" not in tex
    for name in ("bars", "curves", "cov"):
        assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    gif = tmp_path / "episodes" / rows[0]["setting"] / "episode_0.gif"
    assert gif.is_file() and gif.stat().st_size > 0
    assert any((tmp_path / "tensorboard").iterdir())
    # one run per setting, the same tag per metric (a sweep's jobs overlay in one chart)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runs = sorted(p.name for p in (tmp_path / "tensorboard").iterdir())
    assert runs == sorted({r["setting"] for r in rows})
    acc = EventAccumulator(str(tmp_path / "tensorboard" / runs[0]))
    acc.Reload()
    assert {"eval/success_rate", "eval/el_all", "eval/coverage", "eval/coverage_t"} <= set(
        acc.Tags()["scalars"]
    )  # the tags of training's evaluations (vorl_trl.loggers.EVAL_TAGS)


def test_run_experiment__settings_that_collide_fail_before_any_rollout(tmp_path, monkeypatch):
    from vorl_trl.evaluation import experiment

    rolled = []
    monkeypatch.setattr(experiment, "run_setting", lambda cfg, *a, **k: rolled.append(cfg))
    exp = ExperimentConfig(name="dup", axes=[AxisConfig("a", [LevelConfig("x"), LevelConfig("y")])])
    cfgs = [_tiny_cfgs(1)[0], _tiny_cfgs(1)[0]]  # two levels, one world: one setting name
    with pytest.raises(ConfigError, match="are the same setting"):
        run_experiment(exp, expand(exp), cfgs, tmp_path / "run")
    assert rolled == [] and not any((tmp_path / "run").rglob("*"))  # no rollout, no file


def test_coverage__ended_episodes_hold_their_last_value_and_normalise_from_zero():
    episodes = [{"coverage": [0.2, 0.5, 1.0]}, {"coverage": [0.5, 0.75]}]
    assert coverage_matrix(episodes).tolist() == [[0.2, 0.5, 1.0], [0.5, 0.75, 0.75]]
    np.testing.assert_allclose(new_coverage(episodes), [[0.0, 0.375, 1.0], [0.0, 0.5, 0.5]])


def test_run_experiment__killed_half_way_leaves_no_results_csv(tmp_path, monkeypatch):
    from vorl_trl.evaluation import experiment

    exp = ExperimentConfig(
        name="kill", axes=[AxisConfig("D", [LevelConfig("1"), LevelConfig("3")])]
    )
    cfgs = [EvalConfig(runs=2, progress=False, env=EnvConfig(size=12, robots=2, dynamic_obstacles=d, max_steps=10))
            for d in (1, 3)]  # fmt: skip
    real = experiment.run_setting
    calls = []

    def dies_on_the_second(cfg, out_dir, **kw):
        calls.append(cfg)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(cfg, out_dir, **kw)

    monkeypatch.setattr(experiment, "run_setting", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        experiment.run_experiment(exp, experiment.expand(exp), cfgs, tmp_path)
    assert not (tmp_path / "results.csv").exists()
    assert len(list(csv.DictReader(open(tmp_path / "results.partial.csv")))) == 1


def test_eval_config__gate_auto_is_the_whole_warm_static_preset_for_the_hybrid():
    from dataclasses import asdict

    from vorl_trl.execution.gate import GateConfig, WarmStaticGate
    from vorl_trl.execution.hybrid import HybridExecutorConfig

    def resolved(gate: GateConfig) -> GateConfig:
        cfg = EvalConfig(executor=HybridExecutorConfig(), gate=gate)
        cfg.validate()
        return cfg.gate

    auto = resolved(GateConfig(name="auto"))
    assert asdict(auto) == asdict(WarmStaticGate())  # features, prior, init, online: all of it
    assert auto.features == "vorl" and auto.init == "warm" and not auto.online
    # a field given with gate=auto stays the user's
    mine = resolved(GateConfig(name="auto", tau_high=0.8, prior=0.5))
    assert mine.tau_high == 0.8 and mine.prior == 0.5 and mine.features == "vorl"
