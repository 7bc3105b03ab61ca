"""The planner branch (docs/spec.md section 4): shortest paths on the shared map, one move per step.

On a 4-connected unit-cost grid a BFS distance field from the goal gives the same optimal paths
as A*: every robot takes the neighbour move whose goal distance is one less than its own, ties
broken by action order (up, down, left, right). Traversable cells are the known-free cells of
M_t (seen dynamic obstacles are already marked occupied there; with `env.stale_marks=passable`
also the marks no robot sees now, `World.traversable`), the goal cell and the robot's own cell;
with `avoid_robots`, teammates within R_s (Chebyshev) of the robot are blocked too. The
distances are `bfs.goal_distances` (one search per robot from its goal, stopped at the robot);
the executor that follows them is `vorl_trl.execution.astar.AstarExecutor` (`executor=astar`).
"""

from __future__ import annotations

import torch

from vorl_trl.env.dynamics import ACTION_DELTAS, flat_index
from vorl_trl.env.world import World
from vorl_trl.planning.bfs import UNREACHABLE, goal_distances

__all__ = ["moves_from_distances", "plan_distances", "plan_step", "yield_to_lower"]


def plan_step(
    world: World,
    goals: torch.Tensor | None = None,
    avoid_robots: bool = False,
    backend: str = "auto",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One planner move per robot towards `goals` [B, N, 2] (default: world.goals).

    Returns (actions [B, N] long, ok [B, N] bool: a path exists, dist_to_goal [B, N] int32:
    BFS distance from the robot to its goal, UNREACHABLE when none). A robot without a goal or a
    path stays with ok False; a robot on its goal stays with ok True.
    """
    return moves_from_distances(plan_distances(world, goals, avoid_robots, backend))


def plan_distances(
    world: World,
    goals: torch.Tensor | None = None,
    avoid_robots: bool = False,
    backend: str = "auto",
    want: torch.Tensor | None = None,
    free: torch.Tensor | None = None,
) -> torch.Tensor:
    """The planner's BFS distances to `goals` from each robot's cell and its 4 neighbours over
    `World.traversable` ([B, N, 5] int32, see `goal_distances`); `want` [B, N] bool (None: all)
    limits the searches to those robots (the others read UNREACHABLE); `free` [B, H, W]: the
    world's `traversable()` when the caller has it already."""
    goals = world.goals if goals is None else goals
    valid = (goals[..., 0] >= 0) & ~world.done.unsqueeze(1)
    if want is not None:
        valid = valid & want
    radius = world.cfg.sense_radius if avoid_robots else None
    free = world.traversable() if free is None else free
    return goal_distances(free, world.robot_pos, goals, valid, radius, backend)


def yield_to_lower(robot_pos: torch.Tensor, actions: torch.Tensor, W: int) -> torch.Tensor:
    """Prioritized moves: a robot whose target cell [B, N] a lower-index moving teammate also
    targets stays. The world's conflict rule stops every robot aiming at a shared cell, which
    deadlocks deterministic planners (they aim at the same cell again next step); with this
    rule the lowest index goes first. actions [B, N] long -> [B, N] long."""
    N = actions.shape[1]
    # Flat index on a grid padded by one cell, so that off-grid targets stay distinct.
    target = flat_index(robot_pos + ACTION_DELTAS.to(actions.device)[actions] + 1, W + 2)  # [B, N]
    moving = actions != 0
    same = (target.unsqueeze(2) == target.unsqueeze(1)) & moving.unsqueeze(1)  # [B, i, j]
    idx = torch.arange(N, device=actions.device)
    lower = idx.view(1, N) < idx.view(N, 1)  # j < i
    return torch.where(moving & (same & lower).any(2), 0, actions)


def moves_from_distances(d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """[B, N, 5] distances (own cell, then actions 1..4) -> (actions, ok, dist_to_goal).

    The move is the first action in order up, down, left, right whose cell is strictly closer to
    the goal than the robot's; stay when the robot is on its goal or has no path.
    """
    own = d[..., 0]
    ok = own < UNREACHABLE
    nbr = d[..., 1:]
    best = nbr.argmin(-1)  # first minimum: the deterministic tie-break by action order
    closer = nbr.gather(-1, best.unsqueeze(-1)).squeeze(-1) < own
    actions = torch.where(ok & closer, best + 1, 0)
    return actions, ok, own
