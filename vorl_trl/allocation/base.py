"""The allocator interface: a GoalProvider whose `assign` works on one reassignment round.

A round lists the frontier candidates F_t of every world, computes the BFS distances d(x_i, f)
over known-free cells from the robots that need them (once per round, and only in worlds with a
robot due), and hands both to the allocator's `choose`. The reassignment schedule (every
Delta_as steps, and at once on reaching the goal, having none, or the goal leaving F_t) is the
base class's `GoalProvider.due`.

Registry: `ALLOCATORS` (`vorl_trl.env.goals`, a `vorl_trl.registry.Registry`): the dataclass
`<Name>AllocatorConfig` (field `name` = the registry key, `associated_class()` = `<Name>Allocator`)
<-> `conf/allocator/<name>.yaml`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from vorl_trl.allocation.config import AllocatorConfig  # noqa: F401 - re-exported
from vorl_trl.allocation.frontiers import Frontiers, cells_at, frontier_cells
from vorl_trl.env.dynamics import UNKNOWN, flat_index, window_cells
from vorl_trl.env.goals import ALLOCATORS, GoalProvider
from vorl_trl.env.world import World
from vorl_trl.planning.bfs import UNREACHABLE, distance_fields, frontier_distances


@dataclass
class Round:
    """What every allocator sees in one reassignment round."""

    world: World
    need: torch.Tensor  # [B, N] bool: robots to reassign now
    fidelity: torch.Tensor  # [B, N] float p_{i,t}
    fr: Frontiers  # F_t as padded lists [B, F]
    d: torch.Tensor | None  # [B, N, F] int32 d(x_i, f); UNREACHABLE where no path or not computed

    @property
    def reach(self) -> torch.Tensor:
        """[B, N, F] bool: f is a frontier reachable from robot i."""
        return (self.d < UNREACHABLE) & self.fr.valid.unsqueeze(1)

    def held(self) -> torch.Tensor:
        """[B, F] bool: f is the current goal of a robot that is not being reassigned."""
        W = self.world.W
        goals = self.world.goals
        keep = ~self.need & (goals[..., 0] >= 0)  # [B, N]
        same = flat_index(goals, W).unsqueeze(2) == self.fr.flat.unsqueeze(1)  # [B, N, F]
        return (same & keep.unsqueeze(2)).any(1) & self.fr.valid


class FrontierAllocator(GoalProvider):
    """Base of the allocators: builds the round, subclasses implement `choose`."""

    nearest_only: ClassVar[bool] = False  # only the nearest frontiers' distances are needed

    def __init__(self, cfg: Any = None, reassign_every: int = 10):
        super().__init__(reassign_every)
        self.cfg = cfg if cfg is not None else ALLOCATORS.config_of(type(self))()
        self.dyn_marks: torch.Tensor | None = None  # [B, H, W] bool, see `observe_dynamic_marks`
        self.approaching: torch.Tensor | None = None  # [B, N] bool: holds an `approach_goals` goal

    def stale(self, world: World) -> torch.Tensor:
        """An approach goal is not a frontier by design: it is kept until the robot reaches it
        or the periodic round (not reassigned, at the cost of three BFS, on every step)."""
        stale = super().stale(world)
        if self.approaching is not None and self.approaching.shape == stale.shape:
            stale = stale & ~self.approaching
        return stale

    def update(
        self, world: World, fidelity: torch.Tensor | None = None, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        if getattr(self.cfg, "approach_unreachable", False):
            self.dyn_marks = observe_dynamic_marks(world, self.dyn_marks)
        return super().update(world, fidelity, mask)

    @classmethod
    def from_config(cls, cfg: Any, reassign_every: int = 10, **_: Any) -> FrontierAllocator:
        """The evaluator's constructor: the option dataclass plus Delta_as of the env."""
        return cls(cfg, reassign_every=reassign_every)

    def sources(self, world: World, need: torch.Tensor) -> torch.Tensor | None:
        """[B, N] bool: robots whose distances `Round.d` holds (default: the due ones); None:
        the allocator computes what it needs itself."""
        return need

    def assign(self, world: World, need: torch.Tensor, fidelity: torch.Tensor) -> torch.Tensor:
        marks = self.dyn_marks
        if marks is not None and marks.shape != world.known.shape:
            marks = None
        rows = need.any(1).nonzero().squeeze(1)  # [K] the worlds with a robot due
        # a round sees its own world only: skip the others (a World; views have no `take`)
        if rows.numel() < world.B and hasattr(world, "take"):
            part, part_approaching = self._assign(
                world.take(rows), need[rows], fidelity[rows], None if marks is None else marks[rows]
            )
            goals = world.goals.clone()
            goals[rows] = part
            approaching = torch.zeros_like(need)
            approaching[rows] = part_approaching
        else:
            goals, approaching = self._assign(world, need, fidelity, marks)
        if self.approaching is None or self.approaching.shape != need.shape:
            self.approaching = torch.zeros_like(need)
        self.approaching = torch.where(need, approaching, self.approaching)
        return goals

    def _assign(
        self, world: World, need: torch.Tensor, fidelity: torch.Tensor, marks: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One round on `world`: (goals [B, N, 2], approaching [B, N] bool); marks: the dynamic
        marks of these worlds (None: observed now)."""
        fr = frontier_cells(world.frontier)
        src = self.sources(world, need)
        d = None
        if src is not None:
            d = frontier_distances(
                world.traversable(), world.robot_pos, src, fr.flat, fr.valid, self.nearest_only
            )
        index = torch.where(need, self.choose(Round(world, need, fidelity, fr, d)), -1)  # [B, N]
        goals = cells_at(fr, index)
        approaching = torch.zeros_like(need)
        if getattr(self.cfg, "approach_unreachable", False):
            stuck = need & (index < 0) & fr.valid.any(1, keepdim=True)
            if bool(stuck.any()):
                if marks is None:
                    marks = observe_dynamic_marks(world, None)
                approach = approach_goals(world, stuck, fr, marks)
                goals = torch.where(stuck.unsqueeze(2), approach, goals)
                approaching = stuck & (approach[..., 0] >= 0)
        return goals, approaching

    def choose(self, rnd: Round) -> torch.Tensor:
        """index [B, N] into rnd.fr (-1: no goal) for the robots of rnd.need; others ignored."""
        raise NotImplementedError


def nearest_index(d: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """argmin of the int distances d [B, N, F] over mask -> [B, N] (-1 when the mask is empty);
    ties go to the lower index."""
    masked = torch.where(mask, d, UNREACHABLE)
    best = masked.argmin(-1)  # torch.argmin returns the first of equal minima
    return torch.where(masked.gather(-1, best.unsqueeze(-1)).squeeze(-1) < UNREACHABLE, best, -1)


def observe_dynamic_marks(world: World, marks: torch.Tensor | None) -> torch.Tensor:
    """[B, H, W] bool: cells where the robots last saw a dynamic obstacle (sensing tells dynamic
    obstacles from static ones; the shared map stores both as occupied). Every cell in a robot's
    sensing window now takes what is seen there now; worlds at t = 0 start afresh."""
    B, H, W = world.known.shape
    if marks is None or marks.shape != (B, H, W):
        marks = torch.zeros(B, H, W, dtype=torch.bool, device=world.device)
    idx, inside = window_cells(world.robot_pos, world.cfg.sense_radius, H, W)  # [B, N*K]
    seen = torch.zeros(B, H * W + 1, dtype=torch.bool, device=world.device)
    seen.scatter_(1, torch.where(inside, idx, H * W), True)
    seen = seen[:, : H * W].view(B, H, W)
    marks = marks & (world.t != 0).view(B, 1, 1)
    return torch.where(seen, world.dyn_occ(), marks)


def approach_goals(
    world: World, robots: torch.Tensor, fr: Frontiers, dyn_marks: torch.Tensor
) -> torch.Tensor:
    """For robots [B, N] with no frontier reachable over known-free cells: the known-free cell
    they can reach that is closest to their nearest frontier, distances taken over known-free
    cells, unknown cells and dyn_marks [B, H, W] (cells last seen holding a dynamic obstacle).
    The next cell on from there is a mark (an unknown one would make it a frontier), which the
    robot re-observes on arrival. Returns goals [B, N, 2] ((-1, -1) when there is none).
    Three BFS per such robot, the first stopped at the nearest frontier."""
    H, W = world.H, world.W
    free = world.traversable()
    # Unknown cells count as passable too: a stale mark may hide the unknown cells behind it.
    passable = free | dyn_marks | (world.known == UNKNOWN)
    through = frontier_distances(passable, world.robot_pos, robots, fr.flat, fr.valid, True)
    target = nearest_index(through, (through < UNREACHABLE) & fr.valid.unsqueeze(1))  # [B, N]
    goals = torch.full((world.B, world.N, 2), -1, dtype=torch.long, device=world.device)
    bi, ii = (robots & (target >= 0)).nonzero(as_tuple=True)  # one BFS batch row per robot
    if bi.numel() == 0:
        return goals
    aim = cells_at(fr, target)[bi, ii].unsqueeze(1)  # [M, 1, 2]
    to_target = distance_fields(passable[bi], aim).view(-1, H * W)
    reach = distance_fields(free[bi], world.robot_pos[bi, ii].unsqueeze(1)).view(-1, H * W)
    key = torch.where(reach < UNREACHABLE, to_target.long(), UNREACHABLE) * (H * W)
    best = (key + torch.arange(H * W, device=key.device)).argmin(-1)  # ties: lower cell
    goals[bi, ii] = torch.stack((best // W, best % W), -1)
    return goals
