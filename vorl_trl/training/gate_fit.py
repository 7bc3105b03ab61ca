"""Offline fitting of the gate (the warm start, paper section IV-D) and writing its checkpoint:
the full-batch fit of the regularised BCE of `execution.gate.bce_loss` on (z, y) pairs from
`vorl-pretrain-gate` or `vorl-probe`. The executor only reads the result (`gate.load_gate`)."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from vorl_trl.execution.gate import GATE_FEATURES, bce_loss


def fit_gate(
    z: torch.Tensor, y: torch.Tensor, l2: float = 1e-3, steps: int = 200
) -> tuple[torch.Tensor, torch.Tensor, float, float]:
    """Warm start: fit (w, b) on (z, y) pairs with the same regularised BCE (L-BFGS, full batch).

    Returns (w [8], b [], loss at w = 0, b = 0, loss after)."""
    w = torch.zeros(z.shape[-1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros((), dtype=torch.float64, requires_grad=True)
    z, y = z.double(), y.double()
    with torch.no_grad():
        before = float(bce_loss(z, y, w, b, l2))
    opt = torch.optim.LBFGS([w, b], max_iter=steps, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = bce_loss(z, y, w, b, l2)
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        after = float(bce_loss(z, y, w, b, l2))
    return w.detach().float(), b.detach().float(), before, after


def save_gate(path: str | Path, w: torch.Tensor, b: torch.Tensor, meta: dict,
              features: tuple[str, ...] = GATE_FEATURES) -> None:  # fmt: skip
    """A small gate checkpoint: weights, bias, the feature order and metadata (config, counts,
    losses). Loads with torch.load(weights_only=True). Written atomically, with a digest
    (`vorl_trl.integrity`)."""
    from vorl_trl.integrity import save_atomic

    if not (bool(torch.isfinite(w).all()) and bool(torch.isfinite(b).all())):
        raise ValueError(f"gate fit gave non-finite weights: {path} not written")
    save_atomic(
        {"w": w.float(), "b": b.float().reshape(()), "features": list(features),
         "meta": json.loads(json.dumps(meta, default=str))},
        path,
    )
