"""BFS distances of one reassignment round (SPEC section 3): known-free cells, 4-connected."""

from __future__ import annotations

import numpy as np
import torch

from vorl_trl.planning.distance import _HAS_NUMBA, UNREACHABLE, distance_fields
from vorl_trl.timing import timed

if _HAS_NUMBA:
    import numba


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
    distance from each source are guaranteed (farther ones may read UNREACHABLE).

    Backends with equal results: "numba" (CPU) stops each search once every query cell of its
    world is found (or the nearest level) and writes only the [B, K, F] answers; "torch" gathers
    from full `distance_fields`.
    """
    B, H, W = free.shape
    K, F = sources.shape[1], flat.shape[1]
    dev = free.device
    if fvalid is None:
        fvalid = torch.ones(B, F, dtype=torch.bool, device=dev)
    if not bool(valid.any()) or F == 0:
        return torch.full((B, K, F), UNREACHABLE, dtype=torch.int32, device=dev)
    if backend == "auto":
        backend = "numba" if (dev.type == "cpu" and _HAS_NUMBA) else "torch"
    if backend == "numba":
        open_pad, src_pad, q_pad, Wp = _padded(free, sources, valid, flat, fvalid)
        n_chunks = min(B * K, 4 * numba.get_num_threads())
        PW = open_pad.shape[1]
        slot = np.zeros((B, PW), dtype=np.int32)  # 1 + list index of the query there, 0: none
        bi, fi = np.nonzero(q_pad >= 0)
        slot[bi, q_pad[bi, fi]] = fi + 1
        out = _frontier_bfs_kernel(
            open_pad, src_pad.reshape(B * K), slot, (q_pad >= 0).sum(1).astype(np.int64), K, Wp,
            F, nearest_only, *_scratch(n_chunks, PW, 3),
        )  # fmt: skip
        return torch.from_numpy(out).view(B, K, F).to(dev)
    if backend != "torch":
        raise ValueError(f"unknown backend {backend!r}; expected 'torch', 'numba' or 'auto'")
    fields = distance_fields(free, sources, valid, backend="torch")  # [B, K, H, W]
    d = fields.view(B, K, H * W).gather(2, flat.unsqueeze(1).expand(B, K, F))
    return torch.where(fvalid.unsqueeze(1), d, UNREACHABLE)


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
    if backend == "auto":
        backend = "numba" if (dev.type == "cpu" and _HAS_NUMBA) else "torch"
    if backend == "numba" and F > 0:
        open_pad, src_pad, q_pad, Wp = _padded(free, sources, valid, flat, fvalid)
        n_chunks = min(B, 4 * numba.get_num_threads())
        dist, owner = _voronoi_bfs_kernel(
            open_pad, src_pad, q_pad, Wp, *_scratch(n_chunks, open_pad.shape[1], 4)
        )
        return torch.from_numpy(dist).to(dev), torch.from_numpy(owner).to(dev)
    if backend not in ("numba", "torch"):
        raise ValueError(f"unknown backend {backend!r}; expected 'torch', 'numba' or 'auto'")
    d = frontier_distances(free, sources, valid, flat, fvalid, backend="torch")  # [B, K, F]
    key = d.long() * K + torch.arange(K, device=dev).view(1, K, 1)
    best = key.amin(1) if K else torch.full((B, F), UNREACHABLE * max(K, 1), device=dev)
    reached = best // max(K, 1) < UNREACHABLE
    dist = torch.where(reached, best // max(K, 1), UNREACHABLE).to(torch.int32)
    return dist, torch.where(reached, best % max(K, 1), -1)


def _padded(free, sources, valid, flat, fvalid):
    """NumPy inputs of the kernels on maps padded by a closed border: (open [B, PW] uint8,
    sources [B, K] padded flat or -1, queries [B, F] padded flat or -1, padded width)."""
    B, H, W = free.shape
    Wp = W + 2
    open_pad = np.zeros((B, H + 2, Wp), dtype=np.uint8)
    open_pad[:, 1:-1, 1:-1] = free.detach().cpu().numpy()
    src = sources.detach().cpu().numpy()
    ok = valid.detach().cpu().numpy() & (src[..., 0] >= 0) & (src[..., 0] < H)
    ok &= (src[..., 1] >= 0) & (src[..., 1] < W)
    src_pad = np.where(ok, (src[..., 0] + 1) * Wp + src[..., 1] + 1, -1).astype(np.int64)
    q = flat.detach().cpu().numpy()
    q_pad = np.where(fvalid.detach().cpu().numpy(), (q // W + 1) * Wp + q % W + 1, -1)
    return open_pad.reshape(B, -1), src_pad, q_pad.astype(np.int64), Wp


def _scratch(chunks: int, cells: int, n: int) -> list[np.ndarray]:
    """Per-chunk int32 scratch rows for the kernels: a zeroed stamp array, then n - 1 more."""
    return [np.zeros((chunks, cells), dtype=np.int32)] + [
        np.empty((chunks, cells), dtype=np.int32) for _ in range(n - 1)
    ]


if _HAS_NUMBA:

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _frontier_bfs_kernel(
        open_pad, src, slot, n_query, K, Wp, F, nearest_only, stamps, dists, queues
    ):  # pragma: no cover
        """BFS per source n over open_pad[n // K] (closed border), stopped once every query
        cell of the world is found (nearest_only: once the level of the first query found is
        complete); out[n, f] = distance to query f. Returns [B*K, F] int32."""
        M = src.shape[0]
        C = stamps.shape[0]
        out = np.full((M, F), UNREACHABLE, dtype=np.int32)
        for ch in numba.prange(C):
            stamp = stamps[ch]
            dist = dists[ch]
            queue = queues[ch]
            for n in range(ch * M // C, (ch + 1) * M // C):
                s = src[n]
                if s < 0:
                    continue
                b = n // K
                grid = open_pad[b]
                where = slot[b]
                left = n_query[b]
                mark = n + 1
                stamp[s] = mark
                dist[s] = 0
                queue[0] = s
                head = 0
                tail = 1
                stop = UNREACHABLE  # cells at this distance need no expansion
                if where[s] > 0:
                    out[n, where[s] - 1] = 0
                    left -= 1
                    if nearest_only:
                        stop = 0
                while head < tail and left > 0:
                    i = queue[head]
                    if dist[i] >= stop:
                        break
                    head += 1
                    d = dist[i] + 1
                    for o in (-Wp, Wp, -1, 1):
                        j = i + o
                        if stamp[j] != mark and grid[j]:
                            stamp[j] = mark
                            dist[j] = d
                            queue[tail] = j
                            tail += 1
                            if where[j] > 0:
                                out[n, where[j] - 1] = d
                                left -= 1
                                if nearest_only and d < stop:
                                    stop = d
        return out

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _voronoi_bfs_kernel(
        open_pad, src, query, Wp, stamps, dists, labels, queues
    ):  # pragma: no cover
        """One level-synchronous BFS per world from all its sources at once; a cell's label is
        the lowest source index among those at its distance (the minimum over its parents in
        the previous level). Stops after the level where the last query is found. Returns
        (dist [B, F] int32, owner [B, F] int64), UNREACHABLE / -1 where no source reaches."""
        B, K = src.shape
        F = query.shape[1]
        C = stamps.shape[0]
        out_d = np.full((B, F), UNREACHABLE, dtype=np.int32)
        out_l = np.full((B, F), -1, dtype=np.int64)
        for ch in numba.prange(C):
            stamp = stamps[ch]
            dist = dists[ch]
            lab = labels[ch]
            queue = queues[ch]
            for b in range(ch * B // C, (ch + 1) * B // C):
                grid = open_pad[b]
                mark = b + 1
                for f in range(F):  # mark the query cells (a negative stamp: not yet reached)
                    if query[b, f] >= 0:
                        stamp[query[b, f]] = -mark
                tail = 0
                left = 0
                for f in range(F):
                    left += query[b, f] >= 0
                for k in range(K):  # in index order: a shared cell keeps the lowest index
                    s = src[b, k]
                    if s >= 0 and stamp[s] != mark:
                        left -= stamp[s] == -mark
                        stamp[s] = mark
                        dist[s] = 0
                        lab[s] = k
                        queue[tail] = s
                        tail += 1
                head = 0
                d = 0
                while head < tail and left > 0:
                    d += 1
                    level_end = tail
                    while head < level_end:
                        i = queue[head]
                        head += 1
                        li = lab[i]
                        for o in (-Wp, Wp, -1, 1):
                            j = i + o
                            if stamp[j] != mark:
                                if grid[j]:
                                    left -= stamp[j] == -mark
                                    stamp[j] = mark
                                    dist[j] = d
                                    lab[j] = li
                                    queue[tail] = j
                                    tail += 1
                            elif dist[j] == d and li < lab[j]:
                                lab[j] = li
                for f in range(F):
                    c = query[b, f]
                    if c >= 0:
                        if stamp[c] == mark:
                            out_d[b, f] = dist[c]
                            out_l[b, f] = lab[c]
                        else:
                            stamp[c] = 0  # unreached query: clear its marker
        return out_d, out_l


def window_distances(
    free: torch.Tensor, sources: torch.Tensor, valid: torch.Tensor, radius: int
) -> torch.Tensor:
    """BFS distances up to `radius` inside each source's Chebyshev-radius window.

    A path of length <= radius stays inside that window, so a wavefront on [B, K, S, S] windows
    (S = 2 radius + 1) gives the exact BFS distance whenever it is at most `radius`.
    free [B, H, W] bool; sources [B, K, 2]; valid [B, K]. Returns [B, K, S, S] int32 (window
    cell (a, b) is grid cell source + (a - radius, b - radius)): the distance when <= radius,
    UNREACHABLE otherwise, off the grid and for invalid sources. The source is traversable.
    """
    B, H, W = free.shape
    K = sources.shape[1]
    dev = free.device
    S = 2 * radius + 1
    off = torch.arange(-radius, radius + 1, device=dev)
    rows = sources[..., 0:1, None] + off.view(1, 1, S, 1)  # [B, K, S, 1]
    cols = sources[..., 1:2, None] + off.view(1, 1, 1, S)  # [B, K, 1, S]
    inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)  # [B, K, S, S]
    idx = (rows.clamp(0, H - 1) * W + cols.clamp(0, W - 1)).reshape(B, K * S * S)
    open_ = free.reshape(B, H * W).gather(1, idx).view(B, K, S, S) & inside
    reached = torch.zeros(B, K, S, S, dtype=torch.bool, device=dev)
    reached[:, :, radius, radius] = valid
    dist = torch.full((B, K, S, S), UNREACHABLE, dtype=torch.int32, device=dev)
    dist.masked_fill_(reached, 0)
    wave = reached.clone()
    for step in range(1, radius + 1):
        grow = torch.zeros_like(wave)
        grow[..., 1:, :] |= wave[..., :-1, :]
        grow[..., :-1, :] |= wave[..., 1:, :]
        grow[..., :, 1:] |= wave[..., :, :-1]
        grow[..., :, :-1] |= wave[..., :, 1:]
        wave = grow & open_ & ~reached
        reached |= wave
        dist.masked_fill_(wave, step)
    return dist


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
