"""Hand-made worlds for the planning and allocation tests: an ASCII map of M_t ('.' free,
'#' occupied, '?' unknown), robots and goals; the true map is taken to be the shared one."""

from __future__ import annotations

import torch

from vorl_trl.env import EnvConfig, World
from vorl_trl.execution.base import RandomExecutor

_CODE = {".": 1, "#": 2, "?": 0}


def known_from(rows: list[str]) -> torch.Tensor:
    """[H, W] int8 shared map from ASCII rows."""
    return torch.tensor([[_CODE[ch] for ch in row] for row in rows], dtype=torch.int8)


def hand_world(
    rows: list[str],
    robots: list[tuple[int, int]],
    goals: list[tuple[int, int]] | None = None,
    sense_radius: int = 1,
    batch: int = 1,
    stale_marks: str = "auto",
) -> World:
    """A World whose every one of `batch` worlds starts from this state through the public
    `World.place`: the shared map as drawn (nothing sensed on top), the true map its occupied
    cells ('?' cells are free), the robots on their start cells (visited), t = 0, no dynamic
    obstacles. A map without a frontier is explored: its worlds are done from the start, so a
    test of an unfinished world draws at least one '?' next to a free cell."""
    known = known_from(rows)
    H, W = known.shape
    cfg = EnvConfig(
        height=H,
        width=W,
        robots=len(robots),
        dynamic_obstacles=0,
        map="empty",
        sense_radius=sense_radius,
        stale_marks=stale_marks,
    )
    world = World(cfg, batch, seed=0)
    world.place(torch.tensor(robots, dtype=torch.long), static=known == 2, known=known,
                goals=None if goals is None else torch.tensor(goals, dtype=torch.long))  # fmt: skip
    return world


class Stay(RandomExecutor):
    """A reactive branch that always stays (scripted tests of the hybrid and the probe)."""

    def act(self, world):
        out = super().act(world)
        out.actions.zero_()
        return out
