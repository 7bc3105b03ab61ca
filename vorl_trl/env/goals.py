"""Goal providers: the interface through which allocators give each robot its frontier goal."""

from __future__ import annotations

import torch

from vorl_trl.env.dynamics import gather_cells, window_cells
from vorl_trl.env.kernels import nearest_frontier_kernel
from vorl_trl.env.world import World

NO_GOAL = -1


class GoalProvider:
    """Owns the reassignment schedule of SPEC section 3; subclasses choose the goals.

    A robot is reassigned every `reassign_every` steps, and at once when it has no goal, stands on
    its goal, or its goal stopped being a frontier. `fidelity` [B, N] (the executor's p_{i,t}, 1
    when none is given) flows to `assign`.
    """

    def __init__(self, reassign_every: int = 10):
        self.reassign_every = int(reassign_every)

    def due(self, world: World) -> torch.Tensor:
        """[B, N] bool: robots to reassign now."""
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
        if bool(need.any()):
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

    Frontiers usually lie just past the sensed window, so a window of radius R_s + 1 is searched
    first (any frontier within Manhattan r lies in it); robots without one there fall back to a
    search over the whole map. With the numba world backend a kernel scans rings of growing
    distance instead (same result).
    """

    def assign(self, world: World, need: torch.Tensor, fidelity: torch.Tensor) -> torch.Tensor:
        if world.backend == "numba":
            goals = world.goals.clone()
            nearest_frontier_kernel(
                world.frontier.numpy(), world.robot_pos.numpy(), need.numpy(), goals.numpy()
            )
            return goals
        B, N, H, W = world.B, world.N, world.H, world.W
        r = world.cfg.sense_radius + 1
        idx, inside = window_cells(world.robot_pos, r, H, W)  # [B, N*K]
        is_f = (world.frontier.view(B, -1).gather(1, idx) & inside).view(B, N, -1)
        off = torch.arange(-r, r + 1, device=world.device).abs()
        manhattan = (off.view(-1, 1) + off.view(1, -1)).view(-1)  # [K], row-major like idx
        big = H + W + 1
        d = torch.where(is_f, manhattan, big)
        best = d.argmin(2, keepdim=True)
        found = d.gather(2, best).squeeze(2) <= r
        cell = idx.view(B, N, -1).gather(2, best).squeeze(2)  # [B, N]
        goals = torch.where(found.unsqueeze(2), torch.stack((cell // W, cell % W), -1), NO_GOAL)
        far = need & ~found
        if bool(far.any()):
            bi, ni = far.nonzero(as_tuple=True)
            rows = torch.arange(H, device=world.device).repeat_interleave(W)  # [HW]
            cols = torch.arange(W, device=world.device).repeat(H)
            pos = world.robot_pos[bi, ni]  # [M, 2]
            dist = (pos[:, 0:1] - rows).abs() + (pos[:, 1:2] - cols).abs()  # [M, HW]
            dist = torch.where(world.frontier.view(B, -1)[bi], dist, big)
            far_best = dist.argmin(1)
            has = dist.gather(1, far_best.unsqueeze(1)).squeeze(1) < big
            far_goal = torch.stack((far_best // W, far_best % W), -1)
            goals[bi, ni] = torch.where(has.unsqueeze(1), far_goal, NO_GOAL)
        return goals
