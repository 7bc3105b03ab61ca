"""Public TorchRL transforms for `ExplorationEnv`: the training reward shaping and the
action mask for wrapped or batched envs.

    from torchrl.envs import SerialEnv, TransformedEnv
    from vorl_trl.env import make_env
    from vorl_trl.training import ExplorationShaping, FeasibleActionMask

    env = TransformedEnv(make_env(size=64, robots=64, batch_size=16), ExplorationShaping())
    env = TransformedEnv(SerialEnv(2, make_env), FeasibleActionMask())
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import ActionMask, Transform

from vorl_trl.env import ExplorationEnv
from vorl_trl.env.dynamics import FREE
from vorl_trl.errors import ConfigError
from vorl_trl.planning.bfs import UNREACHABLE, goal_distances

REWARD = ("agents", "reward")
ACTION = ("agents", "action")
MASK = ("agents", "action_mask")


class FeasibleActionMask(ActionMask):
    """TorchRL's `ActionMask` on ("agents", "action") / ("agents", "action_mask"), correct under
    partial resets: after a partial reset TorchRL hands the transform a reset tensordict whose
    rows of the worlds that were not reset are zeros (`EnvBase._reset_proc_data`), and
    `ActionMask` would write their all-False mask into the spec (the next `rand_action` fails or
    draws from nothing). Here those rows keep the mask the spec already holds."""

    def __init__(self, action_key=ACTION, mask_key=MASK):
        super().__init__(action_key, mask_key)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        mask = tensordict_reset.get(self.in_keys[1])  # [*batch, N, 5]
        held = self.action_spec.mask
        if tensordict is not None and "_reset" in tensordict.keys() and held is not None:
            reset = tensordict.get("_reset").reshape(mask.shape[: tensordict.batch_dims])
            reset = reset.reshape(reset.shape + (1,) * (mask.ndim - reset.ndim))
            mask = torch.where(reset.to(mask.device), mask, held.to(mask.device))
        self.action_spec.update_mask(mask.to(self.action_spec.device))
        return tensordict_reset


class ExplorationShaping(Transform):
    """Adds per-robot shaping terms to ("agents", "reward") [B, N, 1] of an `ExplorationEnv`:

    * progress: `progress` * (distance to the goal the robot held before the step - distance to
      that same goal after the step). The goal it held counts, not the next one: a frontier goal
      usually stops being a frontier (and is reassigned) on the very step that brings the robot
      close enough to sense past it, so "reached" alone almost never fires. `metric="bfs"`
      (default) measures the distance as the planner does, by BFS over the known-free cells of
      the shared map before the step (so a detour around a wall is progress, and walking into a
      dead end is not); where the goal is unreachable there it falls back to Manhattan.
      `metric="manhattan"` uses the Manhattan distance throughout. Robots without a goal get 0.
    * no move: `no_move` for a step that left the robot on its cell (blocked or stay), on top
      of the env's own `reward.no_move` (training sets that one in conf/env/train.yaml).

    Finished worlds are frozen and get 0. Only the reward reads the map; the policy's
    observation is unchanged (docs/spec.md section 4). The transform reads the world of the env it
    wraps (`parent.base_env.world`), so it goes on each `ExplorationEnv` (inside the worker of
    a `ParallelEnv`, not around it); it snapshots the robots and goals before every step.
    """

    def __init__(self, progress: float = 0.05, metric: str = "bfs", no_move: float = 0.0):
        super().__init__(in_keys=[], out_keys=[])
        if metric not in ("bfs", "manhattan"):
            raise ConfigError(f"shaping.metric={metric!r}: use bfs or manhattan")
        self.progress, self.metric, self.no_move = float(progress), metric, float(no_move)
        self._before: tuple[torch.Tensor, ...] | None = None

    def _world(self):
        env = getattr(self.parent, "base_env", None)
        if not isinstance(env, ExplorationEnv):
            raise RuntimeError(
                "ExplorationShaping must wrap an ExplorationEnv (vorl_trl.env.make_env), "
                f"not {type(env).__name__}"
            )
        return env.world

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        w = self._world()
        pos, goal = w.robot_pos.clone(), w.goals.clone()  # [B, N, 2]
        active = ~w.done  # [B]
        dist = None
        if self.progress and self.metric == "bfs":
            # [B, N, 5]: distance at the robot's cell and at the cells of actions 1..4
            dist = goal_distances(w.known_as(w.cfg.stale_marks) == FREE, pos, goal, (goal[..., 0] >= 0) & active[:, None])
        self._before = (pos, goal, active, dist)
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self._before is None:  # a step not seen by _inv_call (not through this env)
            raise RuntimeError("ExplorationShaping: step without the pre-step snapshot")
        w = self._world()
        pos, goal, active, dist = self._before
        self._before = None
        moved = (w.robot_pos != pos).any(-1)  # [B, N]
        bonus = torch.zeros(moved.shape, device=moved.device)
        if self.progress:
            has_goal = goal[..., 0] >= 0
            gain = (goal - pos).abs().sum(-1) - (goal - w.robot_pos).abs().sum(-1)  # [B, N]
            if dist is not None:
                # Neighbouring cells differ by exactly 1 in BFS distance; entries not below
                # the robot's own may be UNREACHABLE (the search stops at the robot).
                action = tensordict.get(ACTION).long()
                closer = dist.gather(2, action.unsqueeze(2)).squeeze(2) < dist[..., 0]
                bfs_gain = torch.where(moved, torch.where(closer, 1, -1), 0)
                gain = torch.where(dist[..., 0] < UNREACHABLE, bfs_gain, gain)
            bonus = bonus + self.progress * (gain * has_goal).float()
        if self.no_move:
            bonus = bonus + self.no_move * (~moved).float()
        bonus = bonus * active.unsqueeze(1)
        next_tensordict.set(REWARD, next_tensordict.get(REWARD) + bonus.unsqueeze(-1))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        self._before = None
        return tensordict_reset

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(progress={self.progress}, metric={self.metric!r}, "
                f"no_move={self.no_move})")  # fmt: skip
