"""The batched exploration world and its TorchRL environment."""

from __future__ import annotations

from vorl_trl.env.config import EnvConfig, RewardConfig
from vorl_trl.env.exploration_env import ExplorationEnv, make_env
from vorl_trl.env.goals import GoalProvider, NearestFrontierGoals
from vorl_trl.env.world import StepInfo, World
from vorl_trl.errors import ConfigError

__all__ = [
    "ConfigError",
    "EnvConfig",
    "ExplorationEnv",
    "GoalProvider",
    "NearestFrontierGoals",
    "RewardConfig",
    "StepInfo",
    "World",
    "make_env",
]
