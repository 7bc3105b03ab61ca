"""The batched exploration world and its TorchRL environment (imported on first use: the
package and its config module load without torch)."""

from __future__ import annotations

from vorl_trl.lazy import lazy_exports

_EXPORTS = {
    "ConfigError": "vorl_trl.errors",
    "EnvConfig": "vorl_trl.env.config",
    "ExplorationEnv": "vorl_trl.env.exploration_env",
    "ExplorationParallelEnv": "vorl_trl.env.pettingzoo",
    "GoalProvider": "vorl_trl.env.goals",
    "LiveMaskCategorical": "vorl_trl.env.action_mask",
    "NearestFrontierGoals": "vorl_trl.env.goals",
    "RewardConfig": "vorl_trl.env.config",
    "StepInfo": "vorl_trl.env.world",
    "World": "vorl_trl.env.world",
    "make_env": "vorl_trl.env.exploration_env",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
