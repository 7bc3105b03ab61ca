"""`comm=limited` in the evaluation loop: the allocator and the executor read each robot's map.

Two wrappers around any allocator and executor, with no change to the step loop:

- `CommGoalProvider` runs the allocator on the channel's B * N robot views (`RobotViews`): view
  (b, i) is world b as robot i knows it, and only robot i is reassigned there; its goal is
  written back to world b. Conflicting claims (a robot reassigned to a cell that a teammate's
  goal is) are counted.
- `CommExecutor` hands its executor a `RobotMapView` of the world: the same world, with
  `traversable()` [B, N, H, W] (robot i's own map, what the planner and the gate's goal distance
  route on) and `robot_known` [B, N, H, W]; the local observation reads the shared map, which
  equals robot i's map in its sensing window. Its `observe` steps the channel after the world's
  step (the hook after the sensing update); its `reset` resets the channel.

`wrap(cfg, world, seed, allocator, executor)` builds the channel and both wrappers.
"""

from __future__ import annotations

from typing import Any

import torch

from vorl_trl.env.comm import CommChannel, CommConfig
from vorl_trl.env.goals import GoalProvider
from vorl_trl.execution.base import ExecOutput, Executor


class RobotMapView:
    """The world as the executors see it under comm=limited (everything else delegated)."""

    def __init__(self, world, channel: CommChannel):
        object.__setattr__(self, "_world", world)
        object.__setattr__(self, "_channel", channel)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._world, name, value)

    @property
    def robot_known(self) -> torch.Tensor:
        """[B, N, H, W] int8: each robot's map."""
        return self._channel.robot_known()

    def traversable(self) -> torch.Tensor:
        """[B, N, H, W] bool: robot i's routable cells (`CommChannel.robot_traversable`)."""
        return self._channel.robot_traversable(self._world)


class CommGoalProvider(GoalProvider):
    """An allocator run per robot on what that robot knows (see the module docstring)."""

    def __init__(self, inner: GoalProvider, channel: CommChannel):
        super().__init__(inner.reassign_every)
        self.inner, self.channel = inner, channel

    def update(
        self, world, fidelity: torch.Tensor | None = None, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        self.channel.set_fidelity(fidelity)
        views = self.channel.allocator_views(world)
        need = views.diagonal
        if mask is not None:
            need = need & mask.to(world.device).repeat_interleave(world.N).unsqueeze(1)
        before = world.goals.clone()
        self.inner.update(views, views.fidelity(fidelity), need)
        goals = views.own(views.goals)
        world.goals = goals
        self.channel.count_conflicts(conflicts(before, goals))
        return world.goals


def conflicts(before: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """[B] robots whose goal changed to a cell that a teammate's goal is now."""
    N = goals.shape[1]
    moved = (goals != before).any(-1) & (goals[..., 0] >= 0)  # [B, N]
    same = (goals.unsqueeze(2) == goals.unsqueeze(1)).all(-1)  # [B, i, j]
    same = same & ~torch.eye(N, dtype=torch.bool, device=goals.device)
    return (moved & same.any(2)).sum(1)


class CommExecutor(Executor):
    """An executor that reads each robot's own map (see the module docstring)."""

    def __init__(self, inner: Executor, channel: CommChannel):
        self.inner, self.channel = inner, channel
        self.stale_marks = inner.stale_marks

    def view(self, world) -> RobotMapView:
        return RobotMapView(world, self.channel)

    def reset(self, world, mask: torch.Tensor | None = None) -> None:
        self.channel.reset(world, mask)
        self.inner.reset(self.view(world), mask)

    def fidelity(self, world) -> torch.Tensor | None:
        return self.inner.fidelity(self.view(world))

    def act(self, world) -> ExecOutput:
        return self.inner.act(self.view(world))

    def observe(self, world, out: ExecOutput, info) -> None:
        self.channel.step(world, ~world.done | info.newly_done)
        self.inner.observe(self.view(world), out, info)

    def __getattr__(self, name: str) -> Any:  # e.g. HybridExecutor.recoveries
        if name in ("inner", "channel"):
            raise AttributeError(name)
        return getattr(self.inner, name)


def wrap(
    cfg: CommConfig, world, seed: int, allocator: GoalProvider, executor: Executor, record: int = 0
) -> tuple[GoalProvider, Executor, CommChannel]:
    """(allocator, executor, channel) of a comm=limited rollout of `world`."""
    channel = CommChannel(cfg, world, seed, record=record)
    return CommGoalProvider(allocator, channel), CommExecutor(executor, channel), channel
