"""Batched world generation: `maps.generate_world` for many worlds at once, the same arrays.

A world's draws come from its own NumPy generator (`rng.world_rng`), so they stay in NumPy,
one world at a time, in the order `generate_world` takes them: the density, the [H, W]
uniforms of the map, the robots' and the obstacles' start indices, the headings. What lies
between the draws (thresholding, the largest free component, the free-cell lists) runs in two
numba kernels over all worlds. The cases this does not cover (clustered starts, a random map
with too few free cells, which `generate_world` redraws) go through `generate_world` itself.
"""

from __future__ import annotations

import numba
import numpy as np

from vorl_trl.env.config import EnvConfig
from vorl_trl.env.maps import generate_world
from vorl_trl.env.rng import world_rng


def generate_worlds(
    cfg: EnvConfig,
    seed: int,
    worlds: list[int],
    episodes: list[int],
    base: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """`generate_world(cfg, seed, w, e, base)` for each (w, e), stacked: static [K, H, W] bool,
    robots [K, N, 2], dynamic [K, D, 2], heading [K, D] (int64)."""
    K, N, D = len(worlds), cfg.robots, cfg.dynamic_obstacles
    if cfg.start != "uniform" or K == 0:
        return _stack(
            [generate_world(cfg, seed, w, e, base) for w, e in zip(worlds, episodes, strict=True)]
        )
    rngs = [world_rng(seed, w, e) for w, e in zip(worlds, episodes, strict=True)]
    if base is None:
        H, W = cfg.H, cfg.W
        uniforms = np.empty((K, H, W))
        density = np.empty(K)
        for k, rng in enumerate(rngs):
            density[k] = (
                cfg.p_occ if cfg.p_occ_max is None else rng.uniform(cfg.p_occ, cfg.p_occ_max)
            )
            rng.random((H, W), out=uniforms[k])
        static = np.empty((K, H, W), dtype=bool)
        n_free = np.empty(K, dtype=np.int64)
        _largest_free_component(uniforms, density, static, n_free)
    else:
        static = np.broadcast_to(base, (K, *base.shape))
        n_free = np.full(K, int((~base).sum()), dtype=np.int64)
    redo = n_free < N + D  # generate_world draws such a map again (or fails): let it
    pick = np.zeros((K, N + D), dtype=np.int64)
    heading = np.zeros((K, D), dtype=np.int64)
    for k, rng in enumerate(rngs):
        if not redo[k]:
            pick[k, :N] = rng.choice(n_free[k], N, replace=False)
            if D:
                pick[k, N:] = rng.choice(n_free[k] - N, D, replace=False)
            heading[k] = rng.integers(0, 4, size=D)
    cells = np.zeros((K, N + D, 2), dtype=np.int64)
    _start_cells(static, pick, N, cells)
    out = {
        "static": np.array(static),
        "robots": cells[:, :N],
        "dynamic": cells[:, N:],
        "heading": heading,
    }
    for k in np.flatnonzero(redo):
        one = generate_world(cfg, seed, worlds[k], episodes[k], base)
        for key, value in one.items():
            out[key][k] = value
    return out


def _stack(gen: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.stack([g[key] for g in gen]) for key in gen[0]} if gen else {}


@numba.njit(cache=True, nogil=True)
def _largest_free_component(uniforms, density, static, n_free):  # pragma: no cover
    """layouts.fill_components(uniforms[k] < density[k]) into static [K, H, W] for every world
    k, with its free cells n_free [K]: a BFS labels the 4-connected free components in raster
    order of their first cell (scipy's labels), the first largest stays free. The grid is
    padded by a ring of obstacles, so that a neighbour is one add away (no bounds tests)."""
    K, H, W = uniforms.shape
    P = W + 2
    blocked = np.ones((H + 2) * P, dtype=np.bool_)
    label = np.empty((H + 2) * P, dtype=np.int64)
    queue = np.empty(H * W, dtype=np.int64)
    for k in range(K):
        label[:] = 0
        for r in range(H):
            for c in range(W):
                blocked[(r + 1) * P + c + 1] = uniforms[k, r, c] < density[k]
        best, best_size, n = 0, 0, 0
        for r in range(H):
            for c in range(W):
                q0 = (r + 1) * P + c + 1
                if blocked[q0] or label[q0]:
                    continue
                n += 1
                label[q0] = n
                queue[0] = q0
                head, tail = 0, 1
                while head < tail:
                    q = queue[head]
                    head += 1
                    for nb in (q - P, q + P, q - 1, q + 1):
                        if not blocked[nb] and not label[nb]:
                            label[nb] = n
                            queue[tail] = nb
                            tail += 1
                if tail > best_size:
                    best, best_size = n, tail
        for r in range(H):
            for c in range(W):
                static[k, r, c] = label[(r + 1) * P + c + 1] != best
        n_free[k] = best_size


@numba.njit(cache=True, nogil=True)
def _start_cells(static, pick, N, cells):  # pragma: no cover
    """The (row, col) of the start indices pick [K, N + D] into world k's free cells in
    row-major order (the robots', the first N) and, for the obstacles, into the free cells left
    when the robots' are taken out (generate_world's `np.argwhere` lists); cells [K, N + D, 2].
    A world with fewer than N + D free cells is left alone (generate_world makes it)."""
    K, H, W = static.shape
    free = np.empty(H * W, dtype=np.int64)
    rest = np.empty(H * W, dtype=np.int64)
    taken = np.zeros(H * W, dtype=np.bool_)
    for k in range(K):
        m = 0
        for r in range(H):
            for c in range(W):
                if not static[k, r, c]:
                    free[m] = r * W + c
                    m += 1
        if m < pick.shape[1]:
            continue
        for i in range(N):
            q = free[pick[k, i]]
            cells[k, i, 0], cells[k, i, 1] = q // W, q % W
        for i in range(N):
            taken[cells[k, i, 0] * W + cells[k, i, 1]] = True
        n = 0
        for p in range(m):
            if not taken[free[p]]:
                rest[n] = free[p]
                n += 1
        for i in range(N):
            taken[cells[k, i, 0] * W + cells[k, i, 1]] = False
        for j in range(N, pick.shape[1]):
            q = rest[pick[k, j]]
            cells[k, j, 0], cells[k, j, 1] = q // W, q % W
