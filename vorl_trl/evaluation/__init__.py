"""Batched evaluation: rollouts, episode records, aggregation and the run's output files
(imported on first use)."""

from __future__ import annotations

from vorl_trl.lazy import lazy_exports

_EXPORTS = {
    "ALLOCATORS": "vorl_trl.evaluation.components",
    "CI_METHOD": "vorl_trl.evaluation.aggregate",
    "EVAL_SEED": "vorl_trl.evaluation.config",
    "EXECUTORS": "vorl_trl.evaluation.components",
    "EvalConfig": "vorl_trl.evaluation.config",
    "NearestAllocatorConfig": "vorl_trl.env.config",
    "RECORD_SPEC": "vorl_trl.evaluation.record",
    "RESULTS_COLUMNS": "vorl_trl.evaluation.aggregate",
    "RandomExecutorConfig": "vorl_trl.execution.config",
    "RolloutResult": "vorl_trl.evaluation.rollout",
    "Setting": "vorl_trl.evaluation.aggregate",
    "aggregate": "vorl_trl.evaluation.aggregate",
    "build_allocator": "vorl_trl.evaluation.components",
    "build_executor": "vorl_trl.evaluation.components",
    "check_record": "vorl_trl.evaluation.record",
    "episode_metrics": "vorl_trl.evaluation.aggregate",
    "episode_path": "vorl_trl.evaluation.record",
    "evaluate": "vorl_trl.evaluation.experiment",
    "prepare": "vorl_trl.evaluation.runner",
    "read_episode": "vorl_trl.evaluation.record",
    "rollout": "vorl_trl.evaluation.rollout",
    "setting_of": "vorl_trl.evaluation.runner",
    "summarize": "vorl_trl.evaluation.aggregate",
    "write_episode": "vorl_trl.evaluation.record",
    "write_results_csv": "vorl_trl.evaluation.aggregate",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
