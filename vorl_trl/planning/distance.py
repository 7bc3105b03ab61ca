"""Batched BFS distance fields on 4-connected grids.

One BFS per (batch, source) pair, unit step cost, over the ``free`` cells of each map.
Two interchangeable backends give identical results:

* ``"torch"``: a masked 4-neighbour wavefront on tensors (all ``B*K`` fields at once,
  dilation by shifted slices, convergence checked only every few steps so that there
  is no host sync per step). Device-agnostic, meant for CUDA.
* ``"numba"``: a queue BFS per field in a parallel ``njit`` kernel. Fast on CPU.

The source cell is always treated as traversable: it has distance 0 even when it is not
free, and expands into its free neighbours (a robot stands on its own cell; a goal may
be any cell). Sources that are invalid (``valid`` False) or out of bounds give a field
that is ``UNREACHABLE`` everywhere.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from vorl_trl.timing import timed

try:  # numba is optional: without it, "auto" falls back to the torch backend.
    import numba

    _HAS_NUMBA = True
except ImportError:  # pragma: no cover - numba is a dependency of the project
    numba = None
    _HAS_NUMBA = False

__all__ = ["UNREACHABLE", "bfs_reference", "distance_at", "distance_fields"]

UNREACHABLE: int = 2**30
"""int32 sentinel for unreachable cells and for the fields of invalid sources."""

_CHECK_EVERY = 16  # torch backend: wavefront steps between two convergence checks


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

    if backend == "auto":
        backend = "numba" if (free.device.type == "cpu" and _HAS_NUMBA) else "torch"
    if backend not in ("torch", "numba"):
        raise ValueError(f"unknown backend {backend!r}; expected 'torch', 'numba' or 'auto'")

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
        return _distance_fields_torch(free, sources, valid, max_iters)
    if not _HAS_NUMBA:
        raise RuntimeError("backend='numba' requested but numba is not installed")
    return _distance_fields_numba(free, sources, valid, max_iters)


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


# --------------------------------------------------------------------------- torch backend


def _distance_fields_torch(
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

if _HAS_NUMBA:

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _bfs_kernel(open_pad, src, p2o, out, queues, grids, K, Wp, max_d):  # pragma: no cover
        """Level-synchronous queue BFS per field on maps padded by a blocked border.

        open_pad: [B, (H+2)*(W+2)] uint8, 1 where free (border 0); src: [N] int64 padded
        flat source index or -1 (invalid); p2o: [(H+2)*(W+2)] int64 padded -> unpadded
        flat index (interior only); Wp = W + 2; out: [N, H*W] int32, pre-filled with UNREACHABLE;
        queues / grids: [C, (H+2)*(W+2)] int32 / uint8 scratch, one row per chunk of
        fields; cells farther than max_d stay UNREACHABLE.
        """
        N = src.shape[0]
        C = queues.shape[0]
        for ch in numba.prange(C):
            queue = queues[ch]
            grid = grids[ch]
            for n in range(ch * N // C, (ch + 1) * N // C):
                dist = out[n]
                s = src[n]
                if s < 0:
                    continue
                grid[:] = open_pad[n // K]  # 1 = free and not yet visited
                grid[s] = 0
                dist[p2o[s]] = 0
                queue[0] = s
                head = 0
                tail = 1
                d = 0
                while head < tail and d < max_d:
                    d += 1
                    level_end = tail
                    while head < level_end:
                        i = queue[head]
                        head += 1
                        for j in (i - Wp, i + Wp, i - 1, i + 1):
                            if grid[j]:
                                grid[j] = 0
                                dist[p2o[j]] = d
                                queue[tail] = j
                                tail += 1


def _distance_fields_numba(
    free: torch.Tensor, sources: torch.Tensor, valid: torch.Tensor, max_iters: int | None
) -> torch.Tensor:
    """Numba queue BFS on CPU copies of the inputs; see :func:`distance_fields`."""
    B, H, W = free.shape
    K = sources.shape[1]
    N = B * K
    device = free.device
    Wp = W + 2

    open_pad = np.zeros((B, H + 2, Wp), dtype=np.uint8)
    open_pad[:, 1:-1, 1:-1] = free.detach().cpu().numpy()
    src_np = sources.detach().cpu().reshape(N, 2).numpy()
    ok = valid.detach().cpu().reshape(N).numpy().copy()
    r, c = src_np[:, 0], src_np[:, 1]
    ok &= (r >= 0) & (r < H) & (c >= 0) & (c < W)
    flat_src = np.where(ok, (r + 1) * Wp + (c + 1), -1).astype(np.int64)

    n_chunks = min(N, 4 * numba.get_num_threads())
    PW = (H + 2) * Wp
    queues = np.empty((n_chunks, PW), dtype=np.int32)  # each cell is enqueued at most once
    grids = np.empty((n_chunks, PW), dtype=np.uint8)
    # Filled here, not in the kernel: first-touch page faults from many threads are slow.
    out = np.full((N, H * W), UNREACHABLE, dtype=np.int32)
    max_d = UNREACHABLE if max_iters is None else min(int(max_iters), UNREACHABLE)
    p2o = np.zeros((H + 2, Wp), dtype=np.int64)
    p2o[1:-1, 1:-1] = np.arange(H * W).reshape(H, W)
    _bfs_kernel(
        open_pad.reshape(B, PW), flat_src, p2o.reshape(PW), out, queues, grids, K, Wp, max_d
    )
    return torch.from_numpy(out).view(B, K, H, W).to(device)
