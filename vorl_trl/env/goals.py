"""Goal providers: the interface through which allocators give each robot its frontier goal."""

from __future__ import annotations

import torch

from vorl_trl.env.config import ALLOCATORS, NearestAllocatorConfig  # noqa: F401 - re-exported
from vorl_trl.env.dynamics import gather_cells
from vorl_trl.env.kernels import due_kernel, nearest_frontier_kernel
from vorl_trl.env.world import World

NO_GOAL = -1
_NOT_GIVEN = torch.zeros(1, 0, dtype=torch.bool)  # due_kernel: staleness from the frontier


class GoalProvider:
    """Owns the reassignment schedule of docs/spec.md section 3; subclasses choose the goals.

    A robot is reassigned every `reassign_every` steps, and at once when it has no goal, stands on
    its goal, or its goal stopped being a frontier. `fidelity` [B, N] (the executor's p_{i,t}, 1
    when none is given) flows to `assign`.
    """

    def __init__(self, reassign_every: int = 10):
        self.reassign_every = int(reassign_every)

    def due(self, world: World) -> torch.Tensor:
        """[B, N] bool: robots to reassign now (one kernel with the numba world backend)."""
        if getattr(world, "backend", None) == "numba":
            own_stale = type(self).stale is GoalProvider.stale  # the kernel tests the frontier
            stale = _NOT_GIVEN if own_stale else self.stale(world)
            out = torch.empty(world.B, world.N, dtype=torch.bool)
            arrays = (world.goals, world.robot_pos, world.frontier, world.t, world.done)
            due_kernel(*(x.contiguous().numpy() for x in arrays), self.reassign_every,
                       stale.contiguous().numpy(), out.numpy())  # fmt: skip
            return out
        goals = world.goals
        none = goals[..., 0] < 0
        reached = (world.robot_pos == goals).all(2)
        stale = self.stale(world)
        periodic = (world.t % self.reassign_every == 0).unsqueeze(1)
        return (none | reached | stale | periodic) & ~world.done.unsqueeze(1)

    def stale(self, world: World) -> torch.Tensor:
        """[B, N] bool: the robot's goal is no longer a frontier."""
        return ~gather_cells(world.frontier, world.goals, fill=False)

    def update(
        self, world: World, fidelity: torch.Tensor | None = None, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Reassign the due robots (of the worlds where mask [B] is True, or the robots where
        mask [B, N] is) in place on `world.goals`; returns the goals [B, N, 2]."""
        need = self.due(world)
        if mask is not None:
            need = need & (mask if mask.dim() == 2 else mask.unsqueeze(1))
        # off the CPU always assign (masked below) rather than ask the host whether to
        if world.device.type != "cpu" or bool(need.any()):
            if fidelity is None:
                fidelity = torch.ones(world.B, world.N, device=world.device)
            new = self.assign(world, need, fidelity)
            world.goals = torch.where(need.unsqueeze(2), new, world.goals)
        return world.goals

    def assign(self, world: World, need: torch.Tensor, fidelity: torch.Tensor) -> torch.Tensor:
        """Goals [B, N, 2] for the robots where need [B, N] is True ((-1, -1) when none)."""
        raise NotImplementedError


class NearestFrontierGoals(GoalProvider):
    """Each robot takes the frontier nearest to it by Manhattan distance (ties: lowest cell index).

    The tensor path is separable and has no host sync: per map row, the distance to the
    nearest frontier column (two cumulative scans), then per robot the best row. With the numba
    world backend a kernel scans rings of growing distance instead (same result).
    """

    def assign(self, world: World, need: torch.Tensor, fidelity: torch.Tensor) -> torch.Tensor:
        if world.backend == "numba":
            goals = world.goals.clone()
            nearest_frontier_kernel(
                world.frontier.numpy(), world.robot_pos.numpy(), need.numpy(), goals.numpy()
            )
            return goals
        return nearest_frontier(world.frontier, world.robot_pos, world.goals, need)


def nearest_frontier(
    frontier: torch.Tensor, robot_pos: torch.Tensor, goals: torch.Tensor, need: torch.Tensor
) -> torch.Tensor:
    """Manhattan-nearest frontier cell of each robot (ties: lowest flat index), for the robots
    where need [B, N]; the others keep goals [B, N, 2]; (-1, -1) where a world has none.
    frontier [B, H, W] bool, robot_pos [B, N, 2] long."""
    B, H, W = frontier.shape
    N = robot_pos.shape[1]
    dev = frontier.device
    big = H + W + 1
    cols = torch.arange(W, device=dev).expand(B, H, W)
    # nearest frontier column at or left / right of each column, per row (none: +-big away)
    left = torch.where(frontier, cols, -big).cummax(2).values  # [B, H, W]
    right = torch.where(frontier, cols, 2 * big).flip(2).cummin(2).values.flip(2)
    take_left = cols - left <= right - cols  # ties: the lower column
    row_dist = torch.where(take_left, cols - left, right - cols).clamp_max(big)  # [B, H, W]
    row_col = torch.where(take_left, left, right)
    c0 = robot_pos[..., 1].unsqueeze(1).expand(B, H, N)  # [B, H, N]
    d_rows = row_dist.gather(2, c0).transpose(1, 2)  # [B, N, H]
    rows = torch.arange(H, device=dev)
    total = (robot_pos[..., :1] - rows).abs() + d_rows  # [B, N, H]
    best = total.argmin(2, keepdim=True)  # the first minimum: the lowest row
    col = row_col.gather(2, c0).transpose(1, 2).gather(2, best).squeeze(2)  # [B, N]
    found = total.gather(2, best).squeeze(2) < big
    new = torch.where(found.unsqueeze(2), torch.stack((best.squeeze(2), col), -1), NO_GOAL)
    return torch.where(need.unsqueeze(2), new, goals)
