"""BFS distances of one reassignment round (SPEC section 3): known-free cells, 4-connected."""

from __future__ import annotations

import numpy as np
import torch

from vorl_trl.planning.distance import _HAS_NUMBA, UNREACHABLE, distance_fields

if _HAS_NUMBA:
    import numba


def frontier_distances(
    free: torch.Tensor,
    sources: torch.Tensor,
    valid: torch.Tensor,
    flat: torch.Tensor,
    fvalid: torch.Tensor | None = None,
    backend: str = "auto",
) -> torch.Tensor:
    """d(x_k, f) at the listed frontier cells.

    free [B, H, W] bool; sources [B, K, 2] long (each source cell is traversable even when not
    free); valid [B, K] bool (invalid sources cost nothing and give UNREACHABLE); flat [B, F] long
    query cells, fvalid [B, F] bool (None: all). Returns [B, K, F] int32, UNREACHABLE where there
    is no path or the query is not valid.

    Backends with equal results: "numba" (CPU) searches until every query cell of its world is
    found and writes only the [B, K, F] answers; "torch" gathers from full `distance_fields`.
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
        return _frontier_distances_numba(free, sources, valid, flat, fvalid)
    if backend != "torch":
        raise ValueError(f"unknown backend {backend!r}; expected 'torch', 'numba' or 'auto'")
    fields = distance_fields(free, sources, valid, backend="torch")  # [B, K, H, W]
    d = fields.view(B, K, H * W).gather(2, flat.unsqueeze(1).expand(B, K, F))
    return torch.where(fvalid.unsqueeze(1), d, UNREACHABLE)


def _frontier_distances_numba(free, sources, valid, flat, fvalid) -> torch.Tensor:
    B, H, W = free.shape
    K, F = sources.shape[1], flat.shape[1]
    Wp = W + 2
    PW = (H + 2) * Wp
    open_pad = np.zeros((B, H + 2, Wp), dtype=np.uint8)
    open_pad[:, 1:-1, 1:-1] = free.detach().cpu().numpy()
    src = sources.detach().cpu().numpy().reshape(B * K, 2)
    ok = valid.detach().cpu().numpy().reshape(B * K)
    ok = ok & (src[:, 0] >= 0) & (src[:, 0] < H) & (src[:, 1] >= 0) & (src[:, 1] < W)
    src_pad = np.where(ok, (src[:, 0] + 1) * Wp + src[:, 1] + 1, -1).astype(np.int64)
    q = flat.detach().cpu().numpy()
    q_pad = ((q // W + 1) * Wp + q % W + 1).astype(np.int64)
    q_ok = fvalid.detach().cpu().numpy()
    # slot[b, cell] = 1 + the query's list index (0: not a query); a cell is listed at most once.
    slot = np.zeros((B, PW), dtype=np.int32)
    bi, fi = np.nonzero(q_ok)
    slot[bi, q_pad[bi, fi]] = fi + 1
    n_chunks = min(B * K, 4 * numba.get_num_threads())
    out = _frontier_bfs_kernel(
        open_pad.reshape(B, PW),
        src_pad,
        slot,
        q_ok.sum(1).astype(np.int64),
        K,
        Wp,
        F,
        np.zeros((n_chunks, PW), dtype=np.int32),
        np.empty((n_chunks, PW), dtype=np.int32),
        np.empty((n_chunks, PW), dtype=np.int32),
    )
    return torch.from_numpy(out).view(B, K, F).to(free.device)


if _HAS_NUMBA:

    @numba.njit(cache=True, parallel=True, nogil=True)
    def _frontier_bfs_kernel(
        open_pad, src, slot, n_query, K, Wp, F, stamps, dists, queues
    ):  # pragma: no cover
        """BFS per source n over open_pad[n // K] (closed border), stopped once every query
        cell of the world is found; out[n, f] = distance to query f. Returns [B*K, F] int32."""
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
                if where[s] > 0:
                    out[n, where[s] - 1] = 0
                    left -= 1
                while head < tail and left > 0:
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
                            if where[j] > 0:
                                out[n, where[j] - 1] = d
                                left -= 1
        return out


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
