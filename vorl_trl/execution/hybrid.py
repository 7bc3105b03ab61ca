"""The hybrid executor (paper Algorithm 1, SPEC section 4) and the fixed-rule "Base" executor.

Per step the rollout calls `fidelity(world)` (features z, gate p, hysteresis), then lets the
allocator reassign goals with p, then `act(world)` (planner and reactive actions, branch choice,
recovery override), then `World.step`, then `observe` (the step's outcome, for the history).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from vorl_trl.env.dynamics import ACTION_DELTAS
from vorl_trl.env.rng import keyed_uniform
from vorl_trl.env.world import StepInfo, World
from vorl_trl.execution.features import gate_features
from vorl_trl.execution.gate import (
    GateConfig,
    gate_probability,
    hysteresis_counters,
    load_gate,
    online_update,
    pseudo_label,
    surrogate_score,
    switch_state,
)
from vorl_trl.planning.astar import plan_step
from vorl_trl.planning.distance import UNREACHABLE
from vorl_trl.planning.executor import (
    PLANNER,
    REACTIVE,
    RECOVERY,
    ExecOutput,
    Executor,
    register_executor,
)

WARM_GATE = Path(__file__).resolve().parent.parent / "assets" / "gate_warm.pt"


@dataclass
class HybridExecutorConfig:
    """`executor=hybrid`. Recovery constants are ours: the paper names the triggers only."""

    name: str = "hybrid"
    avoid_robots: bool = False  # planner.avoid_robots
    recovery: bool = True  # the recovery override
    recovery_steps: int = 3  # length of the symmetry-breaking manoeuvre
    oscillation_switches: int = 3  # switches within W steps that trigger recovery
    no_path: str = "reactive"  # reactive: Algorithm 1 (s <- 0) | stay: the planner's safe no-op
    switch: str = "gate"  # gate: hysteresis on p | rule: planner when it has a path (executor=rule)
    checkpoint: str | None = None  # reactive policy; None = the shipped one


class _Ring:
    """Per-robot sliding windows of the last W steps: [B, N, W]."""

    def __init__(self, B: int, N: int, W: int, device: torch.device, dtype=torch.float32):
        self.buf = torch.zeros(B, N, W, dtype=dtype, device=device)

    def push(self, t: torch.Tensor, value: torch.Tensor) -> None:
        slot = (t % self.buf.shape[-1]).view(-1, 1, 1).expand(-1, self.buf.shape[1], 1)
        self.buf.scatter_(2, slot, value.to(self.buf.dtype).unsqueeze(-1))

    def sum(self) -> torch.Tensor:
        return self.buf.sum(-1)

    def clear(self, mask: torch.Tensor) -> None:
        self.buf.masked_fill_(mask.unsqueeze(-1), 0)


@register_executor
class HybridExecutor(Executor):
    """Fidelity-gated switch between the planner and a reactive executor, with recovery and
    online adaptation of the per-robot gate (w_i, b_i)."""

    name = "hybrid"
    gated = True  # takes the evaluator's `gate` group

    @classmethod
    def from_config(cls, option: HybridExecutorConfig, gate: GateConfig, seed: int = 0,
                    device: str | torch.device = "cpu", **_) -> HybridExecutor:
        from vorl_trl.execution.rl_executor import RlExecutor

        return cls(option, gate, RlExecutor(option.checkpoint, device), seed)

    def __init__(self, cfg: HybridExecutorConfig, gate: GateConfig, reactive: Executor, seed: int = 0):
        if cfg.switch not in ("gate", "rule"):
            raise ValueError(f"executor.switch must be 'gate' or 'rule', got {cfg.switch!r}")
        if cfg.no_path not in ("reactive", "stay"):
            raise ValueError(f"executor.no_path must be 'reactive' or 'stay', got {cfg.no_path!r}")
        if gate.labelling not in ("paper", "branch_aware"):
            raise ValueError(f"gate.labelling must be 'paper' or 'branch_aware', got {gate.labelling!r}")
        if not gate.tau_high > gate.tau_low:
            raise ValueError(f"gate.tau_high ({gate.tau_high}) must exceed gate.tau_low ({gate.tau_low})")
        self.cfg, self.gate, self.reactive, self.seed = cfg, gate, reactive, int(seed)
        self.w0, self.b0 = self._initial_gate(gate)
        self._world_id: int | None = None
        # (z, y) pairs with |Q| >= m at every update step, when a list is set (gate warm start)
        self.collect: list[tuple[torch.Tensor, torch.Tensor]] | None = None

    @staticmethod
    def _initial_gate(gate: GateConfig) -> tuple[torch.Tensor, torch.Tensor]:
        if gate.weights:
            if len(gate.weights) != 8:
                raise ValueError(f"gate.weights needs 8 values, got {len(gate.weights)}")
            return torch.tensor(gate.weights, dtype=torch.float32), torch.tensor(float(gate.bias or 0.0))
        if gate.init == "cold":
            return torch.zeros(8), torch.tensor(0.0)
        if gate.init == "warm":
            w, b, _ = load_gate(gate.checkpoint or WARM_GATE)
            return w, b
        raise ValueError(f"gate.init must be 'cold' or 'warm', got {gate.init!r}")

    # ------------------------------------------------------------------ state
    def reset(self, world: World, mask: torch.Tensor | None = None) -> None:
        B, N, dev = world.B, world.N, world.device
        if self._world_id != id(world):  # a new batch: allocate
            self._world_id = id(world)
            Wn = self.gate.window
            self.w = self.w0.to(dev).expand(B, N, 8).clone()
            self.b = self.b0.to(dev).expand(B, N).clone()
            z = lambda dtype=torch.long: torch.zeros(B, N, dtype=dtype, device=dev)  # noqa: E731
            self.c_high, self.c_low = z(), z()
            self.s = torch.ones(B, N, dtype=torch.bool, device=dev)  # s starts at 1 (planner)
            self._s_prev = self.s.clone()
            self.since_dist, self.since_any, self.infeasible, self.recovery_left = z(), z(), z(), z()
            self.prev_dist = torch.full((B, N), UNREACHABLE, dtype=torch.int32, device=dev)
            self.prev_goal = torch.full((B, N, 2), -1, dtype=torch.long, device=dev)
            self.rings = {k: _Ring(B, N, Wn, dev) for k in ("cov", "dist", "risk", "stall", "plan", "switch")}
            self.recoveries = z()
            self._info: StepInfo | None = None
            self._plan_t = torch.full((B,), -1, dtype=torch.long, device=dev)
            self.reactive.reset(world, mask)
            return
        mask = torch.ones(B, dtype=torch.bool, device=dev) if mask is None else mask
        m = mask.unsqueeze(1).expand(B, N)
        self.w[m] = self.w0.to(dev)
        self.b[m] = self.b0.to(dev)
        for name in ("c_high", "c_low", "since_dist", "since_any", "infeasible", "recovery_left", "recoveries"):
            getattr(self, name).masked_fill_(m, 0)
        self.s.masked_fill_(m, True)
        self._s_prev.masked_fill_(m, True)
        self.prev_dist.masked_fill_(m, UNREACHABLE)
        self.prev_goal[m] = -1
        for ring in self.rings.values():
            ring.clear(m)
        self.reactive.reset(world, mask)

    # ------------------------------------------------------------------ phase 1
    def fidelity(self, world: World) -> torch.Tensor:
        """Features, p_{i,t}, online update and hysteresis for the current state; [B, N]."""
        if self._world_id != id(world):
            self.reset(world)
        g = self.gate
        active = ~world.done.unsqueeze(1)
        a_plan, ok, dist = plan_step(world, world.goals, self.cfg.avoid_robots)
        if self._info is not None:  # the outcome of the step just taken
            info = self._info
            same_goal = (world.goals == self.prev_goal).all(-1)
            both = same_goal & (dist < UNREACHABLE) & (self.prev_dist < UNREACHABLE)
            progress = torch.where(both, self.prev_dist - dist, 0).float()
            closer = progress > 0
            new_cov = info.new_cells > 0
            t = world.t - 1
            self.rings["cov"].push(t, info.new_cells)
            self.rings["dist"].push(t, progress)
            self.rings["risk"].push(t, info.collision.float() + info.blocked.float())
            self.rings["stall"].push(t, ~(closer | new_cov))
            self.since_dist = torch.where(closer | ~same_goal, 0, self.since_dist + 1)
            self.since_any = torch.where(closer | new_cov, 0, self.since_any + 1)
        stuck = self.since_dist >= g.window
        z = gate_features(world, dist, ok, stuck, g.interaction_radius, g.unknown_radius)
        p = gate_probability(z, self.w, self.b)
        if (g.online or self.collect is not None) and self._info is not None:
            due = (world.t % g.update_every == 0).unsqueeze(1) & active & (world.t >= g.window).unsqueeze(1)
            r = self.rings
            q = surrogate_score(r["cov"].sum(), r["dist"].sum(), r["risk"].sum(), r["stall"].sum(), g)
            share = r["plan"].sum() / g.window
            y = pseudo_label(q, share, branch_aware=g.labelling == "branch_aware")
            if self.collect is not None:
                keep = due & (q.abs() >= g.margin)
                self.collect.append((z[keep].cpu(), y[keep].cpu()))
            if g.online:
                w, b = online_update(self.w, self.b, z, p, y, q, g.lr, g.l2, g.margin)
                self.w = torch.where(due.unsqueeze(-1), w, self.w)
                self.b = torch.where(due, b, self.b)
        self.c_high, self.c_low = hysteresis_counters(p, self.c_high, self.c_low, g.tau_high, g.tau_low)
        self.s = switch_state(self.s, self.c_high, self.c_low, g.dwell)
        self._plan = (a_plan, ok, dist, world.goals.clone())
        self._plan_t = world.t.clone()
        self.p = p
        return p

    # ------------------------------------------------------------------ phase 2
    def act(self, world: World) -> ExecOutput:
        if self._world_id != id(world) or not torch.equal(self._plan_t, world.t):
            self.fidelity(world)
        a_plan, ok, dist, goals = self._plan
        if not torch.equal(goals, world.goals):  # reassigned after the estimate: replan
            a_plan, ok, dist = plan_step(world, world.goals, self.cfg.avoid_robots)
        has_goal = world.goals[..., 0] >= 0
        # Algorithm 1: no path -> s <- 0 for this step's choice; the hysteresis state carries on
        # (a lasting reset would leave a cold gate, p = 0.5 between the thresholds, reactive
        # for good after one blocked step).
        if self.cfg.switch == "rule":
            s = ok
        else:
            s = self.s & ok if self.cfg.no_path == "reactive" else self.s
        if bool((~s).any()):
            a_rl = self.reactive.act(world).actions
        else:
            a_rl = torch.zeros_like(a_plan)
        actions = torch.where(s, a_plan, a_rl)
        branch = torch.where(s, PLANNER, REACTIVE).to(torch.int8)
        t = world.t
        switched = s != self._s_prev
        self._s_prev = s.clone()
        self.rings["switch"].push(t, switched)
        self.rings["plan"].push(t, s)
        self.infeasible = torch.where(has_goal & ~ok, self.infeasible + 1, 0)

        if self.cfg.recovery:
            g = self.gate
            trigger = (
                (self.infeasible >= g.dwell)
                | (self.since_any >= g.window)
                | (self.rings["switch"].sum() >= self.cfg.oscillation_switches)
            ) & (self.recovery_left == 0) & ~world.done.unsqueeze(1)
            self.recovery_left = torch.where(trigger, self.cfg.recovery_steps, self.recovery_left)
            self.recoveries += trigger.long()
            for name in ("since_any", "since_dist", "infeasible"):
                setattr(self, name, getattr(self, name).masked_fill(trigger, 0))
            self.rings["switch"].clear(trigger)
            on = self.recovery_left > 0
            if bool(on.any()):
                escape, yields = self._manoeuvre(world, on)
                on = on & yields
                actions = torch.where(on, escape, actions)
                branch = torch.where(on, RECOVERY, branch).to(torch.int8)
            self.recovery_left = (self.recovery_left - 1).clamp_min(0)
        self.prev_dist = dist
        self.prev_goal = world.goals.clone()
        return ExecOutput(actions, branch, self.p)

    def observe(self, world: World, out: ExecOutput, info: StepInfo) -> None:
        self._info = info
        self.reactive.observe(world, out, info)

    def _manoeuvre(self, world: World, on: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Symmetry breaking: a feasible move away from the nearest teammate within R_s, else from
        the nearest dynamic obstacle in view, else a keyed random feasible move. Of two robots
        in recovery next to each other the lower index keeps priority (it does not yield).

        Returns (actions [B, N], yields [B, N] bool: the robot runs the manoeuvre)."""
        B, N, R = world.B, world.N, world.cfg.sense_radius
        pos = world.robot_pos
        eye = torch.eye(N, dtype=torch.bool, device=world.device)
        cheb = (pos.unsqueeze(2) - pos.unsqueeze(1)).abs().amax(-1)  # [B, N, N]
        manh = (pos.unsqueeze(2) - pos.unsqueeze(1)).abs().sum(-1)
        near = (cheb <= R) & ~eye
        big = 10 * (world.H + world.W)
        mate = torch.where(near, manh, big).argmin(-1)  # [B, N]
        has_mate = near.any(-1)
        rep = pos.gather(1, mate.unsqueeze(-1).expand(B, N, 2))
        if world.D > 0:
            dp = world.dyn_pos
            dcheb = (pos.unsqueeze(2) - dp.unsqueeze(1)).abs().amax(-1)  # [B, N, D]
            dman = (pos.unsqueeze(2) - dp.unsqueeze(1)).abs().sum(-1)
            seen = dcheb <= R
            obst = torch.where(seen, dman, big).argmin(-1)
            orep = dp.gather(1, obst.unsqueeze(-1).expand(B, N, 2))
            rep = torch.where(has_mate.unsqueeze(-1), rep, orep)
            has_rep = has_mate | seen.any(-1)
        else:
            has_rep = has_mate
        mask = world.action_mask()
        cand = pos.unsqueeze(2) + ACTION_DELTAS.to(world.device)[1:]  # [B, N, 4, 2]
        score = (cand - rep.unsqueeze(2)).abs().sum(-1).float()  # [B, N, 4]
        key = keyed_uniform(self.seed, world.world_id.view(B, 1, 1), world.t.view(B, 1, 1),
                            torch.arange(N, device=world.device).view(1, N, 1),
                            torch.arange(4, device=world.device).view(1, 1, 4), 7)
        score = torch.where(has_rep.unsqueeze(-1), score + 0.01 * key, key)
        score = torch.where(mask[..., 1:], score, -1.0)
        best = score.argmax(-1) + 1
        actions = torch.where(mask[..., 1:].any(-1), best, 0)
        # lower index keeps priority: it does not yield to a higher-index robot in recovery
        both = near & on.unsqueeze(1) & on.unsqueeze(2)
        higher = torch.arange(N, device=world.device).view(1, 1, N) > torch.arange(N, device=world.device).view(1, N, 1)
        keeps = (both & higher).any(-1) & ~(both & ~higher & ~eye).any(-1)
        return actions, ~keeps


@dataclass
class RuleExecutorConfig:
    """`executor=rule`: planner, reactive policy when the planner has no path ("Base"). With
    `fidelity`, it still estimates p_{i,t} with the warm gate (static) and hands it to the
    allocator, without using it to switch: the ablation's CA (coupled allocator, fixed rule)."""

    name: str = "rule"
    avoid_robots: bool = False
    checkpoint: str | None = None  # reactive policy; None = the shipped one
    fidelity: bool = True  # report the warm gate's p to the allocator
    gate_checkpoint: str | None = None  # None = the shipped warm gate


@register_executor
class RuleExecutor(HybridExecutor):
    """The fixed rule of the ablation: planner, reactive when the planner has no path; no
    hysteresis, no recovery. Its p (warm gate, static) only feeds the allocator."""

    name = "rule"
    gated = False

    @classmethod
    def from_config(cls, option: RuleExecutorConfig, device: str | torch.device = "cpu",
                    seed: int = 0, **_) -> RuleExecutor:
        from vorl_trl.execution.rl_executor import RlExecutor

        return cls(option, RlExecutor(option.checkpoint, device), seed)

    def __init__(self, cfg: RuleExecutorConfig, reactive: Executor, seed: int = 0):
        hybrid = HybridExecutorConfig(name="rule", avoid_robots=cfg.avoid_robots, recovery=False,
                                      switch="rule", checkpoint=cfg.checkpoint)
        gate = GateConfig(name="warm_static", init="warm" if cfg.fidelity else "cold", online=False,
                          checkpoint=cfg.gate_checkpoint)
        super().__init__(hybrid, gate, reactive, seed)
        self.rule = cfg

    def fidelity(self, world: World) -> torch.Tensor | None:
        p = super().fidelity(world)
        return p if self.rule.fidelity else None
