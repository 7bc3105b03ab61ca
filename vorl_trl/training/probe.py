"""The branch-advantage probe: which branch is better for a robot in a given state, and can the
gate's features tell?

From states of a base rollout (the hybrid with a cold, frozen gate: the planner with its
fallbacks), every `every` steps, each robot i of each running world is run for `horizon` steps
on the planner branch and, from the same state, on the reactive branch, its teammates on the
planner, goals held fixed. Copies of a world keep its world id, so both counterfactuals meet the
same obstacle moves. The outcome of a branch is the cells robot i observed first (or, with
outcome `team`, the team's new known cells) plus `w_dist` x robot i's BFS progress to its goal; delta = outcome(planner) - outcome(reactive).
A state is labelled 1 (planner better) when delta > 0, 0 when delta < 0, and dropped on a tie.
`auc` scores how well a feature set predicts that label: a logistic gate fitted on the pairs of
some worlds and scored on the others (folds by world).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import torch
from scipy.stats import rankdata
from tqdm import tqdm

from vorl_trl.env.goals import GoalProvider
from vorl_trl.env.world import World
from vorl_trl.execution.base import Executor
from vorl_trl.execution.features import FEATURE_SETS
from vorl_trl.execution.gate import GateConfig
from vorl_trl.execution.hybrid import HybridExecutor, HybridExecutorConfig
from vorl_trl.execution.loop import advance, decide
from vorl_trl.planning.bfs import UNREACHABLE
from vorl_trl.planning.planner import plan_step, yield_to_lower
from vorl_trl.training.gate_fit import fit_gate

ALL_FEATURES = FEATURE_SETS["vorl"]


@dataclass
class ProbePairs:
    """States of the probe, one row each [M]."""

    z: torch.Tensor  # [M, F] features in the order of ALL_FEATURES
    delta: torch.Tensor  # [M] outcome(planner) - outcome(reactive)
    world: torch.Tensor  # [M] long, world id (folds keep a world's states together)
    t: torch.Tensor  # [M] long, step of the state

    @property
    def decided(self) -> torch.Tensor:
        """[M] bool: one branch did better (ties are not labelled)."""
        return self.delta != 0

    @property
    def label(self) -> torch.Tensor:
        """[M] float: 1 where the planner did better."""
        return (self.delta > 0).float()

    def columns(self, names: tuple[str, ...]) -> torch.Tensor:
        """z restricted to the features `names`, in that order: [M, len(names)]."""
        return self.z[:, [ALL_FEATURES.index(n) for n in names]]

    def cat(self, other: ProbePairs) -> ProbePairs:
        return ProbePairs(*(torch.cat((getattr(self, k), getattr(other, k))) for k in
                            ("z", "delta", "world", "t")))  # fmt: skip


def counterfactual_delta(world: World, reactive: Executor, horizon: int, w_dist: float,
                         worlds: torch.Tensor, outcome: str = "robot") -> torch.Tensor:  # fmt: skip
    """delta [K, N] for the worlds `worlds` [K] (long): outcome of robot i on the planner minus
    on the reactive branch over `horizon` steps, from the world's current state (goals fixed,
    teammates on the planner with its priority rule). `outcome`: `robot` (the cells robot i
    observed first + w_dist x its BFS progress) or `team` (all new cells of the team instead)."""
    K, N = int(worlds.numel()), world.N
    dev = world.device
    # copy c = (k, i, branch): world worlds[k], forced robot i, branch 1 planner / 0 reactive
    k = torch.arange(K, device=dev).repeat_interleave(2 * N)
    robot = torch.arange(N, device=dev).repeat_interleave(2).repeat(K)
    planner = torch.tensor([True, False], device=dev).repeat(K * N)
    cw = world.take(worlds[k])
    C = cw.B
    forced = torch.zeros(C, N, dtype=torch.bool, device=dev)
    forced[torch.arange(C, device=dev), robot] = True
    reactive.reset(cw)
    goal = cw.goals.clone()
    _, _, d0 = plan_step(cw, goal)
    known0 = cw.known_count.clone()
    own_cells = torch.zeros(C, device=dev)
    for _ in range(horizon):
        a_plan, _, _ = plan_step(cw, goal)
        a_rl = reactive.act(cw).actions
        own = torch.where(planner.unsqueeze(1), a_plan, a_rl)
        actions = torch.where(forced, own, a_plan)
        actions = torch.where(forced & ~planner.unsqueeze(1), actions,
                              yield_to_lower(cw.robot_pos, actions, cw.W))  # fmt: skip
        info = cw.step(actions)
        own_cells += info.new_cells[forced].float()
        reactive.observe(cw, None, info)
    _, _, d1 = plan_step(cw, goal)
    i = torch.arange(C, device=dev)
    before, after = d0[i, robot], d1[i, robot]
    progress = torch.where((before < UNREACHABLE) & (after < UNREACHABLE), before - after, 0).float()
    cells = own_cells if outcome == "robot" else (cw.known_count - known0).float()
    score = (cells + w_dist * progress).view(K, N, 2)  # [K, N, (planner, reactive)]
    return score[..., 0] - score[..., 1]


def collect_probe_pairs(world: World, provider: GoalProvider, reactive: Executor, horizon: int = 4,
                        every: int = 16, w_dist: float = 3.0, seed: int = 0,
                        progress: bool = True, outcome: str = "robot") -> ProbePairs:  # fmt: skip
    """Run the base rollout of `world` to its end, probing every `every` steps (module doc)."""
    gate = GateConfig(name="cold_static", features="vorl")
    # the base rollout waits at a dead-end (no_path stay): both branches are probed from it
    base = HybridExecutor(HybridExecutorConfig(no_path="stay"), gate, reactive, seed)
    base.reset(world)
    out_z, out_d, out_w, out_t = [], [], [], []
    bar = tqdm(total=world.T, desc="probe", unit="step", leave=False,
               disable=not (progress and sys.stderr.isatty()))  # fmt: skip
    step = 0
    while not bool(world.done.all()) and step < world.T:
        out = decide(world, provider, base)
        if step > 0 and step % every == 0:
            idx = (~world.done).nonzero().squeeze(1)
            if idx.numel():
                delta = counterfactual_delta(world, reactive, horizon, w_dist, idx, outcome)
                out_z.append(out.features[idx].reshape(-1, len(ALL_FEATURES)))
                out_d.append(delta.reshape(-1))
                out_w.append(world.world_id[idx].repeat_interleave(world.N))
                out_t.append(world.t[idx].repeat_interleave(world.N))
            reactive.reset(world)  # the probe used the reactive executor on copies
        advance(world, base, out)
        step += 1
        bar.update(1)
    bar.close()
    if not out_z:
        empty = torch.zeros(0, dtype=torch.long)
        return ProbePairs(torch.zeros(0, len(ALL_FEATURES)), torch.zeros(0), empty, empty)
    return ProbePairs(torch.cat(out_z).float(), torch.cat(out_d).float(), torch.cat(out_w),
                      torch.cat(out_t))  # fmt: skip


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U, ties counted half); NaN with one class only."""
    pos = label > 0.5
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def cross_validated_auc(pairs: ProbePairs, names: tuple[str, ...], folds: int = 5,
                        l2: float = 1e-3) -> float:  # fmt: skip
    """AUC of a logistic gate on `names`, fitted on the labelled pairs of the other folds'
    worlds and scored on each fold's (folds by world id)."""
    keep = pairs.decided
    z, y, wid = pairs.columns(names)[keep], pairs.label[keep], pairs.world[keep]
    fold = (wid % folds).numpy()
    score = np.zeros(len(y))
    for f in range(folds):
        test = fold == f
        if test.all() or not test.any():
            continue
        w, b, _, _ = fit_gate(z[~test], y[~test], l2=l2)
        score[test] = (z[test] @ w + b).numpy()
    return auc(score, y.numpy())
