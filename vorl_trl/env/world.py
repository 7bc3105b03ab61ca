"""The batched exploration world: B worlds x N robots as tensors (SPEC sections 1 and 2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vorl_trl.env import dynamics as dyn
from vorl_trl.env.config import EnvConfig, resolve_device
from vorl_trl.env.maps import fixed_map, generate_world


@dataclass
class StepInfo:
    """What one step did, per robot [B, N] (bool) unless noted."""

    action: torch.Tensor  # [B, N] long: the executed action (0 when the move did not happen)
    moved: torch.Tensor
    collision: torch.Tensor
    blocked: torch.Tensor
    reached: torch.Tensor  # robot stood on its goal after the step
    new_cells: torch.Tensor  # [B, N] int: cells of the robot's window that were unknown before
    newly_done: torch.Tensor  # [B] bool


class World:
    """B independent worlds stepped as one batch.

    World b of this object is world `world_offset + b` of the setting: its map, starts and every
    random draw of its obstacles depend on (seed, world_offset + b, episode) alone. State tensors
    are attributes, updated in place by `reset` and `step`; finished worlds are frozen until reset.
    """

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int,
        seed: int = 0,
        device: str | torch.device = "cpu",
        world_offset: int = 0,
    ):
        self.cfg = cfg.validate()
        self.device = resolve_device(device)
        self.B, self.N, self.D = int(batch_size), cfg.robots, cfg.dynamic_obstacles
        self.H, self.W = cfg.H, cfg.W
        self.T = cfg.t_max
        self.seed = int(seed)
        self._base = fixed_map(cfg)
        if self._base is not None:
            self.H, self.W = self._base.shape
        self.world_id = torch.arange(self.B, device=self.device) + world_offset  # [B]
        self.episode = torch.full((self.B,), -1, dtype=torch.long, device=self.device)  # [B]
        B, N, D, H, W, dev = self.B, self.N, self.D, self.H, self.W, self.device
        self.static = torch.zeros(B, H, W, dtype=torch.bool, device=dev)
        self.robot_pos = torch.zeros(B, N, 2, dtype=torch.long, device=dev)
        self.dyn_pos = torch.zeros(B, D, 2, dtype=torch.long, device=dev)
        self.dyn_heading = torch.zeros(B, D, dtype=torch.long, device=dev)
        self.dyn_phase = torch.zeros(B, D, dtype=torch.float32, device=dev)
        self.known = torch.zeros(B, H, W, dtype=torch.int8, device=dev)
        self.goals = torch.full((B, N, 2), -1, dtype=torch.long, device=dev)
        self.t = torch.zeros(B, dtype=torch.long, device=dev)
        self.done = torch.zeros(B, dtype=torch.bool, device=dev)
        self.success = torch.zeros(B, dtype=torch.bool, device=dev)
        self.visited = torch.zeros(B, N, H * W, dtype=torch.bool, device=dev)  # kappa per robot
        self.collisions = torch.zeros(B, dtype=torch.long, device=dev)
        self.blocked = torch.zeros(B, dtype=torch.long, device=dev)
        self.coverage = torch.zeros(B, self.T + 1, dtype=torch.float32, device=dev)
        self.frontier = torch.zeros(B, H, W, dtype=torch.bool, device=dev)
        self.reset()

    # ------------------------------------------------------------------ reset
    def reset(self, mask: torch.Tensor | None = None) -> None:
        """(Re)generate the worlds where mask [B] is True (all when None): next episode of each."""
        mask = torch.ones(self.B, dtype=torch.bool, device=self.device) if mask is None else mask
        idx = mask.nonzero().squeeze(1)
        if idx.numel() == 0:
            return
        self.episode[idx] += 1
        worlds = self.world_id[idx].tolist()
        episodes = self.episode[idx].tolist()
        gen = [generate_world(self.cfg, self.seed, w, e, self._base) for w, e in zip(worlds, episodes)]
        dev = self.device

        def stack(key: str, dtype: torch.dtype) -> torch.Tensor:
            return torch.as_tensor(np.stack([g[key] for g in gen]), dtype=dtype, device=dev)

        self.static[idx] = stack("static", torch.bool)
        self.robot_pos[idx] = stack("robots", torch.long).view(-1, self.N, 2)
        self.dyn_pos[idx] = stack("dynamic", torch.long).view(-1, self.D, 2)
        self.dyn_heading[idx] = stack("heading", torch.long).view(-1, self.D)
        self.dyn_phase[idx] = 0.0
        self.goals[idx] = -1
        self.t[idx] = 0
        self.done[idx] = False
        self.success[idx] = False
        self.collisions[idx] = 0
        self.blocked[idx] = 0
        self.coverage[idx] = 0.0
        self.visited[idx] = False
        self.known[idx] = 0
        # Sense the start, then mark the start cells visited.
        dyn.sense(self.known, self.static, self.dyn_pos, self.robot_pos, self.cfg.sense_radius, mask)
        self._mark_visited(mask)
        self.frontier = dyn.frontiers(self.known)
        self.coverage[:, 0] = torch.where(mask, self.known_fraction(), self.coverage[:, 0])
        finished = mask & ~self.frontier.flatten(1).any(1)
        self.success |= finished
        self.done |= finished

    # ------------------------------------------------------------------ helpers
    def dyn_occ(self) -> torch.Tensor:
        """[B, H, W] bool: a dynamic obstacle stands there now."""
        return _occupancy(self.dyn_pos, self.H, self.W)

    def robot_occ(self) -> torch.Tensor:
        """[B, H, W] bool: a robot stands there now."""
        return _occupancy(self.robot_pos, self.H, self.W)

    def known_fraction(self) -> torch.Tensor:
        """[B] known cells / cells of the map."""
        return (self.known != dyn.UNKNOWN).flatten(1).float().mean(1)

    def action_mask(self) -> torch.Tensor:
        """S_{i,t}: [B, N, 5] bool."""
        return dyn.action_mask(self.known, self.robot_pos)

    def _mark_visited(self, mask: torch.Tensor) -> None:
        cells = dyn.flat_index(self.robot_pos, self.W).unsqueeze(-1)  # [B, N, 1]
        seen = self.visited.gather(2, cells) | mask.view(-1, 1, 1)
        self.visited.scatter_(2, cells, seen)

    # ------------------------------------------------------------------ step
    def step(self, actions: torch.Tensor) -> StepInfo:
        """Advance every unfinished world by one step. actions [B, N] long in 0..4."""
        B, N, H, W = self.B, self.N, self.H, self.W
        active = ~self.done  # [B]
        mask = self.action_mask()
        actions = actions.long().clamp(0, 4)
        ok = mask.gather(2, actions.unsqueeze(2)).squeeze(2) & active.unsqueeze(1)
        actions = torch.where(ok, actions, 0)  # infeasible or finished: stay
        target = self.robot_pos + dyn.ACTION_DELTAS.to(self.device)[actions]  # [B, N, 2]

        # Obstacles move on positions at t; a robot entering the cell an obstacle enters collides.
        self.dyn_pos, self.dyn_heading, self.dyn_phase = dyn.step_dynamic_obstacles(
            self.static, self.dyn_pos, self.dyn_heading, self.dyn_phase, self.robot_pos, active,
            (self.seed, self.world_id, self.episode, self.t), self.cfg.speed, self.cfg.turn_prob,
            self.cfg.pattern == "patrol",
        )
        wants = actions != 0
        dyn_flat = dyn.flat_index(self.dyn_pos, W)
        collision = wants & dyn.member(dyn.flat_index(target, W), dyn_flat, H * W)
        target = torch.where(collision.unsqueeze(2), self.robot_pos, target)
        new_pos, blocked = dyn.resolve_robot_moves(self.robot_pos, target, H, W)
        moved = (new_pos != self.robot_pos).any(2)
        self.robot_pos = new_pos

        # Sensing and the shared map.
        _, new_cells = dyn.sense(
            self.known, self.static, self.dyn_pos, new_pos, self.cfg.sense_radius, active
        )
        self.frontier = dyn.frontiers(self.known)

        # Episode bookkeeping and metrics (SPEC section 2).
        self.t = self.t + active.long()
        self.collisions += collision.sum(1)
        self.blocked += blocked.sum(1)
        cov_t = self.t.clamp_max(self.T).unsqueeze(1)
        self.coverage.scatter_(1, cov_t, self.known_fraction().unsqueeze(1))
        explored = ~self.frontier.flatten(1).any(1)
        newly_done = active & (explored | (self.t >= self.T))
        self.success |= active & explored
        self.done |= newly_done
        self._mark_visited(active & ~newly_done)
        reached = (self.robot_pos == self.goals).all(2) & active.unsqueeze(1)
        executed = torch.where(moved, actions, 0)
        return StepInfo(executed, moved, collision, blocked, reached, new_cells, newly_done)

    # ------------------------------------------------------------------ metrics
    def episode_metrics(self) -> dict[str, torch.Tensor]:
        """Per-world metrics of SPEC section 2 so far ([B] tensors)."""
        kappa = self.visited.sum(1)  # [B, HW]: robots that stood on each cell
        overlap = (kappa >= 2).sum(1).float() / (kappa >= 1).sum(1).clamp_min(1).float()
        el_all = torch.where(self.success, self.t, torch.full_like(self.t, self.T))
        return {
            "success": self.success.clone(),
            "t_star": torch.where(self.success, self.t, torch.full_like(self.t, -1)),
            "el_all": el_all,
            "overlap": overlap,
            "collisions": self.collisions.clone(),
            "blocked": self.blocked.clone(),
            "coverage": self.known_fraction(),
            "steps": self.t.clone(),
        }


def _occupancy(pos: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """[B, K, 2] positions -> [B, H, W] bool occupancy."""
    B = pos.shape[0]
    grid = torch.zeros(B, H * W, dtype=torch.bool, device=pos.device)
    grid.scatter_(1, dyn.flat_index(pos, W), True)
    return grid.view(B, H, W)
