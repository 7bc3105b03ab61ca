"""The executor interface that the executors of this package implement: (world, goals) ->
actions, plus a registry of executors by name.

An executor sees the world object but a learned one reads only the local observation and its
goal (docs/spec.md section 4). `EXECUTORS` (a `vorl_trl.registry.Registry`) holds the `executor`
group: the dataclass `<Name>ExecutorConfig` (field `name` = the registry key, `associated_class()` =
`<Name>Executor`) <-> `conf/executor/<name>.yaml`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from vorl_trl.env.config import check_seed
from vorl_trl.env.rng import keyed_uniform
from vorl_trl.env.world import World
from vorl_trl.execution.config import EXECUTORS, RandomExecutorConfig  # noqa: F401 - re-exported

# Branch codes of the episode record (docs/spec.md section 7).
REACTIVE, PLANNER, RECOVERY = 0, 1, 2


@dataclass
class ExecOutput:
    """One step's decision for every robot."""

    actions: torch.Tensor  # [B, N] long, 0..4
    branch: torch.Tensor  # [B, N] int8: REACTIVE, PLANNER or RECOVERY
    fidelity: torch.Tensor | None = None  # [B, N] float p_{i,t}, None when the executor has none
    features: torch.Tensor | None = None  # [B, N, F] gate features z_{i,t} behind p (gated executors)
    label: torch.Tensor | None = None  # [B, N] float online-adaptation label of this step
    labelled: torch.Tensor | None = None  # [B, N] bool: label is a pair the update learns from


class Executor:
    """Base class. Per step: `fidelity` (before the allocator reassigns goals), `act`, then
    `World.step`, then `observe`; `reset` when worlds (re)start."""

    # how `env.stale_marks=auto` reads stale dynamic-obstacle marks for this executor (and its
    # allocator): what the executor itself can move through
    stale_marks: ClassVar[str] = "passable"

    def reset(self, world: World, mask: torch.Tensor | None = None) -> None:
        """Clear per-robot state of the worlds where mask [B] is True (all when None)."""

    def fidelity(self, world: World) -> torch.Tensor | None:
        """p_{i,t} [B, N] for the allocator, computed before goals are reassigned; None when the
        executor has no fidelity estimate (allocators then use p = 1)."""
        return None

    def act(self, world: World) -> ExecOutput:
        raise NotImplementedError

    def observe(self, world: World, out: ExecOutput, info) -> None:
        """Called after `World.step` with the step's `StepInfo` (for history-based executors)."""


class RandomExecutor(Executor):
    """Uniform over the feasible actions S_{i,t}. Each draw is keyed by (seed, world, episode,
    step, robot, action) (docs/spec.md section 6), so world k's trajectory does not depend on the
    batch."""

    def __init__(self, seed: int = 0, device: str | torch.device = "cpu"):
        self.seed = check_seed(seed)

    def act(self, world: World) -> ExecOutput:
        mask = world.action_mask()  # [B, N, 5]
        B, N, A = mask.shape
        dev = mask.device
        u = keyed_uniform(
            self.seed,
            world.world_id.view(B, 1, 1),
            world.episode.view(B, 1, 1),
            world.t.view(B, 1, 1),
            torch.arange(N, device=dev).view(1, N, 1),
            torch.arange(A, device=dev).view(1, 1, A),
            0x52414E44,
        )  # [B, N, 5]
        actions = torch.where(mask, u, -1.0).argmax(-1)
        branch = torch.full_like(actions, REACTIVE, dtype=torch.int8)
        return ExecOutput(actions, branch)
