"""`executor=icbs`: windowed, online ICBS (Boyarski et al., IJCAI 2015) as a Table I baseline.

Centralised: one solver sees every robot of a world, its goal and the shared map M_t (the
learned executors see only their local observation). At a replanning point it plans from the
robots' cells to their current goals g_{i,t} (the allocator's, docs/spec.md section 6) over M_t:
occupied cells (static obstacles, and dynamic obstacles where they were seen, so those seen now) are
blocked, except stale dynamic-obstacle marks (no robot sees the cell now) when `env.stale_marks`
reads them as passable, as the planner and the allocator do (this executor's `auto` reading);
unknown cells are passable unless `unknown_passable=false`. Dynamic obstacles are not predicted
(their cells one step ahead stay open). The plan covers a window of `window` steps (RHCR-style
windowed cost, `icbs_kernels`); the robots execute it and the world is replanned every
`replan_every` steps, or at once when a goal changes, a robot is off its planned cell (a blocked
move or a collision), or the next planned cell of some robot is occupied now.

A search that runs out of its budgets (`max_expansions`, `max_nodes`) or of its wall-clock
limit (`time_limit_ms`, off by default) is counted in `stats` and the world runs the project's
planner (`executor=astar`'s move, lower index first) for that step, with branch PLANNER (a
CBS node short of the goal is not conflict-free, so there is no "best plan so far" to run); the
ICBS moves carry branch REACTIVE (code 0, "not the planner"), so the results' pi_plan of an ICBS
row is the share of robot-steps that fell back to the planner. Per episode, `episode_metrics`
gives the calls, the budget fallbacks and the timeouts (metrics.json: `icbs_calls`,
`icbs_budget_fallbacks`, `icbs_timeouts`).

The time limit is off by default: a wall-clock limit makes a run depend on the machine and its
load (on the shared 2-core machine a call's time varies several-fold), while the deterministic
budgets already bound every call and keep runs reproducible.
"""

from __future__ import annotations

import numpy as np
import torch

from vorl_trl.env.dynamics import FREE, OCCUPIED
from vorl_trl.env.world import World
from vorl_trl.execution.base import PLANNER, REACTIVE, ExecOutput, Executor
from vorl_trl.execution.config import IcbsExecutorConfig  # noqa: F401 - re-exported
from vorl_trl.execution.icbs_kernels import SOLVED, TIMEOUT, solve_worlds
from vorl_trl.planning.planner import plan_step, yield_to_lower

SEARCH = REACTIVE  # branch code of a move taken from the executor's own search (not the planner)


class IcbsExecutor(Executor):
    """Windowed ICBS per world (compiled, worlds solved in parallel); planner fallback."""

    @classmethod
    def from_config(cls, option: IcbsExecutorConfig, **_) -> IcbsExecutor:
        return cls(option)

    def __init__(self, cfg: IcbsExecutorConfig | None = None):
        self.cfg = (cfg or IcbsExecutorConfig()).validate()
        self._shape: tuple[int, int] | None = None
        self.stats = {"calls": 0, "solved": 0, "fallbacks": 0, "timeouts": 0, "expansions": 0,
                      "nodes": 0, "merges": 0}  # fmt: skip

    def reset(self, world: World, mask: torch.Tensor | None = None) -> None:
        B, N, w = world.B, world.N, self.cfg.window
        if self._shape != (B, N) or mask is None:
            self._shape = (B, N)
            self.plan = np.zeros((B, N, w + 1), dtype=np.int64)  # planned flat cells, t0..t0+w
            self.plan_t = np.full(B, -1, dtype=np.int64)  # world t when planned, -1: none
            self.plan_goals = np.full((B, N), -2, dtype=np.int64)
            self.counts = np.zeros((3, B), dtype=np.int64)  # per world: calls, budget outs, timeouts
            return
        m = mask.cpu().numpy()
        self.plan_t[m] = -1
        self.counts[:, m] = 0

    def episode_metrics(self) -> dict[str, np.ndarray]:
        """Per world [B] since its last reset: ICBS calls, calls that ran out of a budget and
        calls that ran out of time (both then took the planner fallback)."""
        keys = ("icbs_calls", "icbs_budget_fallbacks", "icbs_timeouts")
        return {key: self.counts[i].copy() for i, key in enumerate(keys)}

    def _due(self, world: World, pos: np.ndarray, goals: np.ndarray, blocked: np.ndarray):
        """[B] bool: worlds to replan now."""
        t = world.t.cpu().numpy()
        k = t - self.plan_t
        live = ~world.done.cpu().numpy()
        due = (self.plan_t < 0) | (k >= self.cfg.replan_every) | (k >= self.cfg.window)
        due |= (goals != self.plan_goals).any(1)
        kk = np.clip(k, 0, self.cfg.window - 1)
        rows = np.arange(world.B)
        here = self.plan[rows, :, kk]  # [B, N]
        nxt = self.plan[rows, :, kk + 1]
        due |= (here != pos).any(1)
        due |= np.take_along_axis(blocked, nxt, 1).any(1)
        return due & live

    def act(self, world: World) -> ExecOutput:
        if self._shape != (world.B, world.N):
            self.reset(world)
        B, N, H, W = world.B, world.N, world.H, world.W
        known = world.known.cpu().numpy().reshape(B, H * W)
        blocked = known == OCCUPIED if self.cfg.unknown_passable else known != FREE
        if world.cfg.stale_marks != "blocked":  # as the planner and the allocator read them
            blocked &= ~world.stale_marks().cpu().numpy().reshape(B, H * W)
        pos_rc = world.robot_pos.cpu().numpy()
        pos = pos_rc[..., 0] * W + pos_rc[..., 1]  # [B, N] flat
        g_rc = world.goals.cpu().numpy()
        goals = np.where(g_rc[..., 0] >= 0, g_rc[..., 0] * W + g_rc[..., 1], -1)  # [B, N]
        due = self._due(world, pos, goals, blocked)
        fallback = np.zeros(B, dtype=bool)
        idx = np.flatnonzero(due)
        if idx.size:
            passable = ~blocked[idx]
            np.put_along_axis(passable, pos[idx], True, 1)  # a robot's own cell is passable
            passable = passable.astype(np.uint8)
            w = self.cfg.window
            paths = np.zeros((idx.size, N, w + 1), dtype=np.int32)
            stats = np.zeros((idx.size, 4), dtype=np.int64)
            c = self.cfg
            solve_worlds(
                np.ascontiguousarray(passable), np.ascontiguousarray(pos[idx]),
                np.ascontiguousarray(goals[idx]), H, W, w, c.merge_bound, c.max_meta,
                c.max_nodes, c.max_expansions, c.time_limit_ns, paths, stats,
            )  # fmt: skip
            ok = stats[:, 0] == SOLVED
            late = stats[:, 0] == TIMEOUT
            self.counts[0, idx] += 1
            self.counts[1, idx[~ok & ~late]] += 1
            self.counts[2, idx[late]] += 1
            t = world.t.cpu().numpy()
            self.plan[idx[ok]] = paths[ok]
            self.plan_t[idx[ok]] = t[idx[ok]]
            self.plan_goals[idx[ok]] = goals[idx[ok]]
            self.plan_t[idx[~ok]] = -1
            fallback[idx[~ok]] = True
            self.stats["calls"] += int(idx.size)
            self.stats["solved"] += int(ok.sum())
            self.stats["fallbacks"] += int((~ok).sum())
            self.stats["timeouts"] += int(late.sum())
            self.stats["expansions"] += int(stats[:, 1].sum())
            self.stats["nodes"] += int(stats[:, 2].sum())
            self.stats["merges"] += int(stats[:, 3].sum())
        fallback &= ~world.done.cpu().numpy()
        t = world.t.cpu().numpy()
        k = np.clip(t - self.plan_t, 0, self.cfg.window - 1)
        rows = np.arange(B)
        nxt = self.plan[rows, :, k + 1]  # [B, N] flat
        dr = nxt // W - pos_rc[..., 0]
        dc = nxt % W - pos_rc[..., 1]
        act = np.select([dr == -1, dr == 1, dc == -1, dc == 1], [1, 2, 3, 4], 0)
        act[self.plan_t < 0] = 0
        actions = torch.as_tensor(act, dtype=torch.long, device=world.device)
        branch = torch.full((B, N), SEARCH, dtype=torch.int8, device=world.device)
        if fallback.any():
            fb = torch.as_tensor(fallback, device=world.device)
            p_act, _, _ = plan_step(world, world.goals)
            p_act = yield_to_lower(world.robot_pos, p_act, W)
            actions = torch.where(fb.unsqueeze(1), p_act, actions)
            branch = torch.where(fb.unsqueeze(1), PLANNER, branch).to(torch.int8)
        # the feasibility filter S_{i,t}: a masked action is never sent
        mask = world.action_mask()
        actions = torch.where(mask.gather(2, actions.unsqueeze(2)).squeeze(2), actions, 0)
        return ExecOutput(actions, branch)
