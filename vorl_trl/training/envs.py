"""The training env: `ExplorationEnv` + goal provider + shaping/bookkeeping transforms."""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import Compose, EnvBase, RewardSum, TensorDictPrimer, TransformedEnv

from vorl_trl.env import ExplorationEnv, GoalProvider, NearestFrontierGoals
from vorl_trl.env.config import ConfigError, EnvConfig
from vorl_trl.env.dynamics import FREE
from vorl_trl.execution.policy import PolicyConfig
from vorl_trl.planning.astar import goal_distances
from vorl_trl.planning.distance import UNREACHABLE

EPISODE_REWARD = ("agents", "episode_reward")
REWARD = ("agents", "reward")


def make_goal_provider(option: Any, env_cfg: EnvConfig) -> GoalProvider:
    """The allocator named by `option.name`: `nearest` (also for None) or one of
    `vorl_trl.allocation.ALLOCATORS`."""
    name = "nearest" if option is None else option.name
    if name == "nearest":
        return NearestFrontierGoals(env_cfg.reassign_every)
    registry: dict = {}
    if importlib.util.find_spec("vorl_trl.allocation") is not None:
        registry = getattr(importlib.import_module("vorl_trl.allocation"), "ALLOCATORS", {})
    cls = registry.get(name)
    if cls is None:
        raise ConfigError(
            f"allocator={name!r} is not registered; known: {sorted(['nearest', *registry])}"
        )
    if hasattr(cls, "from_config"):
        return cls.from_config(option, reassign_every=env_cfg.reassign_every)
    return cls(reassign_every=env_cfg.reassign_every)


class TrainExplorationEnv(ExplorationEnv):
    """`ExplorationEnv` with two training-only changes (the evaluated env is untouched):

    * progress shaping: each robot's reward gets `progress` * (distance to the goal it held
      before the step - distance to that same goal after the step). The goal it held counts, not
      the next one: a frontier goal usually stops being a frontier (and is reassigned) on the
      very step that brings the robot close enough to sense past it, so "reached" alone almost
      never fires. Finished worlds are frozen and get 0. `metric="bfs"` (default) measures the
      distance as the planner does, by BFS over the known-free cells of the shared map before
      the step (so a detour around a wall is progress, and walking into a dead end is not);
      where the goal is unreachable there it falls back to Manhattan. `metric="manhattan"` uses
      the Manhattan distance throughout. Only the reward reads the map; the policy's
      observation is unchanged (SPEC section 4).
    * worlds already explored at reset are redrawn: at p_occ near 0.45 the largest free component
      of a 64x64 map can be a few hundred cells, which 64 robots sense completely at t = 0; such a
      world would come out of reset done, which TorchRL rejects. Its next episode is taken.
    """

    def __init__(self, *args, progress: float = 0.0, metric: str = "bfs", **kwargs):
        super().__init__(*args, **kwargs)
        if metric not in ("bfs", "manhattan"):
            raise ConfigError(f"shaping.metric={metric!r}: use bfs or manhattan")
        self.progress = float(progress)
        self.metric = metric

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        w = self.world
        pos, goal = w.robot_pos.clone(), w.goals.clone()  # [B, N, 2]
        has_goal = goal[..., 0] >= 0  # [B, N]
        if self.progress and self.metric == "bfs":
            # [B, N, 5]: distance at the robot's cell and at the cells of actions 1..4
            d = goal_distances(w.known == FREE, pos, goal, has_goal & ~w.done.unsqueeze(1))
        out = super()._step(tensordict)
        if self.progress:
            gain = (goal - pos).abs().sum(-1) - (goal - w.robot_pos).abs().sum(-1)  # [B, N]
            if self.metric == "bfs":
                # Neighbouring cells differ by exactly 1 in BFS distance; entries not below
                # the robot's own may be UNREACHABLE (the search stops at the robot).
                action = tensordict.get(("agents", "action")).long()
                moved = (w.robot_pos != pos).any(-1)
                closer = d.gather(2, action.unsqueeze(2)).squeeze(2) < d[..., 0]
                bfs_gain = torch.where(moved, torch.where(closer, 1, -1), 0)
                gain = torch.where(d[..., 0] < UNREACHABLE, bfs_gain, gain)
            bonus = self.progress * (gain * has_goal).unsqueeze(-1).float()
            out.set(REWARD, out.get(REWARD) + bonus)
        return out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        out = super()._reset(tensordict, **kwargs)
        for _ in range(100):
            again = self.world.done
            if not bool(again.any()):
                break
            redo = TensorDict(
                {"_reset": again.unsqueeze(1)}, batch_size=self.batch_size, device=self.device
            )
            out = super()._reset(redo)
        return out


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
) -> EnvBase:
    """B=`num_envs` worlds (world ids from `world_offset`) of `TrainExplorationEnv` (progress
    shaping by `metric` when `progress` != 0), a per-robot episode return ("agents", "episode_reward") and, for a GRU
    policy, a zero-initialised ("agents", "rnn_h") primer. A top-level function, so that
    `functools.partial` of it can be sent to collector worker processes."""
    if policy_cfg.reads_extras and not env_cfg.obs_extras:
        env_cfg = dataclasses.replace(env_cfg, obs_extras=True)
    base = TrainExplorationEnv(
        env_cfg, num_envs, seed=seed, device=device,
        goal_provider=make_goal_provider(allocator, env_cfg), world_offset=world_offset,
        progress=progress, metric=metric,
    )  # fmt: skip
    transforms = [RewardSum(in_keys=[REWARD], out_keys=[EPISODE_REWARD])]
    if policy_cfg.gru:
        B, N = num_envs, env_cfg.robots
        spec = Unbounded(shape=(B, N, policy_cfg.hidden), device=base.device)
        transforms.append(TensorDictPrimer({("agents", "rnn_h"): spec}, expand_specs=False))
    return TransformedEnv(base, Compose(*transforms))
