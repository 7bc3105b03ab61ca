"""Executors that map (local observation, goal) to actions; importing this package registers
their configs (`vorl_trl.execution.config`, torch-free), the classes load on first use."""

from __future__ import annotations

import vorl_trl.execution.config  # noqa: F401 - registers the executors' configs
from vorl_trl.lazy import lazy_exports

_EXPORTS = {
    "AstarExecutor": "vorl_trl.execution.astar",
    "AstarExecutorConfig": "vorl_trl.execution.config",
    "DhcExecutor": "vorl_trl.execution.dhc",
    "DhcExecutorConfig": "vorl_trl.execution.config",
    "EXECUTORS": "vorl_trl.execution.config",
    "EpomPolicy": "vorl_trl.execution.policy",
    "Executor": "vorl_trl.execution.base",
    "HybridExecutor": "vorl_trl.execution.hybrid",
    "HybridExecutorConfig": "vorl_trl.execution.config",
    "IcbsExecutor": "vorl_trl.execution.icbs",
    "IcbsExecutorConfig": "vorl_trl.execution.config",
    "MatsLpExecutor": "vorl_trl.execution.mats_lp",
    "MatsLpExecutorConfig": "vorl_trl.execution.config",
    "PicoExecutor": "vorl_trl.execution.dhc",
    "PicoExecutorConfig": "vorl_trl.execution.config",
    "PolicyConfig": "vorl_trl.execution.config",
    "RandomExecutor": "vorl_trl.execution.base",
    "RlExecutor": "vorl_trl.execution.rl_executor",
    "RlExecutorConfig": "vorl_trl.execution.config",
    "RuleExecutor": "vorl_trl.execution.hybrid",
    "RuleExecutorConfig": "vorl_trl.execution.config",
    "load_policy": "vorl_trl.execution.policy",
    "make_actor_critic": "vorl_trl.execution.policy",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
