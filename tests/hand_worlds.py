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
    """A World whose every one of `batch` worlds holds this state (t = 1, no dynamic obstacles)."""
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
    B = world.B
    world.static = (known == 2).expand(B, H, W).contiguous()
    world.known = known.expand(B, H, W).contiguous()
    world.robot_pos = torch.tensor(robots, dtype=torch.long).expand(B, -1, 2).contiguous()
    g = goals if goals is not None else [(-1, -1)] * len(robots)
    world.goals = torch.tensor(g, dtype=torch.long).expand(B, -1, 2).contiguous()
    world.t = torch.ones(B, dtype=torch.long)
    world.done = torch.zeros(B, dtype=torch.bool)
    world.refresh()
    return world


class Stay(RandomExecutor):
    """A reactive branch that always stays (scripted tests of the hybrid and the probe)."""

    def act(self, world):
        out = super().act(world)
        out.actions.zero_()
        return out
