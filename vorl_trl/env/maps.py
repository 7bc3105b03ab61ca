"""Static maps and start positions (docs/spec.md section 1). NumPy, one world at a time: reset
only."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vorl_trl.env.config import EnvConfig
from vorl_trl.env.layouts import LAYOUTS, closed_cells, fill_components
from vorl_trl.env.rng import world_rng
from vorl_trl.errors import ConfigError

# MovingAI's terrain characters (https://movingai.com/benchmarks/formats.html)
_MOVINGAI_FREE = set(".GS")
_MOVINGAI_BLOCKED = set("@OTW")


def random_map(rng: np.random.Generator, H: int, W: int, p_occ: float) -> np.ndarray:
    """Bernoulli(p_occ) obstacles, then component filling. [H, W] bool (True = obstacle)."""
    return fill_components(rng.random((H, W)) < p_occ)


def load_movingai(path: str | Path, components: str = "largest") -> np.ndarray:
    """Read a MovingAI `.map` file (`read_movingai`): [H, W] bool, True = obstacle, free cells
    outside the largest component closed (ConfigError instead when `components` is `error`)."""
    return _keep_largest(read_movingai(path), components, f"map file {path}")


def read_movingai(path: str | Path) -> np.ndarray:
    """The cells of a MovingAI `.map` file as written (type/height/width/map header; passable
    `.` `G` `S`, blocked `@` `O` `T` `W`): [H, W] bool, True = obstacle. ConfigError naming the
    row and column of any other character, or the row of the wrong length."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        why = getattr(err, "strerror", None) or "not a text file"
        raise ConfigError(f"cannot read map file {path}: {why}") from None
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0].lower()] = parts[1]
        i += 1
    try:
        H, W = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        H = W = -1
    if i >= len(lines) or H < 1 or W < 1:
        raise ConfigError(
            f"malformed map file {path}: needs 'height N', 'width N' (N >= 1) and 'map' lines"
        )
    rows = [ln.rstrip("\n\r") for ln in lines[i + 1 :]]
    while len(rows) > H and not rows[-1].strip():  # blank lines after the map's rows
        rows.pop()
    while rows and not rows[-1]:  # empty lines at the end (a row of spaces is a row, said below)
        rows.pop()
    if len(rows) != H:
        raise ConfigError(
            f"malformed map file {path}: the header says height {H}, found {len(rows)} rows after 'map'"
        )
    grid = np.zeros((H, W), dtype=bool)
    for r, row in enumerate(rows):
        if not row.strip():
            raise ConfigError(
                f"malformed map file {path}: row {r} is blank ({'empty' if not row else 'only whitespace'}); "
                f"each of the {H} rows after 'map' needs {W} cells of . G S @ O T W"
            )
        if len(row) != W:
            raise ConfigError(
                f"malformed map file {path}: row {r} has {len(row)} cells, the header says width {W}"
            )
        for c, ch in enumerate(row):
            if ch in _MOVINGAI_BLOCKED:
                grid[r, c] = True
            elif ch not in _MOVINGAI_FREE:
                raise ConfigError(
                    f"map file {path}: unknown character {ch!r} at row {r}, column {c} "
                    "(passable: . G S; blocked: @ O T W)"
                )
    if grid.all():
        raise ConfigError(f"map file {path} has no free cell")
    return grid


def _keep_largest(grid: np.ndarray, components: str, what: str) -> np.ndarray:
    closed = closed_cells(grid)
    if closed and components == "error":
        raise ConfigError(
            f"{what}: {closed} free cells lie outside the largest connected component "
            "(env.map_components=largest closes them)"
        )
    return fill_components(grid)


def check_explorable_map(grid: np.ndarray, cfg: EnvConfig, what: str) -> None:
    """ConfigError for a fixed map that leaves nothing to explore: its free cells do not hold
    the robots and obstacles with a cell to spare, or every robot sees all of them (and their
    neighbours) from any start cell at `sense_radius`, so every episode would end at reset
    with SR 1 and EL 0."""
    free = ~grid
    n = int(free.sum())
    N, D = cfg.robots, cfg.dynamic_obstacles
    if n <= N + D:
        raise ConfigError(
            f"{what}: its {n} free cells hold env.robots={N} + env.dynamic_obstacles={D} with no "
            "cell left to explore"
        )
    r = cfg.sense_radius
    for axis, size in ((0, grid.shape[0]), (1, grid.shape[1])):
        used = np.flatnonzero(free.any(axis=1 - axis))
        a, b = int(used[0]), int(used[-1])
        lo, hi = max(a - 1, 0), min(b + 1, size - 1)
        if hi - a > r or b - lo > r:
            return
    raise ConfigError(
        f"{what}: its {n} free cells are seen whole from any of them at env.sense_radius={r}: "
        "no frontier to explore (every episode would end at reset)"
    )


def map_with_info(cfg: EnvConfig) -> tuple[np.ndarray | None, int]:
    """(the map shared by every world, or None for random maps; free cells it closed).
    ConfigError for a map with nothing to explore (`check_explorable_map`)."""
    if cfg.map is None:
        return None, 0
    if cfg.map in LAYOUTS:
        raw = LAYOUTS[cfg.map](cfg.H, cfg.W)
        grid, closed = fill_components(raw), closed_cells(raw)
        what = f"env.map={cfg.map}"
    else:
        raw = read_movingai(cfg.map)
        closed = closed_cells(raw)
        what = f"map file {cfg.map}"
        grid = _keep_largest(raw, cfg.map_components, what)
    check_explorable_map(grid, cfg, what)
    return grid, closed


def fixed_map(cfg: EnvConfig) -> np.ndarray | None:
    """The map shared by every world when `cfg.map` names a layout or a file, else None."""
    return map_with_info(cfg)[0]


def _cluster_cells(rng: np.random.Generator, free: np.ndarray, n: int) -> np.ndarray:
    """n distinct free cells from the smallest square patch around a random free cell holding n."""
    cells = np.argwhere(free)
    centre = cells[rng.integers(len(cells))]
    for r in range(max(free.shape) + 1):
        lo = np.maximum(centre - r, 0)
        hi = centre + r + 1
        patch = np.argwhere(free[lo[0] : hi[0], lo[1] : hi[1]]) + lo
        if len(patch) >= n:
            return patch[rng.choice(len(patch), n, replace=False)]
    raise AssertionError("unreachable: the whole map holds n free cells")


def generate_world(
    cfg: EnvConfig, seed: int, world: int, episode: int, base: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """World `world` of episode `episode`: a function of (seed, world, episode) alone.

    Returns numpy arrays: static [H, W] bool, robots [N, 2], dynamic [D, 2], heading [D] (0..3).
    """
    rng = world_rng(seed, world, episode)
    N, D = cfg.robots, cfg.dynamic_obstacles
    for _attempt in range(100 if base is None else 1):
        if base is not None:
            static = base
        else:
            p = cfg.p_occ if cfg.p_occ_max is None else rng.uniform(cfg.p_occ, cfg.p_occ_max)
            static = random_map(rng, cfg.H, cfg.W, p)
        if (~static).sum() >= N + D:
            break
    free = ~static
    if free.sum() < N + D:
        raise ConfigError(
            f"world {world}: {N} robots + {D} dynamic obstacles do not fit its {int(free.sum())} free cells"
        )
    if cfg.start == "cluster":
        robots = _cluster_cells(rng, free, N)
    else:
        cells = np.argwhere(free)
        robots = cells[rng.choice(len(cells), N, replace=False)]
    rest = free.copy()
    rest[robots[:, 0], robots[:, 1]] = False
    cells = np.argwhere(rest)
    dynamic = cells[rng.choice(len(cells), D, replace=False)] if D else np.zeros((0, 2), np.int64)
    heading = rng.integers(0, 4, size=D)
    return {"static": static, "robots": robots, "dynamic": dynamic, "heading": heading}
