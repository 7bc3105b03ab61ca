"""`executor=rl`: the trained reactive policy, deterministic (argmax of the masked logits).

The executor reads only what a robot senses: its local window of the shared map around itself
(`local_observation`), its goal offset, its action mask S_{i,t} and the cells it has itself
stood on; never the global map nor teammates beyond the window (docs/spec.md section 4).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from vorl_trl.env.world import World
from vorl_trl.execution.base import REACTIVE, ExecOutput, Executor
from vorl_trl.execution.config import RlExecutorConfig  # noqa: F401 - re-exported
from vorl_trl.execution.policy import EpomPolicy, load_policy


class RlExecutor(Executor):
    """Every robot takes the argmax of the policy's masked logits; branch = REACTIVE."""

    stale_marks = RlExecutorConfig.stale_marks  # the allocator reads marks as the policy's window does

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        device: str | torch.device = "cpu",
        net: EpomPolicy | None = None,
    ):
        self.device = torch.device(device)
        self.net = net if net is not None else load_policy(checkpoint, self.device)
        self.net.eval()
        self.h: torch.Tensor | None = None  # [B, N, hidden] GRU state, when the net has one

    def observation(self, world: World) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """window [B, N, 7 or 8, S, S], goal_vec [B, N, 2], action_mask [B, N, 5] of every robot."""
        cfg = self.net.cfg
        return world.observe(cfg.obs_radius, cfg.reads_extras, cfg.stale_marks, cfg.dynamic_trail)

    def reset(self, world: World, mask: torch.Tensor | None = None) -> None:
        if not self.net.cfg.gru:
            return
        if self.h is None or self.h.shape[:2] != (world.B, world.N) or mask is None:
            self.h = torch.zeros(world.B, world.N, self.net.cfg.hidden, device=self.device)
        else:
            self.h[mask.to(self.device)] = 0.0

    @torch.no_grad()
    def decide(self, world: World, advance: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """Deterministic actions [B, N] (argmax of the masked logits) and the entropy of the
        masked action distribution / log 5 [B, N]; `advance` moves the GRU state on."""
        window, goal_vec, mask = self.observation(world)
        if self.net.cfg.gru and self.h is None:
            self.reset(world)
        logits, _, h = self.net(
            window.to(self.device), goal_vec.to(self.device), mask.to(self.device), self.h
        )
        if h is not None and advance:
            self.h = h
        logp = torch.log_softmax(logits, -1)
        entropy = -(logp.exp() * logp.nan_to_num(neginf=0.0)).sum(-1) / math.log(5)
        return logits.argmax(-1).to(world.device), entropy.to(world.device)

    def act(self, world: World) -> ExecOutput:
        actions, _ = self.decide(world)  # [B, N] long
        branch = torch.full_like(actions, REACTIVE, dtype=torch.int8)
        return ExecOutput(actions, branch)
