"""Batched BFS on 4-connected unit-cost grids: the one BFS of the package.

Every search here is one breadth-first expansion (`_search`) with its stop rule as a parameter:

==========================  =================================================================
`distance_fields`           full fields [B, K, H, W] (optionally capped at `max_iters` steps)
`distance_at`               gather of fields at cells
`goal_distances`            from each robot's goal, stopped on reaching the robot; the distance
                            at the robot's cell and its 4 neighbours [B, N, 5] (the planner)
`frontier_distances`        from each robot, stopped once every query cell (or, `nearest_only`,
                            the nearest level of them) is found [B, K, F] (the allocators)
`voronoi_distances`         one multi-source search per world with the lowest source index as
                            label, stopped after the level of the last query [B, F] x 2
`window_distances`          bounded by `radius` inside each source's (2 radius + 1)^2 window
`bfs_reference`             a plain deque BFS of one map, for tests and as documentation
==========================  =================================================================

Two backends give identical results (`backend`: "numba", "torch" or "auto" = numba for CPU
tensors, torch otherwise, `resolve_backend`):

* ``"numba"`` (CPU): queue BFS per search in one `njit` kernel (`_bfs_kernel`, its parallel build from `PARALLEL_SEARCHES` searches) on maps
  padded by a closed border (`_pad`), writing only the cells each caller reads.
* ``"torch"`` (any device): a masked 4-neighbour wavefront on tensors (all fields at once,
  dilation by shifted slices, convergence checked only every few steps, so that there is no host
  sync per step), gathered at the same cells.

A source cell is always traversable: it has distance 0 even when it is not free, and expands
into its free neighbours (a robot stands on its own cell; a goal may be any cell). Invalid or
out-of-bounds sources give UNREACHABLE everywhere. The window BFS of the local observation (a
relaxation from sources with initial offsets) is `vorl_trl.env.observation.relax_window` (the
env layer sits below this one); `window_distances` runs on it.
"""

from __future__ import annotations

from collections import deque

import numba
import numpy as np
import torch

from vorl_trl.env.kernels import _dispatch
from vorl_trl.env.observation import relax_window
from vorl_trl.timing import timed

__all__ = [
    "UNREACHABLE",
    "bfs_reference",
    "distance_at",
    "distance_fields",
    "frontier_distances",
    "goal_distances",
    "local_distances",
    "read_window",
    "resolve_backend",
    "voronoi_distances",
    "window_distances",
]

UNREACHABLE: int = 2**30
"""int32 sentinel for unreachable cells and for the fields of invalid sources."""

_CHECK_EVERY = 16  # torch backend: wavefront steps between two convergence checks
BACKENDS = ("torch", "numba", "auto")


def resolve_backend(backend: str, device: torch.device) -> str:
    """The backend "numba" or "torch" that `backend` means on `device` ("auto": numba on CPU)."""
    if backend == "auto":
        return "numba" if device.type == "cpu" else "torch"
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; expected 'torch', 'numba' or 'auto'")
    return backend


# --------------------------------------------------------------------------- full fields


@timed("bfs")  # the benchmarks' BFS share (vorl_trl.timing)
def distance_fields(
    free: torch.Tensor,
    sources: torch.Tensor,
    valid: torch.Tensor | None = None,
    backend: str = "auto",
    max_iters: int | None = None,
) -> torch.Tensor:
    """BFS shortest-path distances (4-connected, unit cost) over ``free`` cells.

    Args:
        free: ``[B, H, W]`` bool, True where a cell may be traversed.
        sources: ``[B, K, 2]`` long ``(row, col)`` source cells, one BFS per source.
        valid: ``[B, K]`` bool or None (all valid). Invalid or out-of-bounds sources
            give an all-``UNREACHABLE`` field.
        backend: ``"torch"``, ``"numba"`` or ``"auto"`` (numba for CPU tensors, torch
            otherwise).
        max_iters: optional cap on the search radius; cells farther than ``max_iters``
            steps are reported ``UNREACHABLE``. None means unbounded.

    Returns:
        ``[B, K, H, W]`` int32 distances on ``free.device``; ``UNREACHABLE`` where not
        reachable. The source cell is always traversable (distance 0 at itself).
    """
    if free.dim() != 3:
        raise ValueError(f"free must be [B, H, W], got shape {tuple(free.shape)}")
    B, H, W = free.shape
    if sources.dim() != 3 or sources.shape[0] != B or sources.shape[2] != 2:
        raise ValueError(f"sources must be [B={B}, K, 2], got shape {tuple(sources.shape)}")
    K = sources.shape[1]
    if valid is not None and tuple(valid.shape) != (B, K):
        raise ValueError(f"valid must be [B={B}, K={K}], got shape {tuple(valid.shape)}")
    if max_iters is not None and max_iters < 0:
        raise ValueError(f"max_iters must be >= 0, got {max_iters}")
    backend = resolve_backend(backend, free.device)

    device = free.device
    free = free.to(torch.bool)
    sources = sources.to(device=device, dtype=torch.long)
    if valid is None:
        valid = torch.ones(B, K, dtype=torch.bool, device=device)
    else:
        valid = valid.to(device=device, dtype=torch.bool)

    if B * K == 0 or H * W == 0:
        return torch.full((B, K, H, W), UNREACHABLE, dtype=torch.int32, device=device)
    if backend == "torch":
        return _wavefront(free, sources, valid, max_iters)
    grids, Wp = _pad(free)
    src = _pad_cells(sources, valid, H, W, Wp).reshape(B * K, 1)
    interior = np.arange(H * W)
    read = ((interior // W + 1) * Wp + interior % W + 1).reshape(1, H * W)
    max_d = UNREACHABLE if max_iters is None else min(int(max_iters), UNREACHABLE)
    out = _run(grids, np.arange(B * K) // K, src, read=read, read_of=np.zeros(B * K, np.int64),
               Wp=Wp, max_d=max_d)  # fmt: skip
    return torch.from_numpy(out).view(B, K, H, W).to(device)


def distance_at(fields: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """Gather distances at given cells.

    Args:
        fields: ``[B, K, H, W]`` distance fields (e.g. from :func:`distance_fields`).
        cells: ``[B, M, 2]`` long ``(row, col)`` query cells.

    Returns:
        ``[B, K, M]`` with ``out[b, k, m] = fields[b, k, cells[b, m, 0], cells[b, m, 1]]``
        (dtype of ``fields``); ``UNREACHABLE`` for out-of-bounds cells.
    """
    B, K, H, W = fields.shape
    M = cells.shape[1]
    cells = cells.to(device=fields.device, dtype=torch.long)
    r, c = cells[..., 0], cells[..., 1]
    inb = (r >= 0) & (r < H) & (c >= 0) & (c < W)  # [B, M]
    idx = r.clamp(0, H - 1) * W + c.clamp(0, W - 1)  # [B, M]
    out = fields.reshape(B, K, H * W).gather(2, idx[:, None, :].expand(B, K, M))
    return out.masked_fill(~inb[:, None, :], UNREACHABLE)


def bfs_reference(free_np: np.ndarray, src: tuple[int, int]) -> np.ndarray:
    """Plain ``deque`` BFS on one ``[H, W]`` bool map from ``src = (row, col)``.

    Returns ``[H, W]`` int32 distances, ``UNREACHABLE`` where not reachable. The source
    cell is traversable even if not free. Slow; meant for tests and as documentation.
    """
    free_np = np.asarray(free_np, dtype=bool)
    H, W = free_np.shape
    dist = np.full((H, W), UNREACHABLE, dtype=np.int32)
    r0, c0 = int(src[0]), int(src[1])
    if not (0 <= r0 < H and 0 <= c0 < W):
        return dist
    dist[r0, c0] = 0
    queue = deque([(r0, c0)])
    while queue:
        r, c = queue.popleft()
        d = dist[r, c] + 1
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= rr < H and 0 <= cc < W and free_np[rr, cc] and dist[rr, cc] == UNREACHABLE:
                dist[rr, cc] = d
                queue.append((rr, cc))
    return dist


# --------------------------------------------------------------------------- the planner's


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
    robot_pos, goals [B, N, 2] long; valid [B, N] bool (False: no plan wanted). The robot's own cell is traversable. With `block_radius` r,
    teammates within Chebyshev r of robot i are not traversable for robot i (the goal cell stays
    traversable). Returns [B, N, 5] int32: distance at the robot's cell, then at the cells of
    actions 1..4 (up, down, left, right); UNREACHABLE where there is no path, off the grid, or
    for invalid robots. Entries of neighbours whose distance is not smaller than the robot's
    may be UNREACHABLE with the numba backend (its search stops at the robot); entries smaller
    than the robot's are exact.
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
    backend = resolve_backend(backend, dev)
    if B * N == 0:
        return torch.full((B, N, 5), UNREACHABLE, dtype=torch.int32, device=dev)
    own = torch.zeros(B, H * W, dtype=torch.bool, device=dev)
    own.scatter_(1, robot_pos[..., 0] * W + robot_pos[..., 1], True)
    free = free | own.view(B, H, W)
    blocked = _teammates_near(robot_pos, block_radius) if block_radius is not None else None
    if backend == "torch":
        return _goal_distances_torch(free, robot_pos, goals, valid, blocked)
    grids, Wp = _pad(free)
    ok = torch.ones(B, N, dtype=torch.bool, device=dev)
    robot = _pad_cells(robot_pos, ok, H, W, Wp).reshape(B * N, 1)
    closed = None
    if blocked is not None:
        closed = _pad_cells(blocked.view(B, N * N, 2), blocked.view(B, N * N, 2)[..., 0] >= 0,
                            H, W, Wp).reshape(B * N, N)  # fmt: skip
    five = robot + np.array([0, -Wp, Wp, -1, 1], dtype=np.int64)  # [B*N, 5]
    out = _run(grids, np.arange(B * N) // N, _pad_cells(goals, valid, H, W, Wp).reshape(B * N, 1),
               closed=closed, targets=robot, read=five, Wp=Wp)  # fmt: skip
    return torch.from_numpy(out).view(B, N, 5).to(dev)


def _teammates_near(robot_pos: torch.Tensor, radius: int) -> torch.Tensor:
    """[B, N, N, 2]: entry (b, i, j) is teammate j's cell when j != i is within Chebyshev
    `radius` of robot i (closed for robot i's plan), else (-1, -1)."""
    B, N = robot_pos.shape[:2]
    diff = (robot_pos.unsqueeze(2) - robot_pos.unsqueeze(1)).abs().amax(-1)  # [B, i, j]
    eye = torch.eye(N, dtype=torch.bool, device=robot_pos.device)
    near = (diff <= radius) & ~eye
    pos = robot_pos.unsqueeze(1).expand(B, N, N, 2)
    return torch.where(near.unsqueeze(-1), pos, -1)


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
    deltas = torch.tensor([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], device=robot_pos.device)
    cells = robot_pos.unsqueeze(2) + deltas  # [B, N, 5, 2]
    inb = (cells[..., 0] >= 0) & (cells[..., 0] < H) & (cells[..., 1] >= 0) & (cells[..., 1] < W)
    idx = (cells[..., 0].clamp(0, H - 1) * W + cells[..., 1].clamp(0, W - 1)).view(B, N, 5)
    d = fields.view(B, N, H * W).gather(2, idx)
    return torch.where(inb, d, UNREACHABLE)


# --------------------------------------------------------------------------- the allocators'


@timed("bfs")  # the benchmarks' BFS share (vorl_trl.timing)
def frontier_distances(
    free: torch.Tensor,
    sources: torch.Tensor,
    valid: torch.Tensor,
    flat: torch.Tensor,
    fvalid: torch.Tensor | None = None,
    nearest_only: bool = False,
    backend: str = "auto",
) -> torch.Tensor:
    """d(x_k, f) at the listed frontier cells.

    free [B, H, W] bool; sources [B, K, 2] long (each source cell is traversable even when not
    free); valid [B, K] bool (invalid sources cost nothing and give UNREACHABLE); flat [B, F] long
    query cells, fvalid [B, F] bool (None: all). Returns [B, K, F] int32, UNREACHABLE where there
    is no path or the query is not valid. With `nearest_only`, only the queries at the smallest
    distance from each source are guaranteed (farther ones may read UNREACHABLE). The numba
    search of a source stops once every query cell of its world is found (or the nearest level).
    """
    B, H, W = free.shape
    K, F = sources.shape[1], flat.shape[1]
    dev = free.device
    if fvalid is None:
        fvalid = torch.ones(B, F, dtype=torch.bool, device=dev)
    if not bool(valid.any()) or F == 0:
        return torch.full((B, K, F), UNREACHABLE, dtype=torch.int32, device=dev)
    if resolve_backend(backend, dev) == "torch":
        fields = distance_fields(free, sources, valid, backend="torch")  # [B, K, H, W]
        d = fields.view(B, K, H * W).gather(2, flat.unsqueeze(1).expand(B, K, F))
        return torch.where(fvalid.unsqueeze(1), d, UNREACHABLE)
    grids, Wp = _pad(free)
    query = _pad_flat(flat, fvalid, W, Wp)  # [B, F]
    world = np.arange(B * K) // K
    out = _run(grids, world, _pad_cells(sources, valid, H, W, Wp).reshape(B * K, 1),
               targets=query, target_of=world, read=query, read_of=world, Wp=Wp,
               first_level=nearest_only)  # fmt: skip
    return torch.from_numpy(out).view(B, K, F).to(dev)


@timed("bfs")  # the benchmarks' BFS share (vorl_trl.timing)
def voronoi_distances(
    free: torch.Tensor,
    sources: torch.Tensor,
    valid: torch.Tensor,
    flat: torch.Tensor,
    fvalid: torch.Tensor | None = None,
    backend: str = "auto",
) -> tuple[torch.Tensor, torch.Tensor]:
    """The Voronoi partition of the listed frontiers by BFS distance, from one multi-source
    search per world: (min_k d(x_k, f) [B, F] int32, owner [B, F] long = the lowest k at that
    distance, -1 where no valid source reaches f). Equal to `voronoi_partition` of the
    per-source `frontier_distances`, for one BFS per world instead of K.
    """
    B, H, W = free.shape
    K, F = sources.shape[1], flat.shape[1]
    dev = free.device
    if fvalid is None:
        fvalid = torch.ones(B, F, dtype=torch.bool, device=dev)
    if resolve_backend(backend, dev) == "numba" and F > 0:
        grids, Wp = _pad(free)
        query = _pad_flat(flat, fvalid, W, Wp)  # [B, F]
        world = np.arange(B)
        dist, owner = _run(grids, world, _pad_cells(sources, valid, H, W, Wp), targets=query,
                           target_of=world, read=query, read_of=world, Wp=Wp,
                           finish_level=True, labels=True)  # fmt: skip
        return torch.from_numpy(dist).to(dev), torch.from_numpy(owner).to(dev)
    d = frontier_distances(free, sources, valid, flat, fvalid, backend="torch")  # [B, K, F]
    key = d.long() * K + torch.arange(K, device=dev).view(1, K, 1)
    best = key.amin(1) if K else torch.full((B, F), UNREACHABLE * max(K, 1), device=dev)
    reached = best // max(K, 1) < UNREACHABLE
    dist = torch.where(reached, best // max(K, 1), UNREACHABLE).to(torch.int32)
    return dist, torch.where(reached, best % max(K, 1), -1)


# --------------------------------------------------------------------------- windows


@timed("bfs")  # the benchmarks' BFS share (vorl_trl.timing)
def window_distances(
    free: torch.Tensor,
    sources: torch.Tensor,
    valid: torch.Tensor,
    radius: int,
    backend: str = "auto",
) -> torch.Tensor:
    """BFS distances up to `radius` inside each source's Chebyshev-radius window.

    A path of length <= radius stays inside that window, so a search stopped at distance
    `radius` (numba) or a relaxation on [B, K, S, S] windows (torch; S = 2 radius + 1) gives the
    exact BFS distance whenever it is at most `radius`. free [B, H, W] bool; sources [B, K, 2];
    valid [B, K]. Returns [B, K, S, S] int32 (window cell (a, b) is grid cell source +
    (a - radius, b - radius)): the distance when <= radius, UNREACHABLE otherwise, off the grid
    and for invalid sources. The source is traversable.
    """
    B, H, W = free.shape
    K = sources.shape[1]
    dev = free.device
    S = 2 * radius + 1
    off = torch.arange(-radius, radius + 1, device=dev)
    rows = sources[..., 0:1, None] + off.view(1, 1, S, 1)  # [B, K, S, 1]
    cols = sources[..., 1:2, None] + off.view(1, 1, 1, S)  # [B, K, 1, S]
    inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)  # [B, K, S, S]
    if resolve_backend(backend, dev) == "numba":
        if B * K == 0:
            return torch.full((B, K, S, S), UNREACHABLE, dtype=torch.int32, device=dev)
        grids, Wp = _pad(free)
        cells = torch.stack(torch.broadcast_tensors(rows, cols), -1).view(B * K, S * S, 2)
        read = _pad_cells(cells, inside.view(B * K, S * S), H, W, Wp)  # [B*K, S*S]
        src = _pad_cells(sources, valid, H, W, Wp).reshape(B * K, 1)
        out = _run(grids, np.arange(B * K) // K, src, read=read, Wp=Wp, max_d=radius)
        return torch.from_numpy(out).view(B, K, S, S).to(dev)
    idx = (rows.clamp(0, H - 1) * W + cols.clamp(0, W - 1)).reshape(B, K * S * S)
    open_ = free.reshape(B, H * W).gather(1, idx).view(B, K, S, S) & inside
    source = torch.zeros(B, K, S, S, dtype=torch.bool, device=dev)
    source[:, :, radius, radius] = valid
    init = torch.where(source, 0, UNREACHABLE).view(B * K, S, S)
    d = relax_window(init, (open_ | source).view(B * K, S, S), UNREACHABLE, steps=radius)
    return d.view(B, K, S, S).to(torch.int32)


def read_window(
    window: torch.Tensor, centre: torch.Tensor, cells: torch.Tensor, fill
) -> torch.Tensor:
    """Values of windows [..., S, S] centred on centre [..., 2] at cells [..., M, 2] -> [..., M];
    `fill` where a cell lies outside the window."""
    S = window.shape[-1]
    radius = S // 2
    rel = cells - centre.unsqueeze(-2) + radius  # [..., M, 2]
    hit = ((rel >= 0) & (rel < S)).all(-1)
    flat = rel[..., 0].clamp(0, S - 1) * S + rel[..., 1].clamp(0, S - 1)
    vals = window.flatten(-2).gather(-1, flat)
    return torch.where(hit, vals, torch.as_tensor(fill, dtype=window.dtype, device=window.device))


def local_distances(
    free: torch.Tensor,
    sources: torch.Tensor,
    valid: torch.Tensor,
    cells: torch.Tensor,
    radius: int,
) -> torch.Tensor:
    """BFS distances up to `radius` from each source to the query cells cells [B, M, 2].

    Returns [B, K, M] int32: the distance when <= radius, UNREACHABLE otherwise (and for
    invalid sources). See `window_distances`.
    """
    B, K, M = sources.shape[0], sources.shape[1], cells.shape[1]
    win = window_distances(free, sources, valid, radius)  # [B, K, S, S]
    return read_window(win, sources, cells.unsqueeze(1).expand(B, K, M, 2), UNREACHABLE)


# --------------------------------------------------------------------------- torch backend


def _wavefront(
    free: torch.Tensor, sources: torch.Tensor, valid: torch.Tensor, max_iters: int | None
) -> torch.Tensor:
    """Wavefront BFS on ``[N = B*K, H, W]`` tensors; see :func:`distance_fields`."""
    B, H, W = free.shape
    K = sources.shape[1]
    N = B * K
    device = free.device

    r = sources[..., 0].reshape(N)
    c = sources[..., 1].reshape(N)
    ok = valid.reshape(N) & (r >= 0) & (r < H) & (c >= 0) & (c < W)  # [N]
    src = (r.clamp(0, H - 1) * W + c.clamp(0, W - 1))[:, None]  # [N, 1] flat index

    frontier = torch.zeros(N, H * W, dtype=torch.bool, device=device)
    frontier.scatter_(1, src, ok[:, None])
    # cand: cells not yet reached that may still be entered (free, and not a source).
    cand = free[:, None].expand(B, K, H, W).reshape(N, H * W) & ~frontier
    dist = torch.full((N, H * W), UNREACHABLE, dtype=torch.int32, device=device)
    dist.masked_fill_(frontier, 0)

    frontier = frontier.view(N, H, W)
    cand = cand.view(N, H, W)
    nxt = torch.empty_like(frontier)
    limit = H * W if max_iters is None else min(int(max_iters), H * W)

    step = 0
    while step < limit:
        for _ in range(min(_CHECK_EVERY, limit - step)):
            step += 1
            # nxt = 4-neighbour dilation of frontier (shifted slices), restricted to cand.
            nxt[:, 1:] = frontier[:, :-1]
            nxt[:, :1] = False
            nxt[:, :-1] |= frontier[:, 1:]
            nxt[:, :, 1:] |= frontier[:, :, :-1]
            nxt[:, :, :-1] |= frontier[:, :, 1:]
            nxt &= cand
            cand ^= nxt  # nxt is a subset of cand
            dist.masked_fill_(nxt.view(N, H * W), step)
            frontier, nxt = nxt, frontier
        if not bool(frontier.any()):  # the only host sync, once per chunk of steps
            break
    return dist.view(B, K, H, W)


# --------------------------------------------------------------------------- numba backend


def _pad(free: torch.Tensor) -> tuple[np.ndarray, int]:
    """The maps padded by a closed border, as the kernel reads them: ([B, (H+2)(W+2)] uint8,
    padded width W + 2)."""
    B, H, W = free.shape
    grids = np.zeros((B, H + 2, W + 2), dtype=np.uint8)
    grids[:, 1:-1, 1:-1] = free.detach().cpu().numpy()
    return grids.reshape(B, -1), W + 2


def _pad_cells(cells: torch.Tensor, valid: torch.Tensor, H: int, W: int, Wp: int) -> np.ndarray:
    """(row, col) cells [..., 2] -> padded flat indices [...] int64, -1 where not valid or off
    the grid."""
    c = cells.detach().cpu().numpy()
    r, col = c[..., 0], c[..., 1]
    ok = valid.detach().cpu().numpy() & (r >= 0) & (r < H) & (col >= 0) & (col < W)
    return np.where(ok, (r + 1) * Wp + col + 1, -1).astype(np.int64)


def _pad_flat(flat: torch.Tensor, valid: torch.Tensor, W: int, Wp: int) -> np.ndarray:
    """Unpadded flat indices [...] -> padded ones [...] int64, -1 where not valid."""
    q = flat.detach().cpu().numpy()
    return np.where(valid.detach().cpu().numpy(), (q // W + 1) * Wp + q % W + 1, -1).astype(
        np.int64
    )


_NONE = np.full((1, 0), -1, dtype=np.int64)  # no cells


def _run(grids, grid_of, src, *, read, Wp, closed=None, targets=None, target_of=None,
         read_of=None, first_level=False, finish_level=False, max_d=UNREACHABLE, labels=False):  # fmt: skip
    """One `_bfs_kernel` call over M searches (the layout of its arguments); read_of and
    target_of default to one row per search. Returns dist [M, Q] (and labels [M, Q])."""
    M = src.shape[0]
    own = np.arange(M, dtype=np.int64)
    if targets is None:
        targets, target_of = _NONE, np.zeros(M, dtype=np.int64)
    closed = np.full((M, 0), -1, dtype=np.int64) if closed is None else closed
    chunks = max(1, min(M, 4 * numba.get_num_threads())) if M >= PARALLEL_SEARCHES else 1
    cells = grids.shape[1]
    scratch = [np.zeros((chunks, cells), dtype=np.int32)]  # stamps: 0 = never visited
    scratch += [np.empty((chunks, cells), dtype=np.int32) for _ in range(3)]  # dist, label, queue
    dist, lab = _bfs_kernel(
        grids, np.asarray(grid_of, dtype=np.int64), src, closed, targets,
        own if target_of is None else np.asarray(target_of, dtype=np.int64),
        read, own if read_of is None else np.asarray(read_of, dtype=np.int64),
        Wp, first_level, finish_level, max_d, labels, *scratch,
    )  # fmt: skip
    return (dist, lab) if labels else dist


@numba.njit(cache=True, nogil=True)
def _search(grid, src, closed, targets, Wp, mark, first_level, finish_level, max_d,
            stamp, dist, lab, queue):  # fmt: skip  # pragma: no cover
    """The expansion core: one queue BFS over `grid` (padded, closed border) from the cells
    src (>= 0; a cell shared by two sources keeps the lower index as its label) with the cells
    `closed` shut (never a source). Leaves stamp[j] == mark, dist[j] and lab[j] (the label of
    the source it was reached from, the lowest at equal distance) at every reached cell.

    Stop rules, by the `targets` cells (-1: none; an empty row: none at all):
    * a cell at distance max_d is not expanded;
    * with targets, the search stops as soon as every target is reached, or with
      `finish_level` once the level of the last target reached is complete (so that the
      labels of that level are final);
    * `first_level`: it stops once the level of the first target reached is complete.
    """
    left = 0
    for t in range(targets.shape[0]):  # a target not yet reached is stamped -mark
        if targets[t] >= 0:
            stamp[targets[t]] = -mark
            left += 1
    for k in range(closed.shape[0]):
        j = closed[k]
        if j >= 0:
            is_src = False
            for s in src:
                is_src = is_src or s == j
            if not is_src:
                stamp[j] = mark
                dist[j] = UNREACHABLE
    limit = max_d  # cells at this distance are not expanded
    tail = 0
    for k in range(src.shape[0]):  # in index order: a shared cell keeps the lowest index
        s = src[k]
        if s >= 0 and stamp[s] != mark:
            if stamp[s] == -mark:
                left -= 1
                if first_level:
                    limit = 0
            stamp[s] = mark
            dist[s] = 0
            lab[s] = k
            queue[tail] = s
            tail += 1
    counting = targets.shape[0] > 0
    if counting and left == 0:
        return
    head = 0
    done = False
    while head < tail and not done:
        i = queue[head]
        if dist[i] >= limit:
            break
        head += 1
        d = dist[i] + 1
        li = lab[i]
        for o in (-Wp, Wp, -1, 1):
            j = i + o
            sj = stamp[j]
            if sj != mark:
                if grid[j]:
                    stamp[j] = mark
                    dist[j] = d
                    lab[j] = li
                    queue[tail] = j
                    tail += 1
                    if sj == -mark:
                        left -= 1
                        if first_level and d < limit:
                            limit = d
                        if left == 0:
                            if finish_level:
                                limit = min(limit, d)
                            else:
                                done = True
            elif dist[j] == d and li < lab[j]:
                lab[j] = li


def _bfs_kernel_impl(grids, grid_of, src, closed, targets, target_of, read, read_of, Wp,
                first_level, finish_level, max_d, labels, stamps, dists, labs, queues):  # fmt: skip  # pragma: no cover
    """M searches (`_search`) in parallel chunks: search n runs on grids[grid_of[n]] from
    src[n] with closed[n] shut and the stop rules on targets[target_of[n]], then reads its
    distances (and labels) at the cells read[read_of[n]] (-1: none). Returns (dist [M, Q] int32,
    UNREACHABLE where not reached; labels [M, Q] int64, -1 there, [0, Q] unless `labels`)."""
    M = src.shape[0]
    Q = read.shape[1]
    C = stamps.shape[0]
    out = np.full((M, Q), UNREACHABLE, dtype=np.int32)
    out_l = np.full((M if labels else 0, Q), -1, dtype=np.int64)
    for ch in numba.prange(C):
        stamp, dist, lab, queue = stamps[ch], dists[ch], labs[ch], queues[ch]
        for n in range(ch * M // C, (ch + 1) * M // C):
            if not (src[n] >= 0).any():
                continue  # no valid source: UNREACHABLE everywhere
            mark = n + 1
            _search(grids[grid_of[n]], src[n], closed[n], targets[target_of[n]], Wp, mark,
                    first_level, finish_level, max_d, stamp, dist, lab, queue)  # fmt: skip
            cells = read[read_of[n]]
            for q in range(Q):
                c = cells[q]
                if c >= 0 and stamp[c] == mark:
                    out[n, q] = dist[c]
                    if labels:
                        out_l[n, q] = lab[c]
    return out, out_l


# Below this many searches one call is too short to pay for waking the workers (40x40 / 4 robots
# / 100 worlds: 400 planner searches of a few cells each); the serial build runs.
PARALLEL_SEARCHES = 512
_bfs_kernel = _dispatch(_bfs_kernel_impl, lambda args: args[2].shape[0] >= PARALLEL_SEARCHES)
