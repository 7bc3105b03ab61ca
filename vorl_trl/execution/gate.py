"""Execution fidelity: the logistic gate, hysteresis and online self-supervised adaptation
(paper section IV-C and IV-D, SPEC section 4). Pure tensor functions, batched [B, N, ...].

Equations are cited by the paper's LaTeX labels: eq:gate, eq:hyst_counter, eq:switch_state,
eq:surrogate_score, eq:pseudo_label, the BCE loss (unlabelled, between eq:pseudo_label and
eq:gate_update_w) and eq:gate_update_w / eq:gate_update_b."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import torch

from vorl_trl.execution.features import FEATURE_SETS, PAPER_FEATURES
from vorl_trl.registry import Registry

GATE_FEATURES = PAPER_FEATURES  # the SPEC's 8, in order (gate.features=paper)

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
    dwell: int = 8  # K (3 until 2026-12-23; README: the gate's hysteresis)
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
    # 0.0 for every preset since 2026-12-23 (chosen for the shipped policy; README: the gate's features)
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
    """`gate=warm_static`: the fitted warm start, frozen (every main comparison, SPEC 6)."""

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


def gate_probability(z: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """eq:gate: p = sigmoid(w^T z + b). z [B, N, 8], w [B, N, 8], b [B, N] -> [B, N]."""
    return torch.sigmoid((w * z).sum(-1) + b)


def hysteresis_counters(
    p: torch.Tensor, c_high: torch.Tensor, c_low: torch.Tensor, tau_high: float, tau_low: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """eq:hyst_counter: consecutive-step counters c^H = 1{p >= tau_H}(c^H + 1), c^L = 1{p <= tau_L}(c^L + 1)."""
    c_high = torch.where(p >= tau_high, c_high + 1, 0)
    c_low = torch.where(p <= tau_low, c_low + 1, 0)
    return c_high, c_low


def switch_state(
    s: torch.Tensor, c_high: torch.Tensor, c_low: torch.Tensor, dwell: int
) -> torch.Tensor:
    """eq:switch_state: s [B, N] bool (True = planner) flips only after `dwell` consistent steps."""
    to_planner = ~s & (c_high >= dwell)
    to_reactive = s & (c_low >= dwell)
    return (s | to_planner) & ~to_reactive


def surrogate_score(
    d_cov: torch.Tensor,
    d_dist: torch.Tensor,
    risk: torch.Tensor,
    stall: torch.Tensor,
    cfg: GateConfig,
) -> torch.Tensor:
    """eq:surrogate_score: Q = w_cov dcov + w_dist ddist - w_risk risk - w_stall stall, each summed over the
    last W steps. All [B, N]."""
    return cfg.w_cov * d_cov + cfg.w_dist * d_dist - cfg.w_risk * risk - cfg.w_stall * stall


def pseudo_label(
    q: torch.Tensor, planner_share: torch.Tensor | None = None, branch_aware: bool = False
) -> torch.Tensor:
    """eq:pseudo_label: y = 1{Q >= 0} [B, N]; the paper labels every window, whichever branch ran.

    branch_aware: the outcome credits the branch that ran (planner_share [B, N], the share of
    the window's steps on the planner). A window run mostly by the planner keeps y = 1{Q >= 0};
    one run mostly by the reactive policy is inverted: a good reactive window says "stay
    reactive" (y = 0), a bad one says "try the planner" (y = 1).
    """
    y = (q >= 0).float()
    if branch_aware and planner_share is not None:
        reactive = planner_share < 0.5
        y = torch.where(reactive, 1.0 - y, y)
    return y


def comparative_label(
    q: torch.Tensor, ran: torch.Tensor, baseline: torch.Tensor, count: torch.Tensor, margin: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Labels that say which branch is better in the current regime (y = 1: the planner).

    q [B, N] the window's score, ran [B, N] long (1: the window ran on the planner, 0: reactive),
    baseline [B, N, 2] the running score of (reactive, planner) windows in the robot's world and
    count [B, N, 2] how many windows it averages. A planner window is labelled 1 when it scored
    at least the reactive baseline, a reactive window 1 when it scored below the planner's;
    labelled only where the other branch has a baseline and |Q - baseline| >= margin.
    Returns (y [B, N] float, labelled [B, N] bool)."""
    other = (1 - ran).unsqueeze(-1)
    q_other = baseline.gather(-1, other).squeeze(-1)
    n_other = count.gather(-1, other).squeeze(-1)
    planner_better = torch.where(ran == 1, q >= q_other, q < q_other)
    labelled = (n_other > 0) & ((q - q_other).abs() >= margin)
    return planner_better.float(), labelled


def online_update(
    w: torch.Tensor,
    b: torch.Tensor,
    z: torch.Tensor,
    p: torch.Tensor,
    y: torch.Tensor,
    q: torch.Tensor,
    lr: float,
    l2: float,
    margin: float,
    on: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """eq:gate_update_w, eq:gate_update_b: one SGD step on the L2-regularised BCE where
    |Q| >= m (or where `on`).

    w [B, N, F], b [B, N], z [B, N, F], p, y, q [B, N], on [B, N] bool."""
    on = (q.abs() >= margin).float() if on is None else on.float()
    err = p - y  # dL/dlogit of the BCE
    w = w - lr * on.unsqueeze(-1) * (err.unsqueeze(-1) * z + l2 * w)
    b = b - lr * on * err
    return w, b


def bce_loss(z: torch.Tensor, y: torch.Tensor, w: torch.Tensor, b: torch.Tensor, l2: float) -> torch.Tensor:
    """Mean regularised BCE (the paper's loss L_{i,t}, labels of eq:pseudo_label) for one shared (w [8], b []) over pairs z [M, 8], y [M]."""
    logits = z @ w + b
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, y)
    return bce + 0.5 * l2 * (w * w).sum()


def load_gate(path: str | Path, features: tuple[str, ...] = GATE_FEATURES
              ) -> tuple[torch.Tensor, torch.Tensor, dict]:  # fmt: skip
    """(w [F], b [], meta) from a gate checkpoint fitted on `features`; clear errors for a
    missing or wrong file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"gate checkpoint {path} does not exist")
    from vorl_trl.integrity import load_verified

    try:
        ckpt = load_verified(path)
    except ValueError as err:  # CorruptFile: unreadable, or its digest does not match
        raise ValueError(f"gate {err}") from None
    if not isinstance(ckpt, dict) or "w" not in ckpt or "b" not in ckpt:
        raise ValueError(f"gate checkpoint {path} has no 'w'/'b' entries")
    if list(ckpt.get("features", [])) != list(features):
        raise ValueError(f"gate checkpoint {path} has feature order {ckpt.get('features')}, expected {features}")
    return ckpt["w"].float(), ckpt["b"].float(), ckpt.get("meta", {})


def feature_names(cfg: GateConfig) -> tuple[str, ...]:
    """The gate's feature order: FEATURE_SETS[cfg.features] (ValueError for an unknown name)."""
    if cfg.features not in FEATURE_SETS:
        raise ValueError(f"gate.features must be one of {sorted(FEATURE_SETS)}, got {cfg.features!r}")
    return FEATURE_SETS[cfg.features]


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
