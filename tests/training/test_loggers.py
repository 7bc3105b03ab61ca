"""Metric logs through TorchRL's loggers (vorl_trl/loggers.py): the backend from the config, one
tag scheme for training and evaluation, HParams of a run's final state."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from vorl_trl.env import EnvConfig
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation import EvalConfig, evaluate
from vorl_trl.loggers import COVERAGE_CURVE, EVAL_TAGS, check_backend, read_csv_scalars
from vorl_trl.training import ppo
from vorl_trl.training.config import CollectorConfig, LoggerConfig, TrainConfig

# the evaluation metrics that training's periodic evaluation and vorl-eval both log
TRAIN_EVAL_TAGS = [EVAL_TAGS[k] for k in ("success", "el_all", "overlap", "final_coverage")]


def _tiny(backend: str, total: int, resume: Path | None = None) -> TrainConfig:
    cfg = TrainConfig()
    cfg.env.size, cfg.env.robots, cfg.env.dynamic_obstacles = 16, 4, 2
    cfg.collector = CollectorConfig(total_frames=total, frames_per_batch=1024, num_envs=4)
    cfg.eval.num_envs, cfg.eval.max_steps = 1, 8
    cfg.logger = LoggerConfig(backend=backend, progress_bar=False)
    cfg.resume = str(resume) if resume is not None else None
    return cfg


def test_loggers__a_backend_is_checked_with_the_config():
    assert check_backend("csv") == "csv"
    with pytest.raises(ConfigError, match="logger.backend='nope': use one of tensorboard, csv"):
        TrainConfig(logger=LoggerConfig(backend="nope")).validate()
    with pytest.raises(ConfigError, match="logger='nope'"):
        EvalConfig(logger="nope").validate()
    TrainConfig(logger=LoggerConfig(backend="nope", tensorboard=False)).validate()  # logs off
    if importlib.util.find_spec("wandb") is None:
        with pytest.raises(ConfigError, match="needs the `wandb` package"):
            check_backend("wandb")


def test_loggers__csv_training_then_resume_keeps_each_step_once_and_the_final_hparams(tmp_path):
    run = tmp_path / "run"
    ppo.train(_tiny("csv", 2048), run)
    scalars = read_csv_scalars(run / "tb")
    assert [s for s, _ in scalars["train/reward"]] == [1024, 2048]
    assert "time/frames_per_s" in scalars
    assert set(TRAIN_EVAL_TAGS) <= set(scalars)  # the names vorl-eval logs too (below)
    hparams = (run / "tb" / "texts" / "hparams0.txt").read_text()
    assert "collector.total_frames: 2048" in hparams and "hparam/eval/success_rate" in hparams
    # a point an interrupted sitting logged after its checkpoint is dropped at resume
    with open(run / "tb" / "scalars" / "train" / "reward.csv", "a") as fh:
        fh.write("4096,0.5\n")
    ppo.train(_tiny("csv", 3072, resume=run / "checkpoints" / "last.pt"), run)
    scalars = read_csv_scalars(run / "tb")
    assert [s for s, _ in scalars["train/reward"]] == [1024, 2048, 3072]
    hparams = (run / "tb" / "texts" / "hparams0.txt").read_text()
    assert "collector.total_frames: 3072" in hparams and "total_frames: 2048" not in hparams
    assert sorted(p.name for p in (run / "tb" / "texts").iterdir()) == ["hparams0.txt"]


def test_loggers__tensorboard_hparams_of_a_resumed_run_are_its_final_state(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    ppo.train(_tiny("tensorboard", 1024), run)
    ppo.train(_tiny("tensorboard", 2048, resume=run / "checkpoints" / "last.pt"), run)
    events = list((run / "tb" / "hparams").glob("events.out.tfevents.*"))
    assert len(events) == 1  # the first sitting's HParams were replaced
    acc = EventAccumulator(str(run / "tb" / "hparams"))
    acc.Reload()
    assert [e.step for e in acc.Scalars("hparam/eval/success_rate")] == [2048]
    main = EventAccumulator(str(run / "tb"))
    main.Reload()
    assert [e.step for e in main.Scalars("train/reward")] == [1024, 2048]


def test_loggers__evaluation_logs_the_same_tags_and_its_hparams(tmp_path):
    env = EnvConfig(size=12, robots=2, dynamic_obstacles=1, max_steps=12)
    row = evaluate(EvalConfig(runs=2, progress=False, env=env, logger="csv"), tmp_path)
    folder = tmp_path / "csv" / row["setting"]
    scalars = read_csv_scalars(folder)
    for tag in ("eval/success_rate", "eval/el_all", "eval/overlap", "eval/coverage", COVERAGE_CURVE):
        assert tag in scalars, tag
    assert scalars["eval/success_rate"] == [(0.0, row["sr_mean"])]
    assert len(scalars[COVERAGE_CURVE]) > 2  # a point per step t
    assert set(TRAIN_EVAL_TAGS) <= set(scalars)  # the names training's evaluations log
    hparams = (folder / "texts" / "hparams0.txt").read_text()
    assert "env.size: 12" in hparams and "hparam/eval/success_rate" in hparams
