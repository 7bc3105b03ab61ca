"""The hybrid executor (paper Algorithm 1, docs/spec.md section 4) and the fixed-rule "Base"
executor.

Per step the rollout calls `fidelity(world)` (features z, gate p, online update, hysteresis),
hands p to the allocator, then `act(world)` (planner and reactive moves, the executed branch,
recovery), `World.step`, and `observe` (the step's outcome). The loop's memory is one
`HybridState` (algorithm.py); each phase below is a few calls of that module's pure functions.
"""

from __future__ import annotations

from pathlib import Path

import torch

from vorl_trl.env.rng import keyed_uniform
from vorl_trl.env.world import StepInfo, World
from vorl_trl.execution.algorithm import (
    HybridState,
    adapt,
    clear,
    escape_moves,
    executed_branch,
    hysteresis,
    initial_state,
    observe_outcome,
    push,
    recovery_trigger,
    reset_rows,
    window_sum,
)
from vorl_trl.execution.base import (
    PLANNER,
    REACTIVE,
    RECOVERY,
    ExecOutput,
    Executor,
)
from vorl_trl.execution.config import (  # noqa: F401 - re-exported
    RECOVERY_TRIGGERS,
    HybridExecutorConfig,
    RuleExecutorConfig,
)
from vorl_trl.execution.features import (
    NEEDS_POLICY,
    PAPER_FEATURES,
    dynamic_density,
    feature_matrix,
    gate_features,
    mate_proximity,
    plan_conflict,
)
from vorl_trl.execution.gate import GateConfig, feature_names, gate_probability, load_gate
from vorl_trl.planning.bfs import UNREACHABLE
from vorl_trl.planning.planner import (
    moves_from_distances,
    plan_distances,
    plan_step,
    yield_to_lower,
)

WARM_GATE = Path(__file__).resolve().parent.parent / "assets" / "gate_warm.pt"


def initial_gate(gate: GateConfig, names: tuple[str, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """(w0 [F], b0 []) of `gate`: frozen weights, cold zeros, or the warm checkpoint; b0 plus
    `gate.prior` (not for frozen weights)."""
    if gate.weights:
        if len(gate.weights) != len(names):
            raise ValueError(f"gate.weights needs {len(names)} values ({gate.features}), got {len(gate.weights)}")
        return torch.tensor(gate.weights, dtype=torch.float32), torch.tensor(float(gate.bias or 0.0))
    if gate.init == "cold":
        return torch.zeros(len(names)), torch.tensor(float(gate.prior))
    if gate.init == "warm":
        default = WARM_GATE if gate.features == "paper" else WARM_GATE.with_name(f"gate_warm_{gate.features}.pt")
        w, b, _ = load_gate(gate.checkpoint or default, names)
        return w, b + gate.prior
    raise ValueError(f"gate.init must be 'cold' or 'warm', got {gate.init!r}")


class HybridExecutor(Executor):
    """Fidelity-gated switch between the planner and a reactive executor, with recovery and
    online adaptation of the per-robot gate (w_i, b_i)."""

    gated = HybridExecutorConfig.gated  # takes the evaluator's `gate` group

    @classmethod
    def from_config(cls, option: HybridExecutorConfig, gate: GateConfig, seed: int = 0,
                    device: str | torch.device = "cpu", **_) -> HybridExecutor:  # fmt: skip
        from vorl_trl.execution.rl_executor import RlExecutor

        return cls(option, gate, RlExecutor(option.checkpoint, device), seed)

    def __init__(self, cfg: HybridExecutorConfig, gate: GateConfig, reactive: Executor, seed: int = 0):
        cfg.validate()
        if gate.labelling not in ("paper", "branch_aware", "comparative"):
            raise ValueError(f"gate.labelling must be paper, branch_aware or comparative, got {gate.labelling!r}")
        if not gate.tau_high > gate.tau_low:
            raise ValueError(f"gate.tau_high ({gate.tau_high}) must exceed gate.tau_low ({gate.tau_low})")
        if gate.window < 1 or gate.update_every < 1 or gate.dwell < 1:
            raise ValueError("gate.window, gate.update_every and gate.dwell must be at least 1")
        self.cfg, self.gate, self.reactive, self.seed = cfg, gate, reactive, int(seed)
        self.names = feature_names(gate)
        self.w0, self.b0 = initial_gate(gate, self.names)
        self.state: HybridState | None = None
        self._info: StepInfo | None = None  # the outcome of the last step, until `fidelity`
        self._z = self._p = self._y = self._labelled = None
        # what `fidelity` computed for the goals of its time, for `act` to reuse for the robots
        # whose goal the allocator kept: (goals [B, N, 2], planner distances [B, N, 5]) and
        # (goals, the stateless policy's actions [B, N]); the map does not change before `act`,
        # so the traversable cells [B, H, W] come along
        self._plan_seen: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self._rl_seen: tuple[torch.Tensor, torch.Tensor] | None = None

    # ------------------------------------------------------------------ state
    def reset(self, world: World, mask: torch.Tensor | None = None) -> None:
        fresh = initial_state(world.B, world.N, self.w0, self.b0, self.gate.window, world.device)
        self._plan_seen = self._rl_seen = None
        if mask is None or self.state is None or tuple(self.state.batch_size) != (world.B, world.N):
            self.state, self._info = fresh, None
        else:
            self.state = reset_rows(self.state, fresh, mask)
        self.reactive.reset(world, mask)

    def _ready(self, world: World) -> HybridState:
        if self.state is None or tuple(self.state.batch_size) != (world.B, world.N):
            self.reset(world)
        return self.state

    # ------------------------------------------------------------------ phase 1
    def fidelity(self, world: World) -> torch.Tensor:
        """Features, p_{i,t}, online update and hysteresis for the current state; [B, N]."""
        st, g = self._ready(world), self.gate
        free = world.traversable()  # [B, H, W]
        d5 = plan_distances(world, world.goals, self.cfg.avoid_robots, free=free)  # [B, N, 5]
        a_plan, ok, dist = moves_from_distances(d5)
        density = dynamic_density(world)
        if self._info is not None:
            st = observe_outcome(st, world, self._info, dist, ok, density)
            self._info = None
        z = self.features(world, st, a_plan, d5, density)
        p = gate_probability(z, st.w, st.b)  # eq:gate
        running = ~world.done.unsqueeze(1)
        due = (world.t % g.update_every == 0).unsqueeze(1) & running & (world.t >= g.window).unsqueeze(1)
        st, _, self._y, self._labelled = adapt(st, z, p, due, g)
        if g.explore > 0:
            u = keyed_uniform(self.seed, world.world_id.view(-1, 1), world.t.view(-1, 1),
                              torch.arange(world.N, device=world.device).view(1, -1), 11)  # fmt: skip
            start = due & (u < g.explore) & (st.explore_left == 0)
            st.explore_left = torch.where(start, g.window, st.explore_left)
        self.state = hysteresis(st, p, world.t, g)
        self._z, self._p = z, p
        self._plan_seen = (world.goals.clone(), d5, free)
        return p

    def features(self, world: World, st: HybridState, a_plan: torch.Tensor, d5: torch.Tensor,
                 density: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """z [B, N, F] in the order of the gate's feature set; d5 [B, N, 5] the planner's
        distances (`plan_distances`), a_plan [B, N] its moves."""
        g, W = self.gate, self.gate.window
        dist = d5[..., 0]
        ok = dist < UNREACHABLE
        paper = gate_features(world, dist, ok, st.since_dist >= W, g.interaction_radius, g.unknown_radius)
        extra: dict[str, torch.Tensor] = {}
        if any(n not in PAPER_FEATURES for n in self.names):
            R = world.cfg.sense_radius
            extra = {
                "dyn_density": density,
                "dyn_trend": density - window_sum(st.hist, "dens") / W,
                "since_path": st.since_path.clamp_max(W).float() / W,
                "mate_near": mate_proximity(world.robot_pos, R),
                "risk_recent": window_sum(st.hist, "risk").clamp_max(W) / W,
                "progress_recent": (window_sum(st.hist, "dist") / W).clamp(-1, 1),
                "plan_conflict": plan_conflict(world, a_plan),
            }
            if any(n in NEEDS_POLICY for n in self.names):
                a_rl, entropy = self._policy(world, advance=False)
                if getattr(self.reactive, "h", None) is None:  # no recurrent state to advance
                    self._rl_seen = (world.goals.clone(), a_rl)
                extra["agreement"] = (a_rl == a_plan).float()
                extra["policy_entropy"] = entropy
                extra["rl_progress"] = (d5.gather(-1, a_rl.unsqueeze(-1)).squeeze(-1) < dist).float()
        return feature_matrix(self.names, paper, extra)

    def _policy(self, world: World, advance: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """The reactive branch's actions [B, N] and normalised entropy [B, N] (zeros when the
        reactive executor is not a policy)."""
        decide = getattr(self.reactive, "decide", None)
        if decide is not None:
            return decide(world, advance=advance)
        actions = self.reactive.act(world).actions
        return actions, torch.zeros(actions.shape, device=actions.device)

    def _reactive_moves(self, world: World, needed: torch.Tensor,
                        seen: tuple[torch.Tensor, torch.Tensor] | None, a_plan: torch.Tensor,
                        ) -> torch.Tensor:  # fmt: skip
        """The policy's actions [B, N] wherever needed [B, N] (zeros elsewhere when none is):
        those `fidelity` computed when every needed robot still has the goal it had then (a
        robot's window reads its own goal only, and the whole batch ran, so they are the same
        numbers), else a new pass."""
        if not bool(needed.any()):
            return torch.zeros_like(a_plan)
        if seen is not None and seen[0].shape == world.goals.shape:
            moved = (world.goals != seen[0]).any(-1)
            if not bool((moved & needed).any()):
                return seen[1]
        return self._policy(world)[0]

    # ------------------------------------------------------------------ phase 2
    def act(self, world: World) -> ExecOutput:
        st, cfg, g = self._ready(world), self.cfg, self.gate
        if self._p is None or self._p.shape != (world.B, world.N):
            self.fidelity(world)
        # the goals may have been reassigned since `fidelity`: plan for the current ones (a
        # robot's search depends on its own goal only, so only those of new goals run again)
        plan_seen, self._plan_seen = self._plan_seen, None
        rl_seen, self._rl_seen = self._rl_seen, None
        if plan_seen is not None and plan_seen[0].shape == world.goals.shape:
            moved = (world.goals != plan_seen[0]).any(-1)  # [B, N]: goal reassigned since
            d5 = plan_seen[1]
            if bool(moved.any()):
                fresh = plan_distances(world, world.goals, cfg.avoid_robots, want=moved,
                                       free=plan_seen[2])  # fmt: skip
                d5 = torch.where(moved.unsqueeze(-1), fresh, d5)
            a_plan, ok, dist = moves_from_distances(d5)
        else:
            a_plan, ok, dist = plan_step(world, world.goals, cfg.avoid_robots)
        exploring = st.explore_left > 0
        planner = executed_branch(st.s, ok, exploring, cfg.no_path, cfg.switch)
        running = ~world.done.unsqueeze(1)
        fire = torch.zeros_like(planner)
        if cfg.recovery:
            has_goal = world.goals[..., 0] >= 0
            fire = recovery_trigger(st, ok, has_goal, running, tuple(cfg.recovery_on), g.window,
                                    g.dwell, cfg.oscillation_switches, cfg.oscillation_from)  # fmt: skip
        st.recovery_left = torch.where(fire, cfg.recovery_steps, st.recovery_left)
        on = st.recovery_left > 0
        reactive_needed = ~planner | (on & (cfg.recovery_mode == "reactive"))
        a_rl = self._reactive_moves(world, reactive_needed, rl_seen, a_plan)
        actions = torch.where(planner, a_plan, a_rl)
        if cfg.priority:
            actions = torch.where(planner, yield_to_lower(world.robot_pos, actions, world.W), actions)
        branch = torch.where(planner, PLANNER, REACTIVE).to(torch.int8)

        if bool(on.any()):
            if cfg.recovery_mode == "manoeuvre":
                escape, yields = escape_moves(world, on, self.seed)
                on = on & yields
                actions = torch.where(on, escape, actions)
            branch = torch.where(on, RECOVERY, branch).to(torch.int8)
        st.recoveries += fire.long()
        for name in ("since_any", "since_dist", "since_path"):
            setattr(st, name, getattr(st, name).masked_fill(fire, 0))
        clear(st.hist, fire, ("flip", "branch_flip"))  # the flips that led here
        push(st.hist, world.t, "plan", planner)
        push(st.hist, world.t, "branch_flip", planner != st.executed)
        st.executed = planner
        st.recovery_left = (st.recovery_left - 1).clamp_min(0)
        st.explore_left = (st.explore_left - 1).clamp_min(0)
        st.prev_dist, st.prev_goal = dist, world.goals.clone()
        return ExecOutput(actions, branch, self._p, features=self._z, label=self._y,
                          labelled=self._labelled)  # fmt: skip

    def observe(self, world: World, out: ExecOutput, info: StepInfo) -> None:
        self._info = info
        self._p = self._plan_seen = self._rl_seen = None
        self.reactive.observe(world, out, info)

    @property
    def recoveries(self) -> torch.Tensor:
        """[B, N] recovery activations so far."""
        return self.state.recoveries


class RuleExecutor(HybridExecutor):
    """The fixed rule of the ablation: planner, reactive when the planner has no path; no
    hysteresis, no recovery. Its p (warm gate, static) only feeds the allocator."""

    gated = RuleExecutorConfig.gated

    @classmethod
    def from_config(cls, option: RuleExecutorConfig, device: str | torch.device = "cpu",
                    seed: int = 0, **_) -> RuleExecutor:  # fmt: skip
        from vorl_trl.execution.rl_executor import RlExecutor

        return cls(option, RlExecutor(option.checkpoint, device), seed)

    def __init__(self, cfg: RuleExecutorConfig, reactive: Executor, seed: int = 0):
        hybrid = HybridExecutorConfig(name="rule", avoid_robots=cfg.avoid_robots, recovery=False,
                                      switch="rule", priority=False, checkpoint=cfg.checkpoint)  # fmt: skip
        gate = GateConfig(name="warm_static", init="warm" if cfg.fidelity else "cold", online=False,
                          checkpoint=cfg.gate_checkpoint, features=cfg.features)  # fmt: skip
        super().__init__(hybrid, gate, reactive, seed)
        self.rule = cfg

    def fidelity(self, world: World) -> torch.Tensor | None:
        p = super().fidelity(world)
        return p if self.rule.fidelity else None
