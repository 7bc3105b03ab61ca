"""`executor=mats_lp`: decentralised MCTS (Skrynnik et al., AAAI 2024) as a Table I baseline.

Every robot runs its own tree over the joint actions of itself and its nearest teammates in its
observation window (`agents_to_plan` agents in all, Chebyshev radius `obs_radius`), in the
intrinsic MDP of `mats_lp_kernels` (the shared map, the other robots standing still, soft
collisions, reward `progress_reward` per new best BFS cost-to-go to the goal on the known map).
The learned prior is a reactive policy of this project (`vorl_trl/assets/mats_lp_prior.pt`, the
first shipped reactive policy, the same observation radius 5; kept as MATS-LP's own asset so
that retraining the reactive branch does not silently move a baseline whose Table I rows cost
hours of CPU), not the reference's own CostTracer network: its action probabilities are
the PUCT priors and the rollout policy, and its value head (summed over the planned agents)
values a leaf. The teammates' goals are the allocator's (shared, as the robots' positions are).

Batched: the trees of all robots of all worlds advance in lockstep; each of the `expansions`
rounds makes one network call over every new leaf (T = B x N trees, up to 3 observations each),
plus one per rollout step when `rollout_steps` > 0. The robot executes the root action of its
own most visited child. Probabilities and values are rounded to 1e-4 before the search uses
them, so that the float noise of a batched convolution (which depends on the batch size) never
changes a decision: the same seed gives the same result whatever the batch.
"""

from __future__ import annotations

import numpy as np
import torch

from vorl_trl.env.dynamics import OCCUPIED
from vorl_trl.env.world import World
from vorl_trl.errors import ConfigError
from vorl_trl.execution.base import REACTIVE, ExecOutput, Executor
from vorl_trl.execution.config import MatsLpExecutorConfig  # noqa: F401 - re-exported
from vorl_trl.execution.mats_lp_kernels import (
    backup,
    goal_fields,
    leaf_observations,
    rollout_step,
    select,
)
from vorl_trl.execution.policy import EpomPolicy, default_checkpoint, load_policy

MATS_LP_PRIOR = default_checkpoint().with_name("mats_lp_prior.pt")  # next to the shipped policy
_PAD = 64  # network batches are padded to a multiple of this many rows
_QUANTUM = 1e-4  # probabilities and values are rounded to this before the search reads them


class MatsLpExecutor(Executor):
    """One MCTS per robot, all trees batched; branch REACTIVE (a learned prior's search)."""

    stale_marks = MatsLpExecutorConfig.stale_marks  # its prior, the reactive policy, sees every mark as an obstacle

    @classmethod
    def from_config(cls, option: MatsLpExecutorConfig, seed: int = 0,
                    device: str | torch.device = "cpu", **_) -> MatsLpExecutor:  # fmt: skip
        return cls(option, seed=seed, device=device)

    def __init__(
        self,
        cfg: MatsLpExecutorConfig | None = None,
        seed: int = 0,
        device: str | torch.device = "cpu",
        net: EpomPolicy | None = None,
    ):
        self.cfg = (cfg or MatsLpExecutorConfig()).validate()
        self.device = torch.device(device)
        self.net = net if net is not None else load_policy(self.cfg.checkpoint or MATS_LP_PRIOR, self.device)
        self.net.eval()
        if self.net.cfg.obs_radius != self.cfg.obs_radius:
            raise ConfigError(
                f"executor.obs_radius={self.cfg.obs_radius} but the policy was built for "
                f"R_obs={self.net.cfg.obs_radius}"
            )
        if self.net.cfg.gru:
            raise ConfigError("executor=mats_lp needs a feed-forward policy (policy.gru=false)")
        if self.net.cfg.dynamic_trail:
            raise ConfigError("executor=mats_lp simulates no obstacle trail (policy.dynamic_trail=false)")
        self.seed = int(seed)
        self.decisions = 0  # robot decisions made (for the throughput figure)

    # ------------------------------------------------------------------ helpers
    @torch.no_grad()
    def _evaluate(self, window, goal_vec, mask) -> tuple[np.ndarray, np.ndarray]:
        """Quantised probabilities [R, 5] (0 where masked) and values [R] of R observations."""
        R = window.shape[0]
        if R == 0:
            return np.zeros((0, 5), np.float32), np.zeros(0, np.float32)
        # Pad to a multiple of _PAD rows: oneDNN builds a convolution primitive per batch
        # shape, and a new shape every round cost ~10x the convolution itself.
        P = -(-R // _PAD) * _PAD
        w = torch.zeros((P, *window.shape[1:]), dtype=torch.float32)
        w[:R] = torch.from_numpy(window)
        g = torch.zeros((P, 2), dtype=torch.float32)
        g[:R] = torch.from_numpy(goal_vec)
        m = torch.ones((P, 5), dtype=torch.bool)
        m[:R] = torch.from_numpy(mask)
        logits, value, _ = self.net(w.to(self.device), g.to(self.device), m.to(self.device))
        logits, value = logits[:R], value[:R]
        p = torch.softmax(logits, -1).cpu().numpy()
        p = np.round(p / _QUANTUM) * _QUANTUM
        p = np.where(mask, np.maximum(p, _QUANTUM), 0.0).astype(np.float32)
        v = (np.round(value.squeeze(-1).cpu().numpy() / _QUANTUM) * _QUANTUM).astype(np.float32)
        return p, v

    def _planned(self, pos_rc: np.ndarray) -> np.ndarray:
        """[B, N, 3] robot indices planned by each robot's tree: itself, then the nearest
        teammates (Chebyshev, then Manhattan, then index) within obs_radius; -1 pads."""
        B, N = pos_rc.shape[:2]
        diff = np.abs(pos_rc[:, :, None, :] - pos_rc[:, None, :, :])  # [B, N, N, 2]
        cheb = diff.max(-1)
        key = cheb * 10_000 + diff.sum(-1)
        far = (cheb > self.cfg.obs_radius) | np.eye(N, dtype=bool)[None]
        key = np.where(far, np.iinfo(np.int64).max, key)
        order = np.argsort(key, axis=2, kind="stable")[:, :, : self.cfg.agents_to_plan - 1]
        near = np.take_along_axis(~far, order, 2)
        out = np.full((B, N, 3), -1, dtype=np.int64)
        out[:, :, 0] = np.arange(N)
        out[:, :, 1 : 1 + order.shape[2]] = np.where(near, order, -1)
        return out

    # ------------------------------------------------------------------ act
    def act(self, world: World) -> ExecOutput:
        c = self.cfg
        B, N, H, W = world.B, world.N, world.H, world.W
        HW = H * W
        T = B * N
        known = world.known.cpu().numpy()
        blocked = (known == OCCUPIED).reshape(B, HW)
        pos_rc = world.robot_pos.cpu().numpy()
        real = (pos_rc[..., 0] * W + pos_rc[..., 1]).astype(np.int64)  # [B, N]
        g_rc = world.goals.cpu().numpy()
        goals = np.where(g_rc[..., 0] >= 0, g_rc[..., 0] * W + g_rc[..., 1], -1).astype(np.int64)
        robot_occ = np.zeros((B, HW), dtype=np.int64)
        np.add.at(robot_occ, (np.arange(B)[:, None].repeat(N, 1), real), 1)
        d_rc = world.dyn_pos.cpu().numpy()
        dyn_occ = np.zeros((B, HW), dtype=np.bool_)
        if world.D:
            dyn_occ[np.arange(B)[:, None].repeat(world.D, 1), d_rc[..., 0] * W + d_rc[..., 1]] = True
        visited = world.visited.cpu().numpy()
        fields = np.empty((B, N, HW), dtype=np.int32)
        goal_fields(~blocked, goals, H, W, fields)

        agents = self._planned(pos_rc).reshape(T, 3)
        m_of = (agents >= 0).sum(1).astype(np.int64)
        world_of = np.repeat(np.arange(B), N)
        active = np.repeat(~world.done.cpu().numpy(), N)
        m_max = int(m_of.max()) if T else 1
        C = c.expansions * m_max + 1
        prior = np.zeros((T, C, 5), np.float32)
        sprior = np.zeros((T, C, 3, 5), np.float32)
        visits = np.zeros((T, C, 5), np.int32)
        wsum = np.zeros((T, C, 5), np.float64)
        child = np.full((T, C, 5), -1, np.int32)
        parent = np.zeros((T, C), np.int32)
        level = np.zeros((T, C), np.int32)
        depth = np.zeros((T, C), np.int32)
        pos = np.zeros((T, C, 3), np.int64)
        best = np.full((T, C, 3), 1 << 28, np.int64)
        pend = np.zeros((T, C, 3), np.int64)
        reward = np.zeros((T, C), np.float64)
        count = np.ones(T, np.int64)
        slot = np.maximum(agents, 0)
        pos[:, 0, :] = real[world_of[:, None], slot]
        best[:, 0, :] = fields[world_of[:, None], slot, pos[:, 0, :]]

        leaf = np.zeros(T, np.int64)  # the root first
        ctx = (m_of, agents, world_of, known, dyn_occ, robot_occ, real, goals, visited)

        live = np.flatnonzero(active)
        probs, _ = self._evaluate_nodes(live, leaf, pos, ctx)
        prior[:, 0] = probs[:, 0]
        sprior[:, 0] = probs
        for rnd in range(c.expansions):
            select(
                active, m_of, agents, world_of, blocked, robot_occ, real, fields, prior, sprior,
                visits, wsum, child, parent, level, depth, pos, best, pend, reward, count, leaf,
                c.puct_c, c.progress_reward, c.steps_limit, H, W,
            )  # fmt: skip
            new = live[leaf[live] >= 0]
            probs, value = self._evaluate_nodes(new, leaf, pos, ctx)
            if c.rollout_steps and new.size:
                value = self._rollout(new, leaf, probs, value, pos, best, blocked, fields, world, rnd, ctx)
            backup(active, leaf, value, probs, prior, sprior, visits, wsum, child, parent, level,
                   reward, c.gamma)  # fmt: skip
        root_visits = visits[:, 0, :].astype(np.float64) + prior[:, 0, :]  # ties: the prior
        root_visits = np.where(prior[:, 0, :] > 0, root_visits, -1.0)
        actions = torch.as_tensor(root_visits.argmax(1).reshape(B, N), device=world.device)
        mask = world.action_mask()
        actions = torch.where(mask.gather(2, actions.unsqueeze(2)).squeeze(2), actions, 0)
        actions = torch.where(world.done.unsqueeze(1), 0, actions)
        self.decisions += int(active.sum())
        return ExecOutput(actions, torch.full((B, N), REACTIVE, dtype=torch.int8, device=world.device))

    def _evaluate_nodes(self, trees, nodes, pos, ctx) -> tuple[np.ndarray, np.ndarray]:
        """Observations of the planned agents of `trees` [K] at node nodes[k] of pos [T, C, 3],
        one policy call: (probs [T, 3, 5] quantised, zero where masked or not evaluated; value
        [T], the values summed over each tree's planned agents)."""
        m_of, agents, world_of, known, dyn_occ, robot_occ, real, goals, visited = ctx
        T = m_of.shape[0]
        S = 2 * self.cfg.obs_radius + 1
        m = m_of[trees]
        tree_of = np.repeat(trees, m)  # one row per (tree, planned agent)
        R = tree_of.size
        slot = np.arange(R, dtype=np.int64) - np.repeat(np.cumsum(m) - m, m)  # 0..m-1 per tree
        win = np.empty((R, 7, S, S), np.float32)
        gv = np.empty((R, 2), np.float32)
        mk = np.empty((R, 5), np.bool_)
        leaf_observations(R, tree_of, slot, nodes[tree_of], agents, world_of, pos, known, dyn_occ,
                          robot_occ, real, goals, visited, self.cfg.obs_radius, win, gv, mk)  # fmt: skip
        p, v = self._evaluate(win, gv, mk)
        probs = np.zeros((T, 3, 5), np.float32)
        probs[tree_of, slot] = p
        value = np.zeros(T, np.float64)
        np.add.at(value, tree_of, v)
        return probs, value

    def _rollout(self, new, leaf, probs, value, pos, best, blocked, fields, world, rnd, ctx):
        """Value of each new leaf by a policy rollout of `rollout_steps` joint steps: the
        discounted progress rewards plus gamma^L times the value head at the last state; the
        first step samples from `probs`, the leaf's evaluation."""
        c = self.cfg
        m_of, agents, world_of, _, _, robot_occ, real, _, _ = ctx
        T = m_of.shape[0]
        on = np.zeros(T, np.bool_)
        on[new] = True
        rows = np.arange(T)
        rpos = pos[rows, leaf.clip(0)].copy()  # [T, 3]
        rbest = best[rows, leaf.clip(0)].copy()
        ret = np.zeros(T, np.float64)
        disc = 1.0
        step_reward = np.zeros(T, np.float64)
        world_id = world.world_id.cpu().numpy().astype(np.int64)
        t = world.t.cpu().numpy().astype(np.int64)  # [B]: keys use each world's own step
        for s in range(c.rollout_steps):
            rollout_step(on, m_of, agents, world_of, blocked, robot_occ, real, fields, rpos, rbest,
                         probs, self.seed, world_id, t, rnd, s, c.random_action_chance,
                         c.progress_reward, world.H, world.W, step_reward)  # fmt: skip
            ret += disc * step_reward
            disc *= c.gamma
            probs, v = self._evaluate_nodes(new, np.zeros(T, np.int64), rpos[:, None], ctx)
        return np.where(on, ret + disc * v, value)
