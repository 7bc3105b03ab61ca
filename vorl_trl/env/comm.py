"""Limited, delayed and lossy communication: per-robot maps and the channel between them.

`comm=ideal` (the default) is the synchronized shared map of docs/spec.md section 1: no object of
this module is made and every result is the one without it. `comm=limited` gives each robot i its
own map M^i_t (int8, the docs/spec.md section 1 encoding) and a per-cell stamp (the step the value
was observed), and steps a channel after each sensing update of the world (`CommChannel.step`):

1. own sensing: robot i writes its R_s window (the values the world's map took there this step,
   which are what robot i sees now) with stamp t; a cell whose value changed joins its outbox;
2. send: each robot broadcasts one message: its position, its goal (claim), its fidelity p and
   the outbox cells with their values and stamps (all of them, or the `bandwidth` oldest ones:
   first queued first, ties by the lower flat index; the rest stay queued); every `resync`
   steps a robot queues its whole map again (the periodic full-map broadcast of map-sharing
   systems: without it, a lost message or a teammate out of range misses those cells for good);
3. links: robot j hears robot i when their distance is <= `range` (null: any): Chebyshev
   (`range_metric=chebyshev`) or the BFS steps between their cells over the known-free cells of
   the team's known map (`hops`: a wall between them lengthens it), and the link is not lost:
   keyed_uniform(seed, world, episode, t, i, j, purpose) >= `loss`, so every method meets the
   same losses whatever the batch; with `relay`, over any chain of such links within the step;
4. a message sent at t arrives at t + `delay` exactly; the receiver takes a cell when its stamp
   is newer than its own (the newest sender wins; equal stamps carry equal values, the truth at
   that step), and a cell whose value changed joins the receiver's outbox (maps are gossiped).
   It keeps the sender's last position, claim and p; a claim older than `claim_ttl` steps is
   dropped by the reader.

The world's own map stays the union of what the robots know (the per-cell newest observation is
the shared map of docs/spec.md section 1 exactly), so frontiers, `done`, coverage and the
docs/spec.md section 7 `known` are unchanged. Two backends give identical results: a numba kernel
(`comm_kernels`, CPU, one world per parallel iteration, work proportional to the cells that move)
and the dense tensor functions here (any device).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from vorl_trl.env.comm_kernels import LOSS_PURPOSE
from vorl_trl.env.config import COMMS, MAX_STEPS, CommConfig, LimitedComm, check_range  # noqa: F401 - re-exported
from vorl_trl.env.dynamics import FREE, OCCUPIED, UNKNOWN, frontiers, window_cells
from vorl_trl.env.rng import keyed_uniform
from vorl_trl.errors import ConfigError


@dataclass
class CommState:
    """The channel's memory. Cells are flat (HW = H * W); S = delay + 1 message slots."""

    maps: torch.Tensor  # [B, N, HW] int8 M^i (0 unknown, 1 free, 2 occupied)
    stamp: torch.Tensor  # [B, N, HW] int16 step of the value's observation, -1 never
    rank: torch.Tensor  # [B, N, HW] int16 outbox order: 3t sensed, 3t + 1 resync, 3t + 2
    # received at step t (then the flat index); -1 not queued
    team_seen: torch.Tensor  # [B, HW] bool: some robot has observed the cell
    mate_pos: torch.Tensor  # [B, N, N, 2] long: robot i's last received position of j
    mate_goal: torch.Tensor  # [B, N, N, 2] long: ... claim of j ((-1, -1) none)
    mate_fid: torch.Tensor  # [B, N, N] float: ... fidelity p of j
    mate_time: torch.Tensor  # [B, N, N] long: send step of that message, -1 none
    fidelity: torch.Tensor  # [B, N] float: the robots' own p, sent with the next message
    counts: torch.Tensor  # [B, 6] long: see COUNTS
    # message slots (torch backend: dense; numba: lists, see comm_kernels)
    slot_time: torch.Tensor  # [S, B] long send step, -1 empty
    slot_deliver: torch.Tensor  # [S, B, N, N] bool (sender, receiver)
    slot_pos: torch.Tensor  # [S, B, N, 2] long
    slot_goal: torch.Tensor  # [S, B, N, 2] long
    slot_fid: torch.Tensor  # [S, B, N] float
    slot_val: torch.Tensor  # [S, B, N, HW] int8 (torch) or [S, B, N * HW] int8 list (numba)
    slot_stamp: torch.Tensor  # [S, B, N, HW] int16, -1 not in the message (torch) / list
    slot_cell: torch.Tensor | None  # numba: [S, B, N * HW] int16 (int32 past 32767 cells) cells
    slot_len: torch.Tensor | None  # numba: [S, B, N] int32 list lengths: robot i's list is
    # entries [sum(len[:i]), sum(len[:i + 1])) of its world's
    queue: torch.Tensor | None  # numba: [B, N, HW] int16 / int32 outbox FIFO (ring) of cells
    qhead: torch.Tensor | None  # numba: [B, N] int32
    qlen: torch.Tensor | None  # numba: [B, N] int32


# columns of CommState.counts (per world, summed over the episode)
COUNTS = ("messages_sent", "messages_lost", "cells_sent", "redundant_cells", "own_new_cells",
          "conflicting_claims")  # fmt: skip


class CommChannel:
    """Per-robot maps of B worlds x N robots and the channel between the robots (see the module
    docstring). `reset(world)` after the world's reset sensing, `step(world, stepped)` after each
    `World.step`; views for the allocator (`allocator_views`) and executors (`robot_traversable`).
    """

    def __init__(self, cfg: CommConfig, world, seed: int, record: int = 0):
        self.cfg = cfg.validate()
        if not cfg.limited:
            raise ConfigError("CommChannel is for comm=limited (comm=ideal is the shared map)")
        if world.T > MAX_STEPS:
            raise ConfigError(f"comm=limited supports T_max <= {MAX_STEPS}, got {world.T}")
        dev = world.device
        backend = cfg.backend
        if backend == "auto":
            backend = "numba" if dev.type == "cpu" else "torch"
        if backend == "numba" and dev.type != "cpu":
            raise ConfigError("comm.backend=numba runs on the CPU only")
        self.backend, self.seed, self.device = backend, int(seed), dev
        self.B, self.N, self.H, self.W = world.B, world.N, world.H, world.W
        self.radius = world.cfg.sense_radius
        self.passable = world.cfg.stale_marks != "blocked"
        self.record = int(record)
        self.history: list[torch.Tensor] = []  # [k, N, H, W] int8 per step (record_robot_maps)
        self._scratch: dict = {}  # the numba kernel's work arrays
        self._planes: tuple | None = None  # robot_planes of the current step
        self.state = _empty_state(self.B, self.N, self.H * self.W, cfg.delay + 1, backend, dev)

    # ------------------------------------------------------------------ stepping
    def reset(self, world, mask: torch.Tensor | None = None) -> None:
        """Start the worlds where mask [B] is True (all when None) afresh at their current
        (t = 0) sensing: own windows, the team's start positions known to all (the deployment
        hand-shake), then the step-0 exchange."""
        if mask is None:
            self.state = _empty_state(self.B, self.N, self.H * self.W, self.cfg.delay + 1,
                                      self.backend, self.device)  # fmt: skip
            self.history = []
            stepped = torch.ones(self.B, dtype=torch.bool, device=self.device)
        else:
            stepped = mask.to(self.device)
            _clear_rows(self.state, stepped)
        st = self.state
        st.mate_pos[stepped] = world.robot_pos[stepped].unsqueeze(1).expand(-1, self.N, -1, -1)
        self._exchange(world, stepped)

    def step(self, world, stepped: torch.Tensor) -> None:
        """One channel step after `World.step`; stepped [B] bool: the worlds that advanced."""
        self._exchange(world, stepped.to(self.device))

    def _exchange(self, world, stepped: torch.Tensor) -> None:
        st, cfg = self.state, self.cfg
        keys = (self.seed, world.world_id, world.episode, world.t)
        hops = robot_hops(world, cfg.range) if cfg.range_metric == "hops" and cfg.range is not None else None
        if self.backend == "numba":
            from vorl_trl.env.comm_kernels import channel_step

            channel_step(st, world, stepped, cfg, self.radius, keys, self._scratch, hops)
        else:
            channel_step_torch(st, world, stepped, cfg, self.radius, keys, hops)
        self._planes = None
        if self.record:
            self.history.append(st.maps[: self.record].view(-1, self.N, self.H, self.W).clone())

    def set_fidelity(self, fidelity: torch.Tensor | None) -> None:
        """The robots' own p [B, N] of this step, sent with this step's messages."""
        if fidelity is not None:
            self.state.fidelity = fidelity.detach().to(self.device, torch.float32).clone()

    def count_conflicts(self, conflicts: torch.Tensor) -> None:
        """Add [B] conflicting claims (see `CommGoalProvider`)."""
        self.state.counts[:, COUNTS.index("conflicting_claims")] += conflicts.long()

    # ------------------------------------------------------------------ reading
    def robot_known(self) -> torch.Tensor:
        """[B, N, H, W] int8: each robot's map M^i_t (a view: do not modify)."""
        return self.state.maps.view(self.B, self.N, self.H, self.W)

    def robot_planes(self, world) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """([B, N, H, W] bool each, computed once per channel step): `free`, the cells robot i's
        planner and allocator may route through: its known-free cells, plus (unless
        `env.stale_marks=blocked`) the occupied marks of dynamic obstacles that it has no
        observation of at the current step (stamp < t); `now`, the marks it observed at t; and
        its frontiers."""
        if self._planes is not None:
            return self._planes
        st = self.state
        shape = (self.B, self.N, self.H, self.W)
        if self.backend == "numba":
            from vorl_trl.env.comm_kernels import planes_kernel

            free, now, front = (torch.empty(shape, dtype=torch.bool) for _ in range(3))
            planes_kernel(st.maps.view(shape).numpy(), st.stamp.view(shape).numpy(),
                          world.static.numpy(), world.t.numpy(), self.passable, free.numpy(),
                          now.numpy(), front.numpy())  # fmt: skip
        else:
            mark = (st.maps == OCCUPIED) & ~world.static.view(self.B, 1, -1)
            fresh = st.stamp >= world.t.view(-1, 1, 1)
            free = st.maps == FREE
            if self.passable:
                free = free | (mark & ~fresh)
            now = mark & fresh
            front = frontiers(st.maps.view(-1, self.H, self.W))
            free, now, front = free.view(shape), now.view(shape), front.view(shape)
        self._planes = (free, now, front)
        return self._planes

    def robot_traversable(self, world) -> torch.Tensor:
        """[B, N, H, W] bool: robot i's routable cells (see `robot_planes`)."""
        return self.robot_planes(world)[0]

    def allocator_views(self, world) -> RobotViews:
        """Robot i of world b's view as world b * N + i of a batch of B * N (see RobotViews)."""
        return RobotViews(self, world)

    def episode_metrics(self) -> dict[str, torch.Tensor]:
        """Per-world counts [B] (COUNTS) and `redundant_share` = redundant / own new cells."""
        c = self.state.counts
        out = {name: c[:, k].clone() for k, name in enumerate(COUNTS)}
        out["redundant_share"] = c[:, 3].double() / c[:, 4].clamp_min(1).double()
        return out


class RobotViews:
    """B * N world-like views for the allocators: view b * N + i is what robot i of world b
    knows: its map and frontiers, its own position and goal, the teammates' last received
    positions and claims (a claim older than `claim_ttl` steps dropped) and its own p with the
    teammates' received ones. Duck-typed on the `World` attributes the allocators read."""

    def __init__(self, channel: CommChannel, world):
        st, N = channel.state, channel.N
        B, H, W = channel.B, channel.H, channel.W
        self.world, self.channel = world, channel
        self.B, self.N, self.H, self.W, self.D = B * N, N, H, W, world.D
        self.cfg, self.device, self.backend = world.cfg, world.device, world.backend
        self.T = world.T
        rep = lambda x: x.repeat_interleave(N, 0)  # noqa: E731  [B, ...] -> [B * N, ...]
        self.t, self.done = rep(world.t), rep(world.done)
        self.world_id, self.episode = rep(world.world_id), rep(world.episode)
        self.known = st.maps.view(B * N, H, W)
        self.frontier = channel.robot_planes(world)[2].view(B * N, H, W)
        eye = torch.eye(N, dtype=torch.bool, device=world.device)  # [i, j]
        self.diagonal = eye.repeat(B, 1)  # [B * N, N]: robot i of view (b, i)
        own_pos = world.robot_pos.unsqueeze(1).expand(B, N, N, 2)
        self.robot_pos = torch.where(eye[None, ..., None], own_pos, st.mate_pos).reshape(B * N, N, 2)
        fresh = (st.mate_time >= 0) & (world.t.view(B, 1, 1) - st.mate_time <= channel.cfg.claim_ttl)
        mates = torch.where(fresh.unsqueeze(-1), st.mate_goal, -1)
        own_goal = world.goals.unsqueeze(1).expand(B, N, N, 2)
        self.goals = torch.where(eye[None, ..., None], own_goal, mates).reshape(B * N, N, 2)

    def traversable(self) -> torch.Tensor:
        """[B * N, H, W] bool: robot i's routable cells (CommChannel.robot_traversable)."""
        return self.channel.robot_traversable(self.world).view(self.B, self.H, self.W)

    def dyn_occ(self) -> torch.Tensor:
        """[B * N, H, W] bool: dynamic-obstacle marks robot i observed at this step."""
        return self.channel.robot_planes(self.world)[1].view(self.B, self.H, self.W)

    def fidelity(self, fidelity: torch.Tensor | None) -> torch.Tensor:
        """[B * N, N]: robot i's own p now, the teammates' last received p."""
        st, N = self.channel.state, self.N
        own = fidelity if fidelity is not None else torch.ones(self.B // N, N, device=self.device)
        eye = torch.eye(N, dtype=torch.bool, device=self.device)
        return torch.where(eye, own.unsqueeze(1).float(), st.mate_fid).reshape(self.B, N)

    def own(self, x: torch.Tensor) -> torch.Tensor:
        """[B * N, N, ...] -> [B, N, ...]: robot i's entry of view (b, i)."""
        return x[self.diagonal].view(self.B // self.N, self.N, *x.shape[2:])


# the value every per-world field starts from (see _empty_state); message contents need none:
# a slot is read only at the step after the one that wrote it in full (slot_time says which)
_START = {"maps": 0, "stamp": -1, "rank": -1, "team_seen": False, "mate_goal": -1,
          "mate_fid": 1.0, "mate_time": -1, "fidelity": 1.0, "counts": 0, "qhead": 0, "qlen": 0}
_SLOT_START = {"slot_time": -1, "slot_deliver": False, "slot_goal": -1, "slot_len": 0}


def _clear_rows(st: CommState, mask: torch.Tensor) -> None:
    """The worlds where mask [B] is True back to their start (mate_pos: by the caller), in
    place: no full-size allocation when a few worlds of a large batch restart. By the rows'
    indices (index_fill_): a boolean-mask assignment passes over the whole [B, N, HW] tensor
    (50 ms a reset at B = 1024, 40x40 / 4 robots, on the CPU)."""
    rows = mask.nonzero().view(-1)
    for start, dim in ((_START, 0), (_SLOT_START, 1)):
        for name, value in start.items():
            x = getattr(st, name)
            if x is not None:
                x.index_fill_(dim, rows.to(x.device), value)


def _empty_state(B: int, N: int, HW: int, S: int, backend: str, dev: torch.device) -> CommState:
    i16 = torch.int16
    lists = backend == "numba"
    cell_dtype = torch.int16 if HW <= torch.iinfo(torch.int16).max else torch.int32  # cell ids
    return CommState(
        maps=torch.zeros(B, N, HW, dtype=torch.int8, device=dev),
        stamp=torch.full((B, N, HW), -1, dtype=i16, device=dev),
        rank=torch.full((B, N, HW), -1, dtype=i16, device=dev),
        team_seen=torch.zeros(B, HW, dtype=torch.bool, device=dev),
        mate_pos=torch.zeros(B, N, N, 2, dtype=torch.long, device=dev),
        mate_goal=torch.full((B, N, N, 2), -1, dtype=torch.long, device=dev),
        mate_fid=torch.ones(B, N, N, device=dev),
        mate_time=torch.full((B, N, N), -1, dtype=torch.long, device=dev),
        fidelity=torch.ones(B, N, device=dev),
        counts=torch.zeros(B, len(COUNTS), dtype=torch.long, device=dev),
        slot_time=torch.full((S, B), -1, dtype=torch.long, device=dev),
        slot_deliver=torch.zeros(S, B, N, N, dtype=torch.bool, device=dev),
        slot_pos=torch.zeros(S, B, N, 2, dtype=torch.long, device=dev),
        slot_goal=torch.full((S, B, N, 2), -1, dtype=torch.long, device=dev),
        slot_fid=torch.ones(S, B, N, device=dev),
        # numba fills only the first sum(slot_len) entries of its lists: empty, not zeroed, memory
        slot_val=torch.empty(S, B, N * HW, dtype=torch.int8) if lists
        else torch.zeros(S, B, N, HW, dtype=torch.int8, device=dev),
        slot_stamp=torch.empty(S, B, N * HW, dtype=i16) if lists
        else torch.full((S, B, N, HW), -1, dtype=i16, device=dev),
        slot_cell=torch.empty(S, B, N * HW, dtype=cell_dtype) if lists else None,
        slot_len=torch.zeros(S, B, N, dtype=torch.int32) if lists else None,
        queue=torch.empty(B, N, HW, dtype=cell_dtype) if lists else None,
        qhead=torch.zeros(B, N, dtype=torch.int32) if lists else None,
        qlen=torch.zeros(B, N, dtype=torch.int32) if lists else None,
    )


# ---------------------------------------------------------------------- the tensor backend


def sense_own(st: CommState, world, stepped: torch.Tensor, radius: int, resync: int = 0) -> None:
    """Phase 1: each robot writes its window of the world's map (what it sees now), stamp t; a
    changed cell gets outbox rank 3t; counts redundant (new to the robot, known to the team
    before this step) and own new cells. On a resync step (t % resync == 0) every other known
    cell joins the outbox too, rank 3t + 1."""
    B, N, HW = st.maps.shape
    H, W = world.H, world.W
    idx, inside = window_cells(world.robot_pos, radius, H, W)  # [B, N*K]
    inside = inside & stepped.view(B, 1)
    win = torch.zeros(B, N, HW + 1, dtype=torch.bool, device=st.maps.device)
    win.scatter_(2, torch.where(inside, idx, HW).view(B, N, -1), True)
    win = win[..., :HW]  # [B, N, HW]
    truth = world.known.view(B, 1, HW)
    t = world.t.view(B, 1, 1)
    fresh = win & (st.maps == UNKNOWN)
    st.counts[:, 3] += (fresh & st.team_seen.unsqueeze(1)).flatten(1).sum(1)
    st.counts[:, 4] += fresh.flatten(1).sum(1)
    changed = win & (st.maps != truth)
    st.maps = torch.where(win, truth, st.maps)
    st.stamp = torch.where(win, t.to(st.stamp.dtype), st.stamp)
    st.rank = torch.where(changed & (st.rank < 0), (3 * t).to(st.rank.dtype), st.rank)
    st.team_seen |= win.any(1)
    if resync > 0:
        due = (stepped & (world.t % resync == 0)).view(B, 1, 1)
        again = due & (st.maps != UNKNOWN) & (st.rank < 0)
        st.rank = torch.where(again, (3 * t + 1).to(st.rank.dtype), st.rank)


def outbox(st: CommState, stepped: torch.Tensor, bandwidth: int | None) -> torch.Tensor:
    """Phase 2: [B, N, HW] bool cells each robot sends now (all queued ones, or the
    `bandwidth` of lowest rank, then flat index); they leave the outbox."""
    B, N, HW = st.maps.shape
    queued = (st.rank >= 0) & stepped.view(B, 1, 1)
    if bandwidth is None or bandwidth >= HW:
        sel = queued
    else:
        cell = torch.arange(HW, device=st.maps.device)
        big = torch.iinfo(torch.int64).max
        key = torch.where(queued, st.rank.long() * HW + cell, big)
        low, at = key.topk(bandwidth, dim=2, largest=False)  # [B, N, k]
        sel = torch.zeros_like(queued).scatter_(2, at, low < big)
    st.rank = torch.where(sel, -1, st.rank)
    return sel


def robot_hops(world, radius: int) -> torch.Tensor:
    """[B, N, N] int32: the BFS steps from robot i's cell to robot j's over the known-free
    cells of the world's (the team's) map when at most `radius`, else UNREACHABLE (a search
    bounded to the radius-window of each robot: `planning.bfs.local_distances`)."""
    from vorl_trl.planning.bfs import local_distances

    pos = world.robot_pos
    valid = torch.ones(pos.shape[:2], dtype=torch.bool, device=pos.device)
    return local_distances(world.known == FREE, pos, valid, pos, radius)


def links(robot_pos: torch.Tensor, stepped: torch.Tensor, cfg: CommConfig, keys,
          hops: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """Phase 3: (deliver [B, N, N] bool (sender, receiver), reach [B, N, N]: the pairs within
    range, directly or with relay over chains), no self pairs. hops [B, N, N]: the distances
    of range_metric=hops (`robot_hops`); None: Chebyshev."""
    B, N = robot_pos.shape[:2]
    dev = robot_pos.device
    eye = torch.eye(N, dtype=torch.bool, device=dev)
    near = ~eye.expand(B, N, N)
    if cfg.range is not None:
        if hops is None:
            gap = (robot_pos.unsqueeze(2) - robot_pos.unsqueeze(1)).abs().amax(-1)  # [B, N, N]
        else:
            gap = hops
        near = near & (gap <= cfg.range)
    near = near & stepped.view(B, 1, 1)
    seed, world, episode, t = keys
    i = torch.arange(N, device=dev)
    u = keyed_uniform(seed, world.view(B, 1, 1), episode.view(B, 1, 1), t.view(B, 1, 1),
                      i.view(1, N, 1), i.view(1, 1, N), LOSS_PURPOSE)  # fmt: skip
    ok = near & (u >= cfg.loss)
    if cfg.relay:
        ok, near = closure(ok) & ~eye, closure(near) & ~eye
    return ok, near


def closure(adj: torch.Tensor) -> torch.Tensor:
    """Transitive closure of adj [B, N, N] bool (paths of any length >= 1), by squaring."""
    N = adj.shape[1]
    reach = adj
    for _ in range(max(1, math.ceil(math.log2(max(N, 2))))):
        step = torch.bmm(reach.float(), reach.float()) > 0
        reach = reach | step
    return reach


def deliver(st: CommState, val, stamp, send_time, dlv, pos, goal, fid, t: torch.Tensor) -> None:
    """Phase 4: messages val/stamp [B, Ns, HW] (stamp -1: not included), sent at send_time [B]
    (-1: none) to dlv [B, Ns, Nr], reach the receivers: newer cells are taken, changed ones get
    outbox rank 3t + 2; the senders' position, claim and p are kept when newer."""
    B, N, HW = st.maps.shape
    dlv = dlv & (send_time >= 0).view(B, 1, 1)
    key = torch.where(stamp >= 0, stamp.int() * 4 + val.int(), -1)  # [B, Ns, HW]
    # the newest entry over the senders, receivers in chunks of bounded memory
    chunk = max(1, (1 << 26) // max(1, B * N * HW))
    best = torch.empty(B, N, HW, dtype=torch.int32, device=st.maps.device)
    for r0 in range(0, N, chunk):
        d = dlv[:, :, r0 : r0 + chunk]  # [B, Ns, R]
        cand = torch.where(d.unsqueeze(-1), key.unsqueeze(2), -1)  # [B, Ns, R, HW]
        best[:, r0 : r0 + chunk] = cand.amax(1)
    got = best >= 0
    bstamp = torch.where(got, best >> 2, -1)
    newer = bstamp > st.stamp.int()
    bval = (best & 3).to(torch.int8)
    changed = newer & (bval != st.maps)
    st.maps = torch.where(newer, bval, st.maps)
    st.stamp = torch.where(newer, bstamp.to(st.stamp.dtype), st.stamp)
    r = (3 * t + 2).view(B, 1, 1).to(st.rank.dtype)
    st.rank = torch.where(changed & (st.rank < 0), r, st.rank)
    heard = dlv.transpose(1, 2) & (send_time.view(B, 1, 1) > st.mate_time)  # [B, Nr, Ns]
    st.mate_pos = torch.where(heard.unsqueeze(-1), pos.unsqueeze(1), st.mate_pos)
    st.mate_goal = torch.where(heard.unsqueeze(-1), goal.unsqueeze(1), st.mate_goal)
    st.mate_fid = torch.where(heard, fid.unsqueeze(1), st.mate_fid)
    st.mate_time = torch.where(heard, send_time.view(B, 1, 1), st.mate_time)


def channel_step_torch(st: CommState, world, stepped: torch.Tensor, cfg: CommConfig, radius: int, keys,
                       hops: torch.Tensor | None = None) -> None:  # fmt: skip
    """Phases 1-4 of the module docstring on tensors (the reference and device backend); hops
    [B, N, N] the range distances of range_metric=hops."""
    B = st.maps.shape[0]
    t = world.t
    sense_own(st, world, stepped, radius, cfg.resync)
    sel = outbox(st, stepped, cfg.bandwidth)
    dlv, near = links(world.robot_pos, stepped, cfg, keys, hops)
    st.counts[:, 0] += near.flatten(1).sum(1)
    st.counts[:, 1] += (near & ~dlv).flatten(1).sum(1)
    st.counts[:, 2] += sel.flatten(1).sum(1)
    S = cfg.delay + 1
    b = torch.arange(B, device=st.maps.device)
    put = (t % S)[stepped]  # the slot of this step's messages
    wb = b[stepped]
    st.slot_time[put, wb] = t[stepped]
    st.slot_deliver[put, wb] = dlv[stepped]
    st.slot_pos[put, wb] = world.robot_pos[stepped]
    st.slot_goal[put, wb] = world.goals[stepped]
    st.slot_fid[put, wb] = st.fidelity[stepped]
    st.slot_val[put, wb] = torch.where(sel, st.maps, 0)[stepped]
    st.slot_stamp[put, wb] = torch.where(sel, st.stamp, -1)[stepped]
    # arrivals: the messages sent at t - delay
    got = (t - cfg.delay) % S
    sent = st.slot_time[got, b]
    send_time = torch.where(stepped & (sent == t - cfg.delay), sent, -1)
    deliver(st, st.slot_val[got, b], st.slot_stamp[got, b], send_time, st.slot_deliver[got, b],
            st.slot_pos[got, b], st.slot_goal[got, b], st.slot_fid[got, b], t)  # fmt: skip
