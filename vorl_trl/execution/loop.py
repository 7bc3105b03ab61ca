"""One step of the exploration loop (paper Algorithm 1), written here once for every caller:
the evaluation rollout, PPO's evaluation, the gate's warm-start and probe rollouts, the
allocation benchmark and the tests.

Per step, data flows one way: the executor estimates the fidelity p_{i,t} [B, N] (None when it
has none) from the state before any goal changes; the allocator reassigns the due robots' goals
with that tensor; the executor acts on the new goals; the world steps; the executor observes the
step's outcome. `decide` and `advance` are the two halves, for a caller that looks at the world
between the decision and the step (the probe's counterfactuals).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from vorl_trl.env.goals import GoalProvider
from vorl_trl.env.world import StepInfo, World
from vorl_trl.execution.base import ExecOutput, Executor


@dataclass
class StepResult:
    """What one step did."""

    out: ExecOutput  # the executor's decision: actions [B, N], branch [B, N], fidelity, ...
    info: StepInfo  # the world's outcome of the step
    active: torch.Tensor  # [B] bool: the worlds that were still running before the step


def decide(world: World, allocator: GoalProvider, executor: Executor) -> ExecOutput:
    """p = executor.fidelity(world) -> allocator.update(world, p) -> executor.act(world)."""
    fidelity = executor.fidelity(world)  # [B, N] or None, before the goals are reassigned
    allocator.update(world, fidelity)
    return executor.act(world)


def advance(world: World, executor: Executor, out: ExecOutput) -> StepInfo:
    """world.step(out.actions) -> executor.observe(world, out, info); the step's StepInfo."""
    info = world.step(out.actions)
    executor.observe(world, out, info)
    return info


def run_step(world: World, allocator: GoalProvider, executor: Executor) -> StepResult:
    """One whole step: `decide`, then `advance`."""
    active = ~world.done  # [B]
    out = decide(world, allocator, executor)
    return StepResult(out, advance(world, executor, out), active)
