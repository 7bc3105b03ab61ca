"""The config dataclasses of the execution layer: the `executor`, `gate` and `policy` groups
(registries `EXECUTORS`, `GATES`, `POLICIES`), the gate's feature names and the DHC network's
config. Torch-free: the commands compose and validate their configs before they import torch;
each `associated_class()` imports its class when asked."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar

from vorl_trl.env.config import SPEC_CHANNELS
from vorl_trl.errors import ConfigError
from vorl_trl.registry import Registry, load_class

# ------------------------------ the executor group (executors: base.py, astar.py, hybrid.py, ...)
EXECUTORS = Registry("executor")


@EXECUTORS.register
@dataclass
class RandomExecutorConfig:
    """`executor=random`: uniform over the feasible actions S_{i,t}."""

    name: str = "random"

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.base.RandomExecutor")


# ------------------------------------------------------------------------------- astar (astar.py)
@EXECUTORS.register
@dataclass
class AstarExecutorConfig:
    """`executor=astar`: the planner alone."""

    name: str = "astar"
    avoid_robots: bool = (
        False  # block teammates within R_s of the robot (SPEC planner.avoid_robots)
    )
    priority: bool = True  # a robot aiming at the cell a lower-index teammate aims at waits

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.astar.AstarExecutor")


# -------------------------------------------------------------------- hybrid and rule (hybrid.py)
RECOVERY_TRIGGERS = ("infeasible", "stall", "oscillation")


@EXECUTORS.register
@dataclass
class HybridExecutorConfig:
    """`executor=hybrid`. Recovery constants are ours: the paper names the triggers only.

    A robot whose planner has no path runs the reactive branch for the step (`no_path:
    reactive`, Algorithm 1; `stay` waits with the goal kept instead: the two are level on
    500 development worlds at D = 32 / 64 / 128, docs/experiments). Recovery fires on a stall
    only, oscillation counts flips of the gate state, and planner robots keep the planner's
    priority rule. `recovery_on: [infeasible, stall, oscillation]` + `oscillation_from: branch`
    + `priority: false` is a literal reading of the paper's recovery."""

    gated: ClassVar[bool] = True  # the executor takes the evaluator's `gate` group
    name: str = "hybrid"
    avoid_robots: bool = False  # planner.avoid_robots
    priority: bool = True  # planner robots yield to a lower-index robot aiming at their cell
    no_path: str = "reactive"  # reactive: Algorithm 1 (s <- 0 for the step) | stay: the planner waits
    switch: str = "gate"  # gate: hysteresis on p | rule: planner when it has a path (executor=rule)
    recovery: bool = True  # the recovery override
    recovery_on: list[str] = field(default_factory=lambda: ["stall"])  # of RECOVERY_TRIGGERS
    oscillation_from: str = "gate"  # gate: flips of s | branch: flips of the executed branch
    oscillation_switches: int = 3  # flips within W steps that trigger recovery
    recovery_mode: str = "manoeuvre"  # manoeuvre: symmetry-breaking escape | reactive: the policy
    recovery_steps: int = 3  # length of the recovery override
    checkpoint: str | None = None  # reactive policy; None = the shipped one

    def validate(self) -> HybridExecutorConfig:
        choices = {"switch": ("gate", "rule"), "no_path": ("reactive", "stay"),
                   "oscillation_from": ("gate", "branch"),
                   "recovery_mode": ("manoeuvre", "reactive")}  # fmt: skip
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ValueError(f"executor.{key} must be one of {allowed}, got {getattr(self, key)!r}")
        bad = [t for t in self.recovery_on if t not in RECOVERY_TRIGGERS]
        if bad:
            raise ValueError(f"executor.recovery_on: {bad[0]!r} is not one of {RECOVERY_TRIGGERS}")
        if self.recovery_steps < 1 or self.oscillation_switches < 1:
            raise ValueError("executor.recovery_steps and executor.oscillation_switches must be >= 1")
        return self

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.hybrid.HybridExecutor")


@EXECUTORS.register
@dataclass
class RuleExecutorConfig:
    """`executor=rule`: planner, reactive policy when the planner has no path ("Base"). With
    `fidelity`, it still estimates p_{i,t} with the warm gate (static) and hands it to the
    allocator, without using it to switch: the ablation's CA (coupled allocator, fixed rule)."""

    gated: ClassVar[bool] = False
    name: str = "rule"
    avoid_robots: bool = False
    checkpoint: str | None = None  # reactive policy; None = the shipped one
    fidelity: bool = True  # report the warm gate's p to the allocator
    gate_checkpoint: str | None = None  # None = the shipped warm gate of `features`
    features: str = "vorl"  # the warm gate's feature set (gate.features)

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.hybrid.RuleExecutor")


# ---------------------------------------------------------------------------- rl (rl_executor.py)
@EXECUTORS.register
@dataclass
class RlExecutorConfig:
    """`executor=rl`: `checkpoint` is a `vorl-train` checkpoint (null: the shipped one)."""

    stale_marks: ClassVar[str] = "policy"  # the allocator reads marks as the policy does
    name: str = "rl"
    checkpoint: str | None = None

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.rl_executor.RlExecutor")


# --------------------------------------------------------------- the DHC and PICO network (dhc.py)
@dataclass
class DhcNetConfig:
    """The DHC network. Every default is the public code's (ZiyuanMa/DHC, configs.py and the
    residual model.py): obs_radius 4, cnn_channel 128, three residual blocks, a 1x1 conv to 16
    channels, hidden_dim 256, CommBlock output_dim 64, 2 heads, 2 layers, max_comm_agents 3
    (the robot itself and at most 2 teammates). `priority`: PICO's priority head and topology."""

    obs_radius: int = 4
    cnn_channels: int = 128
    res_blocks: int = 3
    latent_channels: int = 16
    hidden: int = 256
    comm_dim: int = 64
    comm_heads: int = 2
    comm_layers: int = 2
    max_comm: int = 3
    priority: bool = False

    def validate(self) -> DhcNetConfig:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "priority":
                if not isinstance(v, bool):
                    raise ConfigError(f"net.priority must be true or false, got {v!r}")
                continue
            lo = 0 if f.name in ("res_blocks", "comm_layers") else 1
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= 4096:
                raise ConfigError(f"net.{f.name} must be an integer in [{lo}, 4096], got {v!r}")
        return self


# ---------------------------------------------------------------------- dhc and pico (dhc.py)
@EXECUTORS.register
@dataclass
class DhcExecutorConfig:
    """`executor=dhc`: `checkpoint` is a `vorl-train-dhc` checkpoint (null: the shipped one)."""

    name: str = "dhc"
    checkpoint: str | None = None

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.dhc.DhcExecutor")


@EXECUTORS.register
@dataclass
class PicoExecutorConfig:
    """`executor=pico`: `checkpoint` is a `vorl-train-dhc algo=pico` checkpoint (null: shipped)."""

    name: str = "pico"
    checkpoint: str | None = None

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.dhc.PicoExecutor")


# --------------------------------------------------------------------------------- icbs (icbs.py)
@EXECUTORS.register
@dataclass
class IcbsExecutorConfig:
    """`executor=icbs`. merge_bound B = 5: MA-CBS and ICBS recommend a small B (1..10 on the
    maps they report); the budgets and the window are ours."""

    name: str = "icbs"
    window: int = 16  # w: conflicts are resolved for t = 1..w (RHCR's window)
    replan_every: int = 4  # h: replan after h executed steps (and whenever the plan breaks)
    merge_bound: int = 5  # B: merge two groups after more than B conflicts between them
    max_meta: int = 3  # largest meta-agent (joint A* over its members)
    max_expansions: int = 20_000  # low-level expansions per call (then: planner fallback)
    max_nodes: int = 256  # constraint-tree nodes per call
    # wall-clock limit per world's call in ms (then: planner fallback, counted); None: off, as
    # a limit makes results depend on the machine and its load (the budgets above bound a call)
    time_limit_ms: float | None = None
    unknown_passable: bool = True  # plan through unknown cells (False: known-free cells only)

    def validate(self) -> IcbsExecutorConfig:
        """ConfigError (one line) on the first out-of-range field; returns self."""
        limits = {
            "window": (1, 48),
            "replan_every": (1, self.window),
            "merge_bound": (0, 1_000_000),
            "max_meta": (1, 3),
            "max_expansions": (1, 10**9),
            "max_nodes": (1, 1_000_000),
        }
        for key, (lo, hi) in limits.items():
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ConfigError(f"executor.{key} must be an integer in [{lo}, {hi}], got {value!r}")
        limit = self.time_limit_ms
        if limit is not None and (
            isinstance(limit, bool) or not isinstance(limit, (int, float))
            or not math.isfinite(limit) or not 0 < limit <= 3.6e6
        ):  # fmt: skip
            raise ConfigError(f"executor.time_limit_ms must be null or a number in (0, 3.6e6], got {limit!r}")
        return self

    @property
    def time_limit_ns(self) -> int:
        """The kernel's limit: 0 when off, else at least 1 ns."""
        return 0 if self.time_limit_ms is None else max(1, int(self.time_limit_ms * 1e6))

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.icbs.IcbsExecutor")


# --------------------------------------------------------------------------- mats_lp (mats_lp.py)
@EXECUTORS.register
@dataclass
class MatsLpExecutorConfig:
    """`executor=mats_lp`: the published parameters of MATS-LP (reference implementation's
    defaults), plus `rollout_steps` and `seed` (ours)."""

    stale_marks: ClassVar[str] = "blocked"  # as its prior, the reactive policy, reads them
    name: str = "mats_lp"
    expansions: int = 250  # expansion rounds per decision (num_expansions)
    gamma: float = 0.96
    puct_c: float = 4.44  # pb_c_init
    obs_radius: int = 5
    agents_to_plan: int = 3
    random_action_chance: float = 0.6  # in rollouts
    progress_reward: float = 0.1  # progressed_reward
    steps_limit: int = 128  # the simulated horizon (tree depth + rollout)
    rollout_steps: int = 0  # policy rollout steps after a new leaf (0: the value head alone)
    checkpoint: str | None = None  # its prior, a `vorl-train` checkpoint; None = MATS_LP_PRIOR

    def validate(self) -> MatsLpExecutorConfig:
        """ConfigError (one line) on the first invalid field; returns self."""
        ints = {"expansions": (0, 100_000), "obs_radius": (1, 32), "agents_to_plan": (1, 3),
                "steps_limit": (1, 100_000), "rollout_steps": (0, 1_000)}  # fmt: skip
        for key, (lo, hi) in ints.items():
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ConfigError(f"executor.{key} must be an integer in [{lo}, {hi}], got {value!r}")
        floats = {"gamma": (0.0, 1.0, False), "puct_c": (0.0, math.inf, True),
                  "random_action_chance": (0.0, 1.0, True), "progress_reward": (0.0, math.inf, True)}  # fmt: skip
        for key, (lo, hi, lo_closed) in floats.items():
            value = getattr(self, key)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            ok = ok and math.isfinite(value) and (lo <= value if lo_closed else lo < value) and value <= hi
            if not ok:
                interval = f"{'[' if lo_closed else '('}{lo}, {hi}]"
                raise ConfigError(f"executor.{key} must be a finite number in {interval}, got {value!r}")
        return self

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.mats_lp.MatsLpExecutor")


# ------------------------------------------------------------ the gate's feature names (features.py)
PAPER_FEATURES = (
    "crowding", "stuck", "goal_distance", "feasible_ratio", "unknown_robot", "unknown_goal",
    "blockage", "planner_ok",
)  # fmt: skip


EXTRA_FEATURES = (
    "dyn_density",  # dynamic obstacles seen now in the R_s window / cells of the window
    "dyn_trend",  # dyn_density now minus its mean over the last W steps
    "since_path",  # steps since the planner last had a path, / W, at most 1
    "mate_near",  # 1 - Chebyshev distance to the nearest teammate / (R_s + 1), 0 beyond R_s
    "agreement",  # the planner's move equals the reactive policy's
    "policy_entropy",  # entropy of the policy's masked action distribution / log 5
    "risk_recent",  # collisions and blocked moves over the last W steps / W
    "progress_recent",  # BFS progress to the goal over the last W steps / W, in [-1, 1]
    "plan_conflict",  # a dynamic obstacle seen now stands next to the planner's next cell
    "rl_progress",  # the policy's move shortens the BFS distance to the goal
)


FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "paper": PAPER_FEATURES,
    # the shipped set: the paper's 8 and every extra one (chosen with `vorl-probe`: README, the
    # gate's features)
    "vorl": PAPER_FEATURES + EXTRA_FEATURES,
}


NEEDS_POLICY = ("agreement", "policy_entropy", "rl_progress")  # features that need the policy on every robot


# ----------------------------------------------------------------------- the gate group (gate.py)
# The `gate` group: presets of GateConfig (no class of their own: the gated executor reads them).
GATES = Registry("gate")


@dataclass
class GateConfig:
    """Constants of the gate (`gate` group). The paper gives none of these values; the defaults
    are ours. `name` is the option: the presets below (cold_static, warm_static, cold_adapt,
    warm_adapt); `auto` (the evaluator's default) means warm_static for a gated executor and
    none otherwise. A GateConfig built in Python is a cold static gate on the paper's features."""

    makes_gate: ClassVar[bool] = True  # False for the options `none` and `auto`

    name: str = "cold_static"
    init: str = "cold"  # cold (w = 0, b = 0) | warm (fitted checkpoint)
    checkpoint: str | None = None  # warm start file; None = the one shipped with the package
    online: bool = False  # online adaptation (eq:surrogate_score ... eq:gate_update_b)
    # paper: 1{Q >= 0} for every window | branch_aware: see `pseudo_label` | comparative: is the
    # branch that ran better than the other branch's running score (`comparative_label`)
    labelling: str = "paper"
    explore: float = 0.0  # chance per update step that a robot runs the other branch for W steps
    features: str = "paper"  # a name of features.FEATURE_SETS: paper (the SPEC's 8) or vorl
    tau_high: float = 0.6  # tau_H
    tau_low: float = 0.4  # tau_L
    dwell: int = 8  # K (chosen for the shipped policy: docs/experiments/gate-design.md)
    window: int = 8  # W: history length for stuck / progress / oscillation
    update_every: int = 4  # Delta_up
    lr: float = 0.05  # eta
    l2: float = 1e-3  # lambda_reg
    margin: float = 0.5  # m
    w_cov: float = 0.1  # omega_cov, per newly observed cell
    w_dist: float = 1.0  # omega_dist, per cell of BFS progress
    w_risk: float = 2.0  # omega_risk, per collision or blocked move
    w_stall: float = 0.5  # omega_stall, per step without progress
    interaction_radius: int = 3  # R_u (crowding feature)
    unknown_radius: int | None = None  # window of features 5-6, defaults to R_s (SPEC)
    weights: list[float] = field(default_factory=list)  # frozen w (one per feature) overriding init
    bias: float | None = None  # frozen b overriding init
    # added to the initial bias b0: a prior for the planner (> 0) or the reactive branch (< 0);
    # 0.0 for every preset (chosen for the shipped policy: docs/experiments/gate-design.md)
    prior: float = 0.0


@GATES.register
@dataclass
class ColdStaticGate(GateConfig):
    """`gate=cold_static`: w = 0, b = 0, no online adaptation (Table II of the paper)."""

    name: str = "cold_static"
    features: str = "vorl"


@GATES.register
@dataclass
class WarmStaticGate(ColdStaticGate):
    """`gate=warm_static`: the fitted warm start, frozen (every main comparison, docs/spec.md
    section 6)."""

    name: str = "warm_static"
    init: str = "warm"


@GATES.register
@dataclass
class ColdAdaptGate(ColdStaticGate):
    """`gate=cold_adapt`: cold_static with online adaptation (Table II of the paper)."""

    name: str = "cold_adapt"
    online: bool = True


@GATES.register
@dataclass
class WarmAdaptGate(WarmStaticGate):
    """`gate=warm_adapt`: warm_static with online adaptation (Table II of the paper)."""

    name: str = "warm_adapt"
    online: bool = True


@GATES.register
@dataclass
class NoGate(GateConfig):
    """`gate=none`: for executors without a gate (astar, rl, rule, random)."""

    makes_gate: ClassVar[bool] = False
    name: str = "none"


@GATES.register
@dataclass
class AutoGate(GateConfig):
    """`gate=auto`: warm_static's init and online flags for a gated executor (executor=hybrid),
    none otherwise (`EvalConfig.validate` resolves it)."""

    makes_gate: ClassVar[bool] = False
    name: str = "auto"


def gate_presets() -> list[str]:
    """The `gate` options that make a gate (all but `none` and `auto`)."""
    return [name for name, preset in GATES.items() if preset.makes_gate]


def check_gate_config(cfg: GateConfig) -> None:
    """ConfigError (one line naming the field and its value) on a gate constant out of range;
    every float field is checked to be finite."""
    from vorl_trl.env.config import check_finite, check_range
    from vorl_trl.errors import ConfigError

    check_finite(cfg, "gate.")
    for name in ("tau_high", "tau_low"):
        check_range(f"gate.{name}", getattr(cfg, name), 0.0, 1.0)
    if cfg.tau_low > cfg.tau_high:
        raise ConfigError(f"gate.tau_low={cfg.tau_low} must not exceed gate.tau_high={cfg.tau_high}")
    for name in ("dwell", "window", "update_every"):
        check_range(f"gate.{name}", getattr(cfg, name), 1)
    check_range("gate.lr", cfg.lr, 0.0, lo_open=True)
    for name in ("l2", "margin", "w_cov", "w_dist", "w_risk", "w_stall", "interaction_radius"):
        check_range(f"gate.{name}", getattr(cfg, name), 0.0)
    if cfg.unknown_radius is not None:
        check_range("gate.unknown_radius", cfg.unknown_radius, 1)
    if cfg.features not in FEATURE_SETS:
        raise ConfigError(f"gate.features must be one of {sorted(FEATURE_SETS)}, got {cfg.features!r}")
    if cfg.labelling not in ("paper", "branch_aware", "comparative"):
        raise ConfigError(f"gate.labelling must be paper, branch_aware or comparative, got {cfg.labelling!r}")
    check_range("gate.explore", cfg.explore, 0.0, 1.0)
    names = FEATURE_SETS[cfg.features]
    if cfg.weights and len(cfg.weights) != len(names):
        raise ConfigError(
            f"gate.weights needs {len(names)} values ({', '.join(names)}), got {len(cfg.weights)}"
        )


# ------------------------------------------------------------------- the policy group (policy.py)
# The `policy` group (vorl-train): the network classes of the reactive branch.
POLICIES = Registry("policy")


@POLICIES.register
@dataclass
class PolicyConfig:
    """The network of the reactive branch (`policy=epom`); the defaults are the trained one's.

    `conv_channels`: 3x3 'valid' convolutions over the window (each shrinks it by 2 cells);
    `conv_strides`: their strides (empty: all 1; a stride-2 first convolution maps the 11x11
    window to 5x5 centred cells, the centre one seeing the robot's full 3x3 neighbourhood);
    `hidden`: width of the fully connected layer that joins the window features with the goal
    offset and the action mask; `gru`: a GRU cell of width `hidden` after it (recurrent memory,
    off by default for speed); `obs_radius`: R_obs of the window the network was built for;
    `goal_distance`: read the window's goal-distance channel (CHANNELS[5]) and, beside the goal
    offset, which of the 4 moves is strictly closer to the goal by it; `visited`: read the
    robot's own-trail channel (CHANNELS[6]); `dynamic_trail`: read the dynamic obstacles'
    previous cells (CHANNELS[7]: with channel 1, where each obstacle is heading; off for the
    shipped weights). Checkpoints made before a channel existed load with it off.
    """

    name: str = "epom"
    conv_channels: list[int] = field(default_factory=lambda: [16, 32])  # 11x11 -> 5x5 -> 3x3
    conv_strides: list[int] = field(default_factory=lambda: [2, 1])
    hidden: int = 128
    gru: bool = False
    obs_radius: int = 5  # EPOM's 11x11 window (R_s stays 3; README: reactive policy)
    goal_distance: bool = True
    visited: bool = True
    dynamic_trail: bool = False
    # how the window reads a stale dynamic-obstacle mark (no robot sees the cell now):
    # `blocked` as the map holds it (an obstacle), `passable` as free (how the shipped
    # checkpoints read them: docs/experiments/reactive-policy.md); the training env's and the
    # allocator's `env.stale_marks` follow it
    stale_marks: str = "blocked"

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.execution.policy.EpomPolicy")

    @property
    def channel_index(self) -> list[int]:
        """The indices into CHANNELS the network reads."""
        return [0, 1, 2, 3, 4] + [5] * self.goal_distance + [6] * self.visited + [7] * self.dynamic_trail

    @property
    def channels(self) -> int:
        return len(self.channel_index)

    @property
    def reads_extras(self) -> bool:
        """The network reads a channel beyond the SPEC's five (env.obs_extras needed)."""
        return self.channels > SPEC_CHANNELS

    @property
    def side(self) -> int:
        return 2 * self.obs_radius + 1

    @property
    def strides(self) -> list[int]:
        return list(self.conv_strides) or [1] * len(self.conv_channels)

    @property
    def feature_sides(self) -> list[int]:
        """The side of the window after each convolution ('valid', 3x3)."""
        sides, side = [], self.side
        for stride in self.strides:
            side = (side - 3) // stride + 1
            sides.append(side)
        return sides

    def validate(self) -> PolicyConfig:
        from vorl_trl.errors import ConfigError

        if self.stale_marks not in ("blocked", "passable"):
            raise ConfigError(f"policy.stale_marks must be blocked or passable, got {self.stale_marks!r}")
        if len(self.strides) != len(self.conv_channels) or any(s < 1 for s in self.strides):
            raise ConfigError(
                "policy.conv_strides: one positive stride per convolution (or [] for all 1)"
            )
        side = self.side
        for stride in self.strides:
            if side < 3 or (side - 3) % stride:
                raise ConfigError(
                    f"policy.conv_channels/conv_strides: {len(self.conv_channels)} 3x3 "
                    f"convolutions with strides {self.strides} do not tile a "
                    f"{self.side}x{self.side} window (obs_radius={self.obs_radius})"
                )
            side = (side - 3) // stride + 1
        if self.hidden < 1 or any(c < 1 for c in self.conv_channels):
            raise ConfigError("policy.hidden and policy.conv_channels must be positive")
        return self


# What a checkpoint saved before a field existed meant by its absence (not the defaults).
_BEFORE_FIELD = {"conv_strides": [], "goal_distance": False, "visited": False}


def policy_config_from_dict(d: dict) -> PolicyConfig:
    """The PolicyConfig a checkpoint was saved with (one saved before `goal_distance` existed
    did not read that channel)."""
    d = {**_BEFORE_FIELD, **d}
    return PolicyConfig(**{k: v for k, v in d.items() if k in PolicyConfig.__dataclass_fields__})

