"""`executor=astar`: every robot follows its shortest path on the shared map (the planner
branch alone, `vorl_trl.planning.planner`)."""

from __future__ import annotations

import torch

from vorl_trl.env.world import World
from vorl_trl.execution.base import PLANNER, ExecOutput, Executor
from vorl_trl.execution.config import AstarExecutorConfig  # noqa: F401 - re-exported
from vorl_trl.planning.planner import plan_step, yield_to_lower


class AstarExecutor(Executor):
    """`executor=astar`: every robot follows its shortest path on the shared map (branch PLANNER)."""

    def __init__(self, avoid_robots: bool = False, priority: bool = True, backend: str = "auto"):
        self.cfg = AstarExecutorConfig(avoid_robots=bool(avoid_robots), priority=bool(priority))
        self.backend = backend
        self.last_ok: torch.Tensor | None = None  # [B, N] bool, planner feasibility of the last act

    def act(self, world: World) -> ExecOutput:
        actions, ok, _ = plan_step(world, world.goals, self.cfg.avoid_robots, self.backend)
        if self.cfg.priority:
            actions = yield_to_lower(world.robot_pos, actions, world.W)
        self.last_ok = ok
        branch = torch.full_like(actions, PLANNER, dtype=torch.int8)
        return ExecOutput(actions, branch)
