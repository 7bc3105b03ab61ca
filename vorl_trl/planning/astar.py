"""The planner branch (SPEC section 4): shortest paths on the shared map, one move per step.

On a 4-connected unit-cost grid a BFS distance field from the goal gives the same optimal paths
as A*: every robot takes the neighbour move whose goal distance is one less than its own, ties
broken by action order (up, down, left, right). Traversable cells are the known-free cells of
M_t (seen dynamic obstacles are already marked occupied there; with `env.stale_marks=passable`
also the marks no robot sees now, `World.traversable`), the goal cell and the robot's own cell; with `avoid_robots`, teammates within R_s (Chebyshev) of the robot are blocked too.

Two backends give identical results:

* ``"numba"`` (CPU): one BFS per robot from its goal that stops as soon as it reaches the robot
  (goals are usually a few cells away, so this visits a small ball instead of the whole map) and
  returns only the distances at the robot's cell and its 4 neighbours.
* ``"torch"`` (any device): full fields from `distance_fields`, gathered at the same 5 cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vorl_trl.env.dynamics import ACTION_DELTAS, flat_index
from vorl_trl.env.world import World
from vorl_trl.planning.distance import _HAS_NUMBA, UNREACHABLE, distance_fields
from vorl_trl.planning.executor import EXECUTORS, PLANNER, ExecOutput, Executor
from vorl_trl.timing import timed

if _HAS_NUMBA:
    import numba

__all__ = [
    "AstarExecutor",
    "AstarExecutorConfig",
    "goal_distances",
    "moves_from_distances",
    "plan_distances",
    "plan_step",
    "yield_to_lower",
]


@EXECUTORS.register
@dataclass
class AstarExecutorConfig:
    """`executor=astar`: the planner alone."""

    name: str = "astar"
    avoid_robots: bool = (
        False  # block teammates within R_s of the robot (SPEC planner.avoid_robots)
    )
    priority: bool = True  # a robot aiming at the cell a lower-index teammate aims at waits

    @staticmethod
    def associated_class() -> type:
        return AstarExecutor


@timed("bfs")  # the benchmarks' BFS share (vorl_trl.timing)
def goal_distances(
    free: torch.Tensor,
    robot_pos: torch.Tensor,
    goals: torch.Tensor,
    valid: torch.Tensor,
    block_radius: int | None = None,
    backend: str = "auto",
) -> torch.Tensor:
    """BFS distance to each robot's goal from the robot's cell and its 4 neighbours.

    free [B, H, W] bool traversable cells, or [B, N, H, W]: robot i's own map (comm=limited);
    robot_pos, goals [B, N, 2] long; valid [B, N] bool
    (False: no plan wanted). With `block_radius` r, teammates within Chebyshev r of robot i are
    not traversable for robot i (the goal cell stays traversable). Returns [B, N, 5] int32:
    distance at the robot's cell, then at the cells of actions 1..4 (up, down, left, right);
    UNREACHABLE where there is no path, off the grid, or for invalid robots. Entries of
    neighbours whose distance is not smaller than the robot's may be UNREACHABLE with the numba
    backend (its search stops at the robot); entries smaller than the robot's are exact.
    """
    B, H, W = free.shape[0], free.shape[-2], free.shape[-1]
    N = robot_pos.shape[1]
    dev = free.device
    if free.dim() == 4:  # per-robot maps: B * N worlds of one robot, teammates blocked by hand
        blocked = _teammates_near(robot_pos, block_radius) if block_radius is not None else None
        one = goal_distances(free.reshape(B * N, H, W), robot_pos.reshape(B * N, 1, 2),
                             goals.reshape(B * N, 1, 2), valid.reshape(B * N, 1), None, backend)  # fmt: skip
        if blocked is None:
            return one.view(B, N, 5)
        free = free.reshape(B * N, H, W).clone()
        cells = blocked.view(B * N, N, 2)
        rows = torch.arange(B * N, device=dev).unsqueeze(1).expand(B * N, N)
        own_goal = (cells == goals.reshape(B * N, 1, 2)).all(-1)
        keep = (cells[..., 0] >= 0) & ~own_goal  # the goal cell stays traversable
        free[rows[keep], cells[..., 0][keep], cells[..., 1][keep]] = False
        return goal_distances(free, robot_pos.reshape(B * N, 1, 2), goals.reshape(B * N, 1, 2),
                              valid.reshape(B * N, 1), None, backend).view(B, N, 5)  # fmt: skip
    inb = (goals[..., 0] >= 0) & (goals[..., 0] < H) & (goals[..., 1] >= 0) & (goals[..., 1] < W)
    valid = valid & inb
    if backend == "auto":
        backend = "numba" if (dev.type == "cpu" and _HAS_NUMBA) else "torch"
    if backend not in ("numba", "torch"):
        raise ValueError(f"unknown backend {backend!r}; expected 'torch', 'numba' or 'auto'")
    if B * N == 0:
        return torch.full((B, N, 5), UNREACHABLE, dtype=torch.int32, device=dev)
    # The robot's own cell is always traversable (it stands there).
    own = torch.zeros(B, H * W, dtype=torch.bool, device=dev)
    own.scatter_(1, robot_pos[..., 0] * W + robot_pos[..., 1], True)
    free = free | own.view(B, H, W)
    blocked = _teammates_near(robot_pos, block_radius) if block_radius is not None else None
    if backend == "numba":
        return _goal_distances_numba(free, robot_pos, goals, valid, blocked)
    return _goal_distances_torch(free, robot_pos, goals, valid, blocked)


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
) -> torch.Tensor:
    """The planner's BFS distances to `goals` from each robot's cell and its 4 neighbours over
    `World.traversable` ([B, N, 5] int32, see `goal_distances`)."""
    goals = world.goals if goals is None else goals
    valid = (goals[..., 0] >= 0) & ~world.done.unsqueeze(1)
    radius = world.cfg.sense_radius if avoid_robots else None
    return goal_distances(world.traversable(), world.robot_pos, goals, valid, radius, backend)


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


# --------------------------------------------------------------------------- helpers


def _teammates_near(robot_pos: torch.Tensor, radius: int) -> torch.Tensor:
    """[B, N, N, 2]: entry (b, i, j) is teammate j's cell when j != i is within Chebyshev
    `radius` of robot i (closed for robot i's plan), else (-1, -1)."""
    B, N = robot_pos.shape[:2]
    diff = (robot_pos.unsqueeze(2) - robot_pos.unsqueeze(1)).abs().amax(-1)  # [B, i, j]
    eye = torch.eye(N, dtype=torch.bool, device=robot_pos.device)
    near = (diff <= radius) & ~eye
    pos = robot_pos.unsqueeze(1).expand(B, N, N, 2)
    return torch.where(near.unsqueeze(-1), pos, -1)


def _five_cells(robot_pos: torch.Tensor) -> torch.Tensor:
    """[B, N, 2] -> [B, N, 5, 2]: the robot's cell and the cells of actions 1..4."""
    return robot_pos.unsqueeze(2) + ACTION_DELTAS.to(robot_pos.device)


def _goal_distances_torch(free, robot_pos, goals, valid, blocked) -> torch.Tensor:
    B, H, W = free.shape
    N = robot_pos.shape[1]
    if blocked is None:
        fields = distance_fields(free, goals, valid, backend="torch")  # [B, N, H, W]
    else:
        bl = blocked.view(B * N, N, 2)
        idx = torch.where(bl[..., 0] >= 0, bl[..., 0] * W + bl[..., 1], H * W)
        closed = torch.zeros(B * N, H * W + 1, dtype=torch.bool, device=free.device)
        closed.scatter_(1, idx, True)
        grid = free.view(B, 1, H * W) & ~closed[:, : H * W].view(B, N, H * W)  # [B, N, HW]
        fields = distance_fields(
            grid.view(B * N, H, W), goals.view(B * N, 1, 2), valid.view(B * N, 1), backend="torch"
        ).view(B, N, H, W)
    cells = _five_cells(robot_pos)  # [B, N, 5, 2]
    inb = (cells[..., 0] >= 0) & (cells[..., 0] < H) & (cells[..., 1] >= 0) & (cells[..., 1] < W)
    idx = (cells[..., 0].clamp(0, H - 1) * W + cells[..., 1].clamp(0, W - 1)).view(B, N, 5)
    d = fields.view(B, N, H * W).gather(2, idx)
    return torch.where(inb, d, UNREACHABLE)


def _goal_distances_numba(free, robot_pos, goals, valid, blocked) -> torch.Tensor:
    B, H, W = free.shape
    N = robot_pos.shape[1]
    Wp = W + 2
    open_pad = np.zeros((B, H + 2, Wp), dtype=np.uint8)
    open_pad[:, 1:-1, 1:-1] = free.detach().cpu().numpy()
    pos = robot_pos.detach().cpu().numpy().reshape(B * N, 2)
    g = goals.detach().cpu().numpy().reshape(B * N, 2)
    ok = valid.detach().cpu().numpy().reshape(B * N)
    robot_flat = ((pos[:, 0] + 1) * Wp + pos[:, 1] + 1).astype(np.int64)
    goal_flat = np.where(ok, (g[:, 0] + 1) * Wp + g[:, 1] + 1, -1).astype(np.int64)
    if blocked is None:
        block = np.full((B * N, 1), -1, dtype=np.int64)
    else:
        bl = blocked.detach().cpu().numpy().reshape(B * N, N, 2)
        block = np.where(bl[..., 0] >= 0, (bl[..., 0] + 1) * Wp + bl[..., 1] + 1, -1).astype(
            np.int64
        )
    n_chunks = min(B * N, 4 * numba.get_num_threads())
    PW = (H + 2) * Wp
    out = _goal_bfs_kernel(
        open_pad.reshape(B, PW),
        goal_flat,
        robot_flat,
        block,
        N,
        Wp,
        np.zeros((n_chunks, PW), dtype=np.int32),  # stamp: field id + 1 where visited
        np.empty((n_chunks, PW), dtype=np.int32),  # dist, valid where stamped
        np.empty((n_chunks, PW), dtype=np.int32),  # queue
    )
    return torch.from_numpy(out).view(B, N, 5).to(free.device)


if _HAS_NUMBA:

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _goal_bfs_kernel(
        open_pad, goal, robot, block, N, Wp, stamps, dists, queues
    ):  # pragma: no cover
        """Per robot n: BFS from goal[n] over open_pad[n // N] (padded by a closed border) with
        the cells block[n] closed, stopped when robot[n] is reached. Returns [B*N, 5] int32."""
        M = goal.shape[0]
        C = stamps.shape[0]
        out = np.full((M, 5), UNREACHABLE, dtype=np.int32)
        offs = (0, -Wp, Wp, -1, 1)
        for ch in numba.prange(C):
            stamp = stamps[ch]
            dist = dists[ch]
            queue = queues[ch]
            for n in range(ch * M // C, (ch + 1) * M // C):
                s = goal[n]
                if s < 0:
                    continue
                r = robot[n]
                grid = open_pad[n // N]
                mark = n + 1
                for k in range(block.shape[1]):
                    j = block[n, k]
                    if j >= 0 and j != s:
                        stamp[j] = mark
                        dist[j] = UNREACHABLE
                stamp[s] = mark
                dist[s] = 0
                queue[0] = s
                head = 0
                tail = 1
                found = s == r
                while head < tail and not found:
                    i = queue[head]
                    head += 1
                    d = dist[i] + 1
                    for o in (-Wp, Wp, -1, 1):
                        j = i + o
                        if stamp[j] != mark and grid[j]:
                            stamp[j] = mark
                            dist[j] = d
                            queue[tail] = j
                            tail += 1
                            if j == r:
                                found = True
                # Every cell closer to the goal than the robot has been reached by now.
                for a in range(5):
                    j = r + offs[a]
                    if stamp[j] == mark:
                        out[n, a] = dist[j]
        return out
