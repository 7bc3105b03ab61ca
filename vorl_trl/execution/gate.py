"""Execution fidelity: the logistic gate, hysteresis and online self-supervised adaptation
(paper section IV-C and IV-D, docs/spec.md section 4). Pure tensor functions, batched [B, N, ...].

Equations are cited by the paper's LaTeX labels: eq:gate, eq:hyst_counter, eq:switch_state,
eq:surrogate_score, eq:pseudo_label, the BCE loss (unlabelled, between eq:pseudo_label and
eq:gate_update_w) and eq:gate_update_w / eq:gate_update_b."""

from __future__ import annotations

from pathlib import Path

import torch

from vorl_trl.execution.config import (  # noqa: F401 - re-exported
    GATES,
    AutoGate,
    ColdAdaptGate,
    ColdStaticGate,
    GateConfig,
    NoGate,
    WarmAdaptGate,
    WarmStaticGate,
    check_gate_config,
    gate_presets,
)
from vorl_trl.execution.features import FEATURE_SETS, PAPER_FEATURES

GATE_FEATURES = PAPER_FEATURES  # the SPEC's 8, in order (gate.features=paper)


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
    w, b = ckpt["w"], ckpt["b"]
    for name, t, shapes in (("w", w, [(len(features),)]), ("b", b, [(), (1,)])):
        if not isinstance(t, torch.Tensor):
            raise ValueError(f"gate checkpoint {path}: {name} is a {type(t).__name__}, not a tensor")
        if not t.is_floating_point():
            raise ValueError(f"gate checkpoint {path}: {name} is {t.dtype}, not a floating tensor")
        if tuple(t.shape) not in shapes:
            want = " or ".join(str(s) for s in shapes)
            raise ValueError(f"gate checkpoint {path}: {name} has shape {tuple(t.shape)}, expected {want}")
    return w.float(), b.float().reshape(()), ckpt.get("meta", {})


def feature_names(cfg: GateConfig) -> tuple[str, ...]:
    """The gate's feature order: FEATURE_SETS[cfg.features] (ValueError for an unknown name)."""
    if cfg.features not in FEATURE_SETS:
        raise ValueError(f"gate.features must be one of {sorted(FEATURE_SETS)}, got {cfg.features!r}")
    return FEATURE_SETS[cfg.features]


