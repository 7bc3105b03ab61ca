"""The batched exploration world: B worlds x N robots as tensors (docs/spec.md sections 1 and 2)."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import tensorclass

from vorl_trl.env import dynamics as dyn
from vorl_trl.env.config import EnvConfig, check_explorable, check_seed, resolve_device
from vorl_trl.env.generation import generate_worlds
from vorl_trl.env.kernels import (
    WORLD_KERNELS,
    StepOut,
    StepParams,
    StepState,
    StepWork,
    action_mask_kernel,
    note_cold_compile,
    step_kernel,
)
from vorl_trl.env.maps import map_with_info
from vorl_trl.env.observation import local_observation
from vorl_trl.errors import ConfigError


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


@tensorclass
class WorldState:
    """Every per-world state tensor of a `World`, batch [B]. H, W the map, N robots, D dynamic
    obstacles, T = T_max. Updated in place by the numba step; the torch step replaces some."""

    world_id: torch.Tensor  # [B] long: the setting's world index (seeds the map and the draws)
    episode: torch.Tensor  # [B] long: episodes drawn by this world (-1 before the first)
    static: torch.Tensor  # [B, H, W] bool: static obstacles
    robot_pos: torch.Tensor  # [B, N, 2] long: (row, col)
    dyn_pos: torch.Tensor  # [B, D, 2] long: dynamic obstacles' (row, col)
    dyn_heading: torch.Tensor  # [B, D] long: 0 up, 1 down, 2 left, 3 right
    dyn_phase: torch.Tensor  # [B, D] float32: speed accumulator, a move at >= 1
    dyn_last: torch.Tensor  # [B, D, 2] long: each obstacle's cell before its last move (its own until it moves)
    known: torch.Tensor  # [B, H, W] int8: the shared map, 0 unknown, 1 free, 2 occupied
    goals: torch.Tensor  # [B, N, 2] long: each robot's goal cell, (-1, -1) for none
    t: torch.Tensor  # [B] long: steps taken this episode
    done: torch.Tensor  # [B] bool: explored or t = T
    success: torch.Tensor  # [B] bool: explored
    visited: torch.Tensor  # [B, N, H*W] bool: cells each robot stood on (kappa)
    collisions: torch.Tensor  # [B] long: robot-obstacle collisions so far
    blocked: torch.Tensor  # [B] long: moves held back by robot-robot conflicts so far
    coverage: torch.Tensor  # [B, T + 1] float32: known fraction after each step
    frontier: torch.Tensor  # [B, H, W] bool: known-free cells next to an unknown one
    frontier_count: torch.Tensor  # [B] long
    known_count: torch.Tensor  # [B] long: known cells

    @classmethod
    def empty(cls, B: int, N: int, D: int, H: int, W: int, T: int, device, world_offset: int = 0):
        """The state of B worlds before their first reset."""
        dev = device
        zeros = lambda *shape, dtype=torch.long: torch.zeros(*shape, dtype=dtype, device=dev)  # noqa: E731
        return cls(
            world_id=torch.arange(B, device=dev) + world_offset,
            episode=torch.full((B,), -1, dtype=torch.long, device=dev),
            static=zeros(B, H, W, dtype=torch.bool),
            robot_pos=zeros(B, N, 2),
            dyn_pos=zeros(B, D, 2),
            dyn_heading=zeros(B, D),
            dyn_phase=zeros(B, D, dtype=torch.float32),
            dyn_last=zeros(B, D, 2),
            known=zeros(B, H, W, dtype=torch.int8),
            goals=torch.full((B, N, 2), -1, dtype=torch.long, device=dev),
            t=zeros(B),
            done=zeros(B, dtype=torch.bool),
            success=zeros(B, dtype=torch.bool),
            visited=zeros(B, N, H * W, dtype=torch.bool),
            collisions=zeros(B),
            blocked=zeros(B),
            coverage=zeros(B, T + 1, dtype=torch.float32),
            frontier=zeros(B, H, W, dtype=torch.bool),
            frontier_count=zeros(B),
            known_count=zeros(B),
            batch_size=[B],
            device=dev,
        )


_STATE_FIELDS = tuple(WorldState.__dataclass_fields__)


class World:
    """B independent worlds stepped as one batch.

    World b of this object is world `world_offset + b` of the setting: its map, starts and every
    random draw of its obstacles depend on (seed, world_offset + b, episode) alone. The state is
    `self.state` (a WorldState), its fields also read and written as attributes (`world.known`);
    `reset` and `step` update it; finished worlds are frozen until reset.
    """

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int,
        seed: int = 0,
        device: str | torch.device = "cpu",
        world_offset: int = 0,
        backend: str = "auto",
        static_map: np.ndarray | None = None,
    ):
        self.cfg = cfg.validate()
        self.device = resolve_device(device)
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ConfigError(f"batch_size must be a positive integer, got {batch_size!r}")
        self.B, self.N, self.D = int(batch_size), cfg.robots, cfg.dynamic_obstacles
        self.H, self.W = cfg.H, cfg.W
        self.seed = check_seed(seed)
        self.backend = resolve_backend(backend, self.device)
        if static_map is None:
            self._base, self.closed_cells = map_with_info(cfg)
        else:
            self._base, self.closed_cells = _check_map(static_map, cfg.map_components)
        if self._base is not None:
            self.H, self.W = self._base.shape
            check_explorable(self.H, self.W, cfg.sense_radius, "env.map" if static_map is None else "static_map")
        self.T = cfg.t_max_for(self.H, self.W)
        B, N, D, H, W, dev = self.B, self.N, self.D, self.H, self.W, self.device
        self.state = WorldState.empty(B, N, D, H, W, self.T, dev, world_offset)
        self._mask: torch.Tensor | None = None  # cached action mask of the current state
        self._work = _step_work(B, N, D, H, W, cfg.sense_radius)  # the numba kernel's workspace
        # the world generation runs numba kernels with either backend
        note_cold_compile(WORLD_KERNELS if self.backend == "numba" else WORLD_KERNELS[1:])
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
        gen = generate_worlds(self.cfg, self.seed, worlds, episodes, self._base)
        dev = self.device

        def stack(key: str, dtype: torch.dtype) -> torch.Tensor:
            return torch.as_tensor(gen[key], dtype=dtype, device=dev)

        self.static[idx] = stack("static", torch.bool)
        n = len(worlds)
        self.robot_pos[idx] = stack("robots", torch.long).view(n, self.N, 2)
        self.dyn_pos[idx] = stack("dynamic", torch.long).view(n, self.D, 2)
        self.dyn_heading[idx] = stack("heading", torch.long).view(n, self.D)
        self.dyn_phase[idx] = 0.0
        self.dyn_last[idx] = self.dyn_pos[idx]
        self.goals[idx] = -1
        self.t[idx] = 0
        self.done[idx] = False
        self.success[idx] = False
        self.collisions[idx] = 0
        self.blocked[idx] = 0
        self.coverage[idx] = 0.0
        self.visited[idx] = False
        self.known[idx] = 0
        self._mask = None
        self._start(mask)

    def place(
        self,
        robot_pos: torch.Tensor,
        dyn_pos: torch.Tensor | None = None,
        dyn_heading: torch.Tensor | None = None,
        static: torch.Tensor | None = None,
        known: torch.Tensor | None = None,
        goals: torch.Tensor | None = None,
    ) -> None:
        """Start every world from a hand-made state (tests, scripted scenes): positions
        [B, N, 2] / [B, D, 2], headings [B, D], static [B, H, W]; the episode restarts at t = 0.
        `known` [B, H, W] int8 (0 unknown, 1 free, 2 occupied): the shared map to start from,
        taken as it is (what the robots would sense at t = 0 is not added); default: what they
        sense. `goals` [B, N, 2]: the robots' goals (default none, (-1, -1)). Each input may
        leave out leading dimensions (one state for every world)."""
        dev = self.device
        for name in ("t", "collisions", "blocked", "dyn_phase", "coverage", "known"):
            getattr(self, name).zero_()
        for name in ("done", "success", "visited"):
            getattr(self, name).fill_(False)
        self.goals.fill_(-1)
        # copy_ into the state tensors: an expanded input is never aliased (at B = 1 an
        # expand + contiguous would be the caller's own tensor, and reset would overwrite it).
        given = {"static": static, "robot_pos": robot_pos, "dyn_pos": dyn_pos,
                 "dyn_heading": dyn_heading, "known": known, "goals": goals}  # fmt: skip
        for name, value in given.items():
            if value is not None:
                state = getattr(self, name)
                state.copy_(torch.as_tensor(value, dtype=state.dtype, device=dev).expand_as(state))
        self.dyn_last.copy_(self.dyn_pos)
        everything = torch.ones(self.B, dtype=torch.bool, device=dev)
        self._start(everything, sense=known is None)

    def _start(self, mask: torch.Tensor, sense: bool = True) -> None:
        """Sense the start of the worlds in mask [B] (unless not `sense`: the map is given),
        mark the start cells visited."""
        if sense:
            dyn.sense(
                self.known, self.static, self.dyn_pos, self.robot_pos, self.cfg.sense_radius, mask
            )
        self._mark_visited(mask)
        self.refresh()
        self.coverage[:, 0] = torch.where(mask, self.known_fraction(), self.coverage[:, 0])
        finished = mask & (self.frontier_count == 0)
        self.success |= finished
        self.done |= finished

    # ------------------------------------------------------------------ helpers
    def dyn_occ(self) -> torch.Tensor:
        """[B, H, W] bool: a dynamic obstacle stands there now."""
        return _occupancy(self.dyn_pos, self.H, self.W)

    def in_view(self) -> torch.Tensor:
        """[B, H, W] bool: cells inside some robot's sensing window now."""
        B, H, W = self.B, self.H, self.W
        idx, inside = dyn.window_cells(self.robot_pos, self.cfg.sense_radius, H, W)  # [B, N*K]
        seen = torch.zeros(B, H * W + 1, dtype=torch.bool, device=self.device)
        seen.scatter_(1, torch.where(inside, idx, H * W), True)
        return seen[:, : H * W].view(B, H, W)

    def stale_marks(self) -> torch.Tensor:
        """[B, H, W] bool: cells the map marks occupied because a dynamic obstacle was seen there
        (sensing tells dynamic from static obstacles) and that no robot sees now."""
        marks = (self.known == dyn.OCCUPIED) & ~self.static
        return marks & ~self.in_view()

    def known_as(self, stale_marks: str) -> torch.Tensor:
        """[B, H, W] int8: `known` with the stale marks read as FREE when `stale_marks` is
        `passable` (how a reactive policy's window reads them: `PolicyConfig.stale_marks`),
        `known` itself otherwise."""
        if stale_marks != "passable":
            return self.known
        return self.known.masked_fill(self.stale_marks(), dyn.FREE)

    def traversable(self) -> torch.Tensor:
        """[B, H, W] bool: cells planner and allocator may route through: known-free cells, plus
        stale dynamic-obstacle marks when `env.stale_marks` is `passable` (or `auto`)."""
        free = self.known == dyn.FREE
        if self.cfg.stale_marks != "blocked":
            free = free | self.stale_marks()
        return free

    def take(self, index: torch.Tensor) -> World:
        """A new World holding copies of worlds `index` [K] (long) of this one, with the same
        world ids and episodes, so that copies draw the same obstacle randomness (the branch
        probe's counterfactual rollouts)."""
        out = copy.copy(self)
        out.state = self.state[index.to(self.device)].clone()
        out.B = int(index.numel())
        out._mask = None
        out._work = _step_work(out.B, self.N, self.D, self.H, self.W, self.cfg.sense_radius)
        return out

    def robot_occ(self) -> torch.Tensor:
        """[B, H, W] bool: a robot stands there now."""
        return _occupancy(self.robot_pos, self.H, self.W)

    def known_fraction(self) -> torch.Tensor:
        """[B] known cells / cells of the map."""
        return self.known_count.float() / (self.H * self.W)

    def action_mask(self) -> torch.Tensor:
        """S_{i,t}: [B, N, 5] bool (cached until the state changes; do not modify)."""
        if self._mask is None:
            if self.backend == "numba":
                self._mask = torch.empty(self.B, self.N, 5, dtype=torch.bool)
                action_mask_kernel(self.known.numpy(), self.robot_pos.numpy(), self._mask.numpy())
            else:
                self._mask = dyn.action_mask(self.known, self.robot_pos)
        return self._mask

    def observe(
        self, radius: int, extras: bool, stale_marks: str = "blocked", trail: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every robot's local observation of `known_as(stale_marks)` (`observation.
        local_observation`, the world's backend; `trail` with `extras`: the dynamic obstacles'
        previous cells as channel 7) and the action mask of `known`: (window, goal_vec, mask
        [B, N, 5]); the observation's pass computes the mask too when it is not cached and both
        read `known` (do not modify the mask)."""
        known = self.known_as(stale_marks)
        fuse = self._mask is None and known is self.known
        mask = torch.empty(self.B, self.N, 5, dtype=torch.bool, device=self.device) if fuse else None
        window, goal_vec = local_observation(
            known, self.dyn_pos, self.robot_pos, self.goals, radius, self.visited,
            backend=self.backend, extras=extras, mask_out=mask,
            dyn_last=self.dyn_last if trail else None,
        )  # fmt: skip
        if fuse:
            self._mask = mask
        return window, goal_vec, self.action_mask()

    def refresh(self) -> None:
        """Recompute frontiers, counts and caches after editing state tensors by hand."""
        self._update_counts()
        self._mask = None

    def _update_counts(self) -> None:
        self.frontier = dyn.frontiers(self.known)
        self.frontier_count = self.frontier.flatten(1).sum(1)
        self.known_count = (self.known != dyn.UNKNOWN).flatten(1).sum(1)

    def _mark_visited(self, mask: torch.Tensor) -> None:
        cells = dyn.flat_index(self.robot_pos, self.W).unsqueeze(-1)  # [B, N, 1]
        seen = self.visited.gather(2, cells) | mask.view(-1, 1, 1)
        self.visited.scatter_(2, cells, seen)

    # ------------------------------------------------------------------ step
    def step(self, actions: torch.Tensor) -> StepInfo:
        """Advance every unfinished world by one step. actions [B, N] long in 0..4; an
        infeasible action (off the grid or into a cell the map marks occupied) is a stay."""
        actions = actions.to(self.device)
        before = self.dyn_pos.clone()  # the numba step moves the obstacles in place
        info = self._step_numba(actions) if self.backend == "numba" else self._step_torch(actions)
        moved = (self.dyn_pos != before).any(2, keepdim=True)
        self.dyn_last = torch.where(moved, before, self.dyn_last)
        self._mask = None
        return info

    def _step_numba(self, actions: torch.Tensor) -> StepInfo:
        B, N = self.B, self.N
        info = StepInfo(
            action=torch.empty(B, N, dtype=torch.long),
            moved=torch.empty(B, N, dtype=torch.bool),
            collision=torch.empty(B, N, dtype=torch.bool),
            blocked=torch.empty(B, N, dtype=torch.bool),
            reached=torch.empty(B, N, dtype=torch.bool),
            new_cells=torch.empty(B, N, dtype=torch.long),
            newly_done=torch.empty(B, dtype=torch.bool),
        )
        c = self.cfg
        fields = self.state.to_dict()  # one call: a field read costs ~3 us
        state = StepState(**{f: fields[f].numpy() for f in StepState._fields})
        params = StepParams(self.seed, c.speed, c.turn_prob, c.pattern == "patrol", c.sense_radius, self.T)
        out = StepOut(**{f: getattr(info, f).numpy() for f in StepOut._fields})
        step_kernel(state, actions.long().contiguous().numpy(), params, self._work, out)
        return info

    def _step_torch(self, actions: torch.Tensor) -> StepInfo:
        H, W = self.H, self.W
        active = ~self.done  # [B]
        mask = self.action_mask()
        actions = actions.long().clamp(0, 4)
        ok = mask.gather(2, actions.unsqueeze(2)).squeeze(2) & active.unsqueeze(1)
        actions = torch.where(ok, actions, 0)  # infeasible or finished: stay
        target = self.robot_pos + dyn.ACTION_DELTAS.to(self.device)[actions]  # [B, N, 2]

        # Obstacles move on positions at t; a robot entering the cell an obstacle enters collides.
        self.dyn_pos, self.dyn_heading, self.dyn_phase = dyn.step_dynamic_obstacles(
            self.static,
            self.dyn_pos,
            self.dyn_heading,
            self.dyn_phase,
            self.robot_pos,
            active,
            (self.seed, self.world_id, self.episode, self.t),
            self.cfg.speed,
            self.cfg.turn_prob,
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
        self._update_counts()

        # Episode bookkeeping and metrics (docs/spec.md section 2).
        self.t = self.t + active.long()
        self.collisions += collision.sum(1)
        self.blocked += blocked.sum(1)
        cov_t = self.t.clamp_max(self.T).unsqueeze(1)
        self.coverage.scatter_(1, cov_t, self.known_fraction().unsqueeze(1))
        explored = self.frontier_count == 0
        newly_done = active & (explored | (self.t >= self.T))
        self.success |= active & explored
        self.done |= newly_done
        self._mark_visited(active & ~newly_done)
        reached = (self.robot_pos == self.goals).all(2) & active.unsqueeze(1)
        executed = torch.where(moved, actions, 0)
        return StepInfo(executed, moved, collision, blocked, reached, new_cells, newly_done)

    # ------------------------------------------------------------------ metrics
    def episode_metrics(self) -> dict[str, torch.Tensor]:
        """Per-world metrics of docs/spec.md section 2 so far ([B] tensors)."""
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


def resolve_backend(backend: str, device: torch.device) -> str:
    """The world step's backend: "numba" (kernels.py) on the CPU, the tensor functions ("torch",
    identical results, no host sync in the step) on any other device; "auto" chooses."""
    if backend not in ("auto", "torch", "numba"):
        raise ConfigError(f"unknown world backend {backend!r}: use auto, torch or numba")
    if backend == "numba" and device.type != "cpu":
        raise ConfigError("the numba backend runs on the CPU only")
    if backend == "auto":
        return "numba" if device.type == "cpu" else "torch"
    return backend


def _state_field(name: str) -> property:
    def get(self: World) -> torch.Tensor:
        return getattr(self.state, name)

    def put(self: World, value: torch.Tensor) -> None:
        setattr(self.state, name, value)

    return property(get, put, doc=f"self.state.{name}")


for _name in _STATE_FIELDS:
    setattr(World, _name, _state_field(_name))


def _check_map(grid: np.ndarray, components: str = "largest") -> tuple[np.ndarray, int]:
    """A user-given static map: ([H, W] bool (True = obstacle) component-filled, cells closed)."""
    from vorl_trl.env.layouts import closed_cells
    from vorl_trl.env.maps import _keep_largest

    grid = np.asarray(grid)
    if grid.ndim != 2 or min(grid.shape) < 2:
        raise ConfigError(f"static_map must be a 2-D array of at least 2x2, got shape {grid.shape}")
    grid = grid.astype(bool)
    if grid.all():
        raise ConfigError("static_map has no free cell")
    return _keep_largest(grid, components, "static_map"), closed_cells(grid)


def _step_work(B: int, N: int, D: int, H: int, W: int, radius: int) -> StepWork:
    """The numba step kernel's per-world workspace (kernels.StepWork)."""
    window = (2 * radius + 1) ** 2
    return StepWork(
        occ=np.zeros((B, H * W), dtype=np.int8),
        lanes=np.zeros((B, 8, max(N, D, 1)), dtype=np.int64),
        cells=np.zeros((B, 2, max(N * window, 1)), dtype=np.int32),
    )


def _occupancy(pos: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """[B, K, 2] positions -> [B, H, W] bool occupancy."""
    B = pos.shape[0]
    grid = torch.zeros(B, H * W, dtype=torch.bool, device=pos.device)
    grid.scatter_(1, dyn.flat_index(pos, W), True)
    return grid.view(B, H, W)
