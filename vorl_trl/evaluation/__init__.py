"""Batched evaluation: rollouts, episode records, aggregation and the run's output files."""

from __future__ import annotations

from vorl_trl.env.goals import NearestAllocatorConfig
from vorl_trl.evaluation.aggregate import (
    CI_METHOD,
    RESULTS_COLUMNS,
    Setting,
    aggregate,
    episode_metrics,
    summarize,
    write_results_csv,
)
from vorl_trl.evaluation.components import ALLOCATORS, EXECUTORS, build_allocator, build_executor
from vorl_trl.evaluation.config import EVAL_SEED, EvalConfig
from vorl_trl.evaluation.experiment import evaluate
from vorl_trl.evaluation.record import (
    RECORD_SPEC,
    check_record,
    episode_path,
    read_episode,
    write_episode,
)
from vorl_trl.evaluation.rollout import RolloutResult, rollout
from vorl_trl.evaluation.runner import prepare, setting_of
from vorl_trl.execution.base import RandomExecutorConfig

__all__ = [
    "ALLOCATORS",
    "CI_METHOD",
    "EXECUTORS",
    "EVAL_SEED",
    "RECORD_SPEC",
    "RESULTS_COLUMNS",
    "EvalConfig",
    "NearestAllocatorConfig",
    "RandomExecutorConfig",
    "RolloutResult",
    "Setting",
    "aggregate",
    "build_allocator",
    "build_executor",
    "check_record",
    "episode_metrics",
    "episode_path",
    "evaluate",
    "prepare",
    "read_episode",
    "rollout",
    "setting_of",
    "summarize",
    "write_episode",
    "write_results_csv",
]
