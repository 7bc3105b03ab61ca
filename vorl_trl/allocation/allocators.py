"""The allocators of docs/spec.md section 3, each with its config dataclass (field `name` = registry
key).

All work on a `Round` (frontier lists and BFS distances d(x_i, f), see `base`); only the robots
due in the round get a new goal, and a robot with no reachable frontier gets (-1, -1).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from vorl_trl.allocation.base import (
    FrontierAllocator,
    Round,
    nearest_index,
)
from vorl_trl.allocation.config import (  # noqa: F401 - re-exported
    AuctionAllocatorConfig,
    CoupledAllocatorConfig,
    ExploreLiteAllocatorConfig,
    GreedyAllocatorConfig,
    HungarianAllocatorConfig,
    VoronoiAllocatorConfig,
)
from vorl_trl.allocation.frontiers import frontier_clusters
from vorl_trl.allocation.scoring import (
    coupled_score,
    fidelity_weights,
    repulsion_at,
    repulsion_kernel,
    segment_best,
    segment_minmax_normalize,
    utility,
)
from vorl_trl.env.world import World
from vorl_trl.planning.bfs import (
    UNREACHABLE,
    frontier_distances,
    voronoi_distances,
    window_distances,
)

_INT_MAX = torch.iinfo(torch.int64).max


# --------------------------------------------------------------------------- greedy


class GreedyAllocator(FrontierAllocator):
    nearest_only = True

    def choose(self, rnd: Round) -> torch.Tensor:
        return nearest_index(rnd.d, rnd.reach)


# --------------------------------------------------------------------------- hungarian


def hungarian_assign(cost: np.ndarray, feasible: np.ndarray) -> np.ndarray:
    """One-to-one assignment of rows to columns minimizing the total cost over feasible pairs.

    cost, feasible [R, F]. Returns the column of each row [R] (-1 when the row got none: more rows
    than columns, or no feasible column left). Infeasible pairs cost more than any set of
    feasible ones, so the matching first maximizes the number of feasible pairs.
    """
    R, F = cost.shape
    out = np.full(R, -1, dtype=np.int64)
    if R == 0 or F == 0 or not feasible.any():
        return out
    big = 2.0 * (np.abs(cost[feasible]).max() + 1.0) * (min(R, F) + 1)
    rows, cols = linear_sum_assignment(np.where(feasible, cost, big))
    ok = feasible[rows, cols]
    out[rows[ok]] = cols[ok]
    return out


class HungarianAllocator(FrontierAllocator):
    def choose(self, rnd: Round) -> torch.Tensor:
        world, need, fr = rnd.world, rnd.need, rnd.fr
        u = utility(world.known, fr.cells, world.cfg.sense_radius)  # [B, F]
        cost = rnd.d.float() - self.cfg.utility_weight * u.unsqueeze(1)  # [B, N, F]
        feas = rnd.reach & need.unsqueeze(2)
        avail = fr.valid & ~rnd.held()
        cost_np, feas_np = cost.cpu().numpy(), feas.cpu().numpy()
        need_np, avail_np = need.cpu().numpy(), avail.cpu().numpy()
        index = np.full(need_np.shape, -1, dtype=np.int64)
        # scipy solves one world at a time: the only loop over worlds, over those with robots due.
        for b in np.flatnonzero(need_np.any(1)):
            rows, cols = np.flatnonzero(need_np[b]), np.flatnonzero(avail_np[b])
            sub = np.ix_(rows, cols)
            col = hungarian_assign(cost_np[b][sub], feas_np[b][sub])
            got = col >= 0
            index[b, rows[got]] = cols[col[got]]
        index = torch.from_numpy(index).to(need.device)
        shared = torch.where(feas, cost, torch.inf).argmin(-1)  # cheapest reachable, any holder
        left = (index < 0) & feas.any(-1)
        return torch.where(left, shared, index)


# --------------------------------------------------------------------------- auction


def window_overlap(cells: torch.Tensor, won: torch.Tensor, radius: int) -> torch.Tensor:
    """Share of the Chebyshev-`radius` window of each cell [B, F, 2] covered by the window of
    won [B, K, 2]. Returns [B, K, F] in [0, 1]."""
    S = 2 * radius + 1
    gap = (cells.unsqueeze(1) - won.unsqueeze(2)).abs()  # [B, K, F, 2]
    return ((S - gap).clamp_min(0).prod(-1).float()) / (S * S)


class AuctionAllocator(FrontierAllocator):
    def choose(self, rnd: Round) -> torch.Tensor:
        world, need, fr = rnd.world, rnd.need, rnd.fr
        B, N, F = rnd.d.shape
        dev = need.device
        radius = self.cfg.discount_radius
        radius = world.cfg.sense_radius if radius is None else radius
        u = utility(world.known, fr.cells, world.cfg.sense_radius)  # [B, F]
        keep = ~need & (world.goals[..., 0] >= 0)  # goals already sold
        cover = window_overlap(fr.cells, world.goals, radius) * keep.unsqueeze(2)  # [B, N, F]
        u = u * (1.0 - cover).prod(1)
        avail = fr.valid & ~rnd.held()  # [B, F] unsold
        bi, ii = need.nonzero(as_tuple=True)  # one row per due robot, ordered by (world, robot)
        reach = rnd.reach[bi, ii]  # [M, F]
        d = rnd.d[bi, ii].float()
        pending = reach.any(1)  # [M]
        choice = torch.full((bi.shape[0],), -1, dtype=torch.long, device=dev)
        big = torch.iinfo(torch.int64).max
        while bool(pending.any()):  # one sale per world and round; at most N rounds
            pr = pending.nonzero().squeeze(1)  # [P] bidders
            wb = bi[pr]
            open_ = reach[pr] & avail[wb]
            allowed = torch.where(open_.any(1, keepdim=True), open_, reach[pr])  # sold out: share
            bid = torch.where(allowed, self.cfg.utility_weight * u[wb] - d[pr], -torch.inf)
            top, f = bid.max(1)  # each bidder's best frontier (ties: the lower index)
            best = torch.full((B,), -torch.inf, device=dev).scatter_reduce(0, wb, top, "amax")
            key = torch.where(top == best[wb], pr, big)  # the world's highest bid, lower robot
            win = torch.full((B,), big, dtype=torch.long, device=dev).scatter_reduce(
                0, wb, key, "amin"
            )
            sold = win < big
            rows, wins = sold.nonzero().squeeze(1), win[sold]  # worlds with a sale, winning rows
            got = f[torch.searchsorted(pr, wins)]
            choice[wins] = got
            pending[wins] = False
            avail[rows, got] = False
            won = fr.cells[rows, got].unsqueeze(1)  # [K, 1, 2]
            u[rows] = u[rows] * (1.0 - window_overlap(fr.cells[rows], won, radius)[:, 0])
        index = torch.full((B, N), -1, dtype=torch.long, device=dev)
        index[bi, ii] = choice
        return index


# --------------------------------------------------------------------------- explore_lite


class ExploreLiteAllocator(FrontierAllocator):
    def choose(self, rnd: Round) -> torch.Tensor:
        world, fr = rnd.world, rnd.fr
        B, N, F = rnd.d.shape
        dev = rnd.d.device
        lab, C = frontier_clusters(world.frontier, fr)  # [B, F] in 0..C (0 = padding)
        valid = fr.valid.long()
        r, c = fr.cells[..., 0], fr.cells[..., 1]  # [B, F]
        size = torch.zeros(B, C + 1, dtype=torch.long, device=dev).scatter_add_(1, lab, valid)
        sum_r = torch.zeros_like(size).scatter_add_(1, lab, r * valid)
        sum_c = torch.zeros_like(size).scatter_add_(1, lab, c * valid)
        # size^2 * squared distance to the centroid: exact in integers, ordered like the distance
        # within a cluster; the list index breaks ties.
        n = size.gather(1, lab)
        key = ((n * r - sum_r.gather(1, lab)) ** 2 + (n * c - sum_c.gather(1, lab)) ** 2) * F
        key = key + torch.arange(F, device=dev)  # [B, F]
        lab_n = lab.unsqueeze(1).expand(B, N, F)
        key_n = torch.where(rnd.reach, key.unsqueeze(1), _INT_MAX)
        goal_key = torch.full((B, N, C + 1), _INT_MAX, dtype=torch.long, device=dev)
        goal_key.scatter_reduce_(2, lab_n, key_n, reduce="amin")
        pos = world.robot_pos.unsqueeze(2)  # [B, N, 1, 2]
        e2 = ((fr.cells.unsqueeze(1) - pos) ** 2).sum(-1)  # [B, N, F]
        e2 = torch.where(fr.valid.unsqueeze(1), e2, _INT_MAX)
        near = torch.full((B, N, C + 1), _INT_MAX, dtype=torch.long, device=dev)
        near.scatter_reduce_(2, lab_n, e2, reduce="amin")
        cost = (
            self.cfg.potential_scale * near.double().sqrt()
            - self.cfg.gain_scale * size.unsqueeze(1)
        )
        ok = (goal_key < _INT_MAX) & (size >= self.cfg.min_frontier_size).unsqueeze(1)
        ok[..., 0] = False
        best = torch.where(ok, cost, torch.inf).argmin(-1, keepdim=True)  # ties: lower label
        index = goal_key.gather(2, best).squeeze(2) % F
        return torch.where(ok.any(-1), index, -1)


# --------------------------------------------------------------------------- voronoi / coupled


class CoupledAllocator(FrontierAllocator):
    uses_fidelity = True

    def sources(self, world: World, need: torch.Tensor) -> None:
        return None  # one multi-source search per world instead (see `choose`)

    def choose(self, rnd: Round) -> torch.Tensor:
        cfg, world, fr = self.cfg, rnd.world, rnd.fr
        B, N, dev = world.B, world.N, world.device
        free = world.traversable()
        bi, ii = rnd.need.nonzero(as_tuple=True)  # one row per due robot: [M]
        M = bi.shape[0]
        row = torch.full((B, N), -1, dtype=torch.long, device=dev)
        row[bi, ii] = torch.arange(M, device=dev)
        # Candidates as a flat list of (row, frontier) pairs: a robot's Voronoi cell, where its
        # distance is the multi-source one (no robot is nearer), else all of F_t it reaches.
        worlds = rnd.need.any(1, keepdim=True).expand(B, N)
        dist, owner = voronoi_distances(free, world.robot_pos, worlds, fr.flat, fr.valid)
        ob, pf = (owner >= 0).nonzero(as_tuple=True)
        pm = row[ob, owner[ob, pf]]
        keep = pm >= 0
        pm, pf, pd = pm[keep], pf[keep], dist[ob[keep], pf[keep]]
        empty = torch.ones(M, dtype=torch.bool, device=dev)
        empty[pm] = False
        if bool(empty.any()):
            alone = torch.zeros(B, N, dtype=torch.bool, device=dev)
            alone[bi[empty], ii[empty]] = True
            full = frontier_distances(free, world.robot_pos, alone, fr.flat, fr.valid)
            em = empty.nonzero().squeeze(1)
            de = full[bi[em], ii[em]]  # [E, F]
            ek, ef = (de < UNREACHABLE).nonzero(as_tuple=True)
            pm, pf, pd = torch.cat((pm, em[ek])), torch.cat((pf, ef)), torch.cat((pd, de[ek, ef]))
        pb, pi = bi[pm], ii[pm]
        u = utility(world.known, fr.cells, world.cfg.sense_radius)[pb, pf]  # [P]
        R = cfg.repulsion_radius
        every = torch.ones(B, N, dtype=torch.bool, device=dev)
        k_pos = repulsion_kernel(window_distances(free, world.robot_pos, every, R), R, cfg.sigma_x)
        has_goal = world.goals[..., 0] >= 0
        k_goal = repulsion_kernel(window_distances(free, world.goals, has_goal, R), R, cfg.sigma_g)
        r = repulsion_at(
            k_pos, k_goal, world.robot_pos, world.goals, fr.cells, fr.flat, fr.valid,
            (pb, pi, pf), cfg.beta, (world.H, world.W),
        )  # fmt: skip
        p = rnd.fidelity[bi, ii] if self.uses_fidelity else torch.ones(M, device=dev)
        lam, rho = fidelity_weights(p.clamp(0.0, 1.0), cfg.lambda0, cfg.lambda1, cfg.rho0, cfg.rho1)
        norm = lambda x: segment_minmax_normalize(x, pm, M)  # over each robot's candidates
        phi = coupled_score(norm(u), norm(pd), norm(r), lam[pm], rho[pm])
        index = torch.full((B, N), -1, dtype=torch.long, device=dev)
        index[bi, ii] = segment_best(phi, pm, pf, M)
        return index


class VoronoiAllocator(CoupledAllocator):
    uses_fidelity = False
