"""The training env: `ExplorationEnv` + goal provider + shaping/bookkeeping transforms."""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torchrl.data import Unbounded
from torchrl.envs import Compose, EnvBase, RewardSum, StepCounter, TensorDictPrimer, TransformedEnv

import vorl_trl.allocation  # noqa: F401 - registers the frontier allocators
from vorl_trl.env import ExplorationEnv, GoalProvider
from vorl_trl.env.config import EnvConfig
from vorl_trl.env.goals import ALLOCATORS, NearestAllocatorConfig
from vorl_trl.execution.policy import PolicyConfig
from vorl_trl.training.transforms import REWARD, ExplorationShaping

EPISODE_REWARD = ("agents", "episode_reward")


def make_goal_provider(option: Any, env_cfg: EnvConfig) -> GoalProvider:
    """The allocator `option` (an `allocator` group dataclass; None: nearest) names, with
    Delta_as of `env_cfg`; ConfigError for a name that is not registered."""
    option = NearestAllocatorConfig() if option is None else option
    return ALLOCATORS.build(option, reassign_every=env_cfg.reassign_every)


# TorchRL rejects a reset that comes out done: at p_occ near 0.45 the largest free component
# of a 64x64 map can be a few hundred cells, which 64 robots sense completely at t = 0. Such a
# world draws its next episode, up to this many times.
TRAIN_RESET_REDRAWS = 1600


def make_train_env(
    env_cfg: EnvConfig,
    policy_cfg: PolicyConfig,
    allocator: Any,
    progress: float,
    num_envs: int,
    seed: int,
    world_offset: int = 0,
    device: str | torch.device = "cpu",
    metric: str = "bfs",
    no_move: float = 0.0,
) -> EnvBase:
    """B=`num_envs` worlds (world ids from `world_offset`) of `ExplorationEnv` with the
    training reward shaping (`ExplorationShaping`: progress by `metric`, extra `no_move`),
    a per-robot episode return ("agents", "episode_reward"), the step count and, for a GRU policy, a
    zero-initialised ("agents", "rnn_h") primer. A top-level function, so that
    `functools.partial` of it can be sent to collector worker processes."""
    if policy_cfg.reads_extras and not env_cfg.obs_extras:
        env_cfg = dataclasses.replace(env_cfg, obs_extras=True)
    if policy_cfg.dynamic_trail and not env_cfg.obs_trail:
        env_cfg = dataclasses.replace(env_cfg, obs_trail=True)
    base = ExplorationEnv(
        env_cfg, num_envs, seed=seed, device=device,
        goal_provider=make_goal_provider(allocator, env_cfg), world_offset=world_offset,
        reset_redraws=TRAIN_RESET_REDRAWS,
    )  # fmt: skip
    transforms = [
        ExplorationShaping(progress=progress, metric=metric, no_move=no_move),  # before RewardSum
        RewardSum(in_keys=[REWARD], out_keys=[EPISODE_REWARD]),
        StepCounter(),  # "step_count" [B, 1]: the episode length at its end
    ]
    if policy_cfg.gru:
        B, N = num_envs, env_cfg.robots
        spec = Unbounded(shape=(B, N, policy_cfg.hidden), device=base.device)
        # the world's reset (the env also has per-robot ("agents", "_reset") keys)
        primer = TensorDictPrimer({("agents", "rnn_h"): spec}, expand_specs=False, reset_key="_reset")
        transforms.append(primer)
    return TransformedEnv(base, Compose(*transforms))
