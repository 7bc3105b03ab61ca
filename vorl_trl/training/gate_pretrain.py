"""Gate warm start (docs/spec.md section 4): fit (w, b) offline on self-supervised (z, y) pairs.

Rollouts of the hybrid executor with a cold, static gate on the training distribution collect,
at every update step Delta_up, the pair (z_{i,t}, y_{i,t} = 1{Q_{i,t} >= 0}) of each robot whose
window score is clear (|Q| >= m): exactly the pairs the online rule would learn from. The gate is
then fitted on them with the same L2-regularised BCE and saved with its feature order.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict

import torch
from tqdm import tqdm

from vorl_trl.env.goals import GoalProvider
from vorl_trl.env.world import World
from vorl_trl.execution.gate import feature_names
from vorl_trl.execution.hybrid import HybridExecutor
from vorl_trl.execution.loop import run_step
from vorl_trl.training.config import PretrainGateConfig  # noqa: F401 - re-exported
from vorl_trl.training.gate_fit import fit_gate, save_gate


class NotEnoughPairs(RuntimeError):
    """The rollouts gave no pairs, or pairs of one class only: no gate can be fitted."""


def collect_pairs(world: World, provider: GoalProvider, executor: HybridExecutor,
                  progress: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Roll `world` out to the end; returns the pairs the online rule would learn from, read
    off each step's ExecOutput (features z, label y where `labelled`): z [M, F], y [M]."""
    executor.reset(world)
    bar = tqdm(total=world.T, desc="gate rollouts", unit="step", leave=False,
               disable=not (progress and sys.stderr.isatty()))
    zs, ys = [], []
    while not bool(world.done.all()):
        out = run_step(world, provider, executor).out
        keep = out.labelled
        zs.append(out.features[keep].cpu())
        ys.append(out.label[keep].cpu())
        bar.update(1)
    bar.close()
    z = torch.cat(zs) if zs else torch.zeros(0, len(executor.names))
    y = torch.cat(ys) if ys else torch.zeros(0)
    return z, y


def pretrain_gate(cfg: PretrainGateConfig, make_provider, make_executor) -> dict:
    """Collect pairs over `cfg.batches` batches, fit, save to `cfg.output`; returns the summary.

    make_provider() -> GoalProvider and make_executor() -> HybridExecutor (cold, static gate)
    are built by the caller (the CLI), so this layer stays below the evaluator."""
    start = time.perf_counter()
    zs, ys = [], []
    for k in range(cfg.batches):
        world = World(cfg.env, cfg.worlds, seed=cfg.seed, device=cfg.device, world_offset=k * cfg.worlds)
        z, y = collect_pairs(world, make_provider(), make_executor(), cfg.progress)
        zs.append(z)
        ys.append(y)
    z, y = torch.cat(zs), torch.cat(ys)
    if len(y) == 0 or y.min() == y.max():
        what = "no pairs" if len(y) == 0 else f"{len(y)} pairs, all of one class"
        raise NotEnoughPairs(
            f"the rollouts gave {what}: too little data to fit a gate; give more worlds= or "
            "batches= (or a larger env)"
        )
    w, b, before, after = fit_gate(z, y, l2=cfg.gate.l2)
    summary = {
        "pairs": int(len(y)),
        "positives": int(y.sum()),
        "loss_before": before,
        "loss_after": after,
        "weights": dict(zip(feature_names(cfg.gate), w.tolist(), strict=True)),
        "bias": float(b),
        "wall_s": round(time.perf_counter() - start, 1),
        "config": asdict(cfg),
    }
    save_gate(cfg.output, w, b, summary, feature_names(cfg.gate))
    return summary
