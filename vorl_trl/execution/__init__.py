"""Executors that map (local observation, goal) to actions; importing this registers them."""

from __future__ import annotations

from vorl_trl.execution.astar import AstarExecutor, AstarExecutorConfig
from vorl_trl.execution.base import EXECUTORS, Executor, RandomExecutor
from vorl_trl.execution.dhc import DhcExecutor, DhcExecutorConfig, PicoExecutor, PicoExecutorConfig
from vorl_trl.execution.hybrid import (
    HybridExecutor,
    HybridExecutorConfig,
    RuleExecutor,
    RuleExecutorConfig,
)
from vorl_trl.execution.icbs import IcbsExecutor, IcbsExecutorConfig
from vorl_trl.execution.mats_lp import MatsLpExecutor, MatsLpExecutorConfig
from vorl_trl.execution.policy import EpomPolicy, PolicyConfig, load_policy, make_actor_critic
from vorl_trl.execution.rl_executor import RlExecutor, RlExecutorConfig

__all__ = [
    "EXECUTORS",
    "AstarExecutor",
    "AstarExecutorConfig",
    "Executor",
    "RandomExecutor",
    "DhcExecutor",
    "DhcExecutorConfig",
    "EpomPolicy",
    "HybridExecutor",
    "HybridExecutorConfig",
    "IcbsExecutor",
    "IcbsExecutorConfig",
    "MatsLpExecutor",
    "MatsLpExecutorConfig",
    "PicoExecutor",
    "PicoExecutorConfig",
    "PolicyConfig",
    "RlExecutor",
    "RlExecutorConfig",
    "RuleExecutor",
    "RuleExecutorConfig",
    "load_policy",
    "make_actor_critic",
]
