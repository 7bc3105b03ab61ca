"""Eq. 3-6 of the paper on a hand-computed 2-robot example, and the scoring helpers' edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hand_worlds import hand_world
from hypothesis import given, settings
from hypothesis import strategies as st

from vorl_trl.allocation import (
    CoupledAllocator,
    CoupledAllocatorConfig,
    VoronoiAllocator,
    VoronoiAllocatorConfig,
)
from vorl_trl.allocation.frontiers import frontier_cells
from vorl_trl.allocation.scoring import (
    best_candidate,
    candidate_sets,
    coupled_score,
    fidelity_weights,
    minmax_normalize,
    repulsion,
    repulsion_at,
    repulsion_kernel,
    segment_best,
    segment_minmax_normalize,
    utility,
    voronoi_partition,
)
from vorl_trl.planning import UNREACHABLE, bfs_reference
from vorl_trl.planning.bfs import (
    frontier_distances,
    local_distances,
    window_distances,
)

# The hand example (R_s = 1). Frontiers in flat order: (0,1) (0,4) (1,1) (1,4) (2,2) (2,3).
ROWS = ["?....?", "?....?", "??..??"]
ROBOTS = [(0, 2), (1, 3)]
GOALS = [(-1, -1), (1, 4)]  # robot 0 has no previous goal
FRONTIERS = [(0, 1), (0, 4), (1, 1), (1, 4), (2, 2), (2, 3)]
U = [2, 2, 4, 4, 1, 1]  # unknown cells in each 3x3 window
D0 = [1, 2, 2, 3, 2, 3]  # BFS distances from robot 0
D1 = [3, 2, 2, 1, 2, 1]  # from robot 1
DG1 = [4, 1, 3, 0, 3, 2]  # from robot 1's previous goal (1, 4)
E = math.exp


def example():
    world = hand_world(ROWS, ROBOTS, GOALS)
    fr = frontier_cells(world.frontier)
    d = frontier_distances(
        world.known == 1, world.robot_pos, torch.ones(1, 2, dtype=torch.bool), fr.flat
    )
    return world, fr, d


def test_example__frontiers_utility_and_distances():
    world, fr, d = example()
    assert fr.cells[0].tolist() == [list(f) for f in FRONTIERS]
    assert utility(world.known, fr.cells, 1)[0].tolist() == U
    assert d[0].tolist() == [D0, D1]


def test_repulsion__hand_computed_two_robots():
    world, fr, d = example()
    free = world.known == 1
    d_pos = local_distances(free, world.robot_pos, torch.ones(1, 2, dtype=torch.bool), fr.cells, 3)
    d_goal = local_distances(free, world.goals, world.goals[..., 0] >= 0, fr.cells, 3)
    # within R_u = 3 the windowed distances are the BFS ones; beyond it they are UNREACHABLE
    assert d_pos[0, 1].tolist() == D1
    assert d_goal[0, 1].tolist() == [UNREACHABLE if x > 3 else x for x in DG1]
    assert (d_goal[0, 0] == UNREACHABLE).all()  # no previous goal: no target term
    r = repulsion(d_pos, d_goal, 3, 2.0, 2.0, 1.0)[0]
    # robot 0 is repelled by robot 1 (pose and previous goal), N - 1 = 1
    expect0 = [
        (E(-x / 2) if x <= 3 else 0.0) + (E(-g / 2) if g <= 3 else 0.0)
        for x, g in zip(D1, DG1, strict=True)
    ]
    # robot 1 only by robot 0's pose (robot 0 has no goal)
    expect1 = [E(-x / 2) if x <= 3 else 0.0 for x in D0]
    assert r[0].tolist() == pytest.approx(expect0, abs=1e-6)
    assert r[1].tolist() == pytest.approx(expect1, abs=1e-6)


def test_voronoi_allocator__hand_computed_phi_and_argmax():
    world, fr, d = example()
    owner = voronoi_partition(d, fr.valid)[0].tolist()
    assert owner == [0, 0, 0, 1, 0, 1]  # (0,4), (1,1), (2,2) are ties at 2: robot 0
    # Robot 0's candidates (0,1) (0,4) (1,1) (2,2): u 2 2 4 1, d 1 2 2 2,
    # r = e^-1.5, e^-1 + e^-.5, e^-1 + e^-1.5, e^-1 + e^-1.5.
    u_n = np.array([1 / 3, 1 / 3, 1.0, 0.0])
    d_n = np.array([0.0, 1.0, 1.0, 1.0])
    r = np.array([E(-1.5), E(-1) + E(-0.5), E(-1) + E(-1.5), E(-1) + E(-1.5)])
    r_n = (r - r.min()) / (r.max() - r.min())
    need = torch.ones(1, 2, dtype=torch.bool)
    for lam, rho in ((0.5, 0.5), (0.1, 0.5)):
        phi = u_n - lam * d_n - rho * r_n
        expect0 = [FRONTIERS[k] for k in (0, 1, 2, 4)][int(np.argmax(phi))]
        cfg = VoronoiAllocatorConfig(lambda0=lam, rho0=rho, lambda1=5.0, rho1=5.0)
        goals = VoronoiAllocator(cfg).assign(world, need, torch.zeros(1, 2))  # p ignored
        # robot 1: candidates (1,4), (2,3) with u 4, 1, d constant, r constant -> (1,4)
        assert goals[0].tolist() == [list(expect0), [1, 4]]
    assert expect0 == (1, 1)  # lambda0 = 0.1 lets the utility win over distance


def test_coupled_allocator__fidelity_raises_the_distance_weight():
    world, _, _ = example()
    need = torch.ones(1, 2, dtype=torch.bool)
    cfg = CoupledAllocatorConfig(lambda0=0.1, lambda1=0.8, rho0=0.5, rho1=0.0)
    alloc = CoupledAllocator(cfg)
    # p = 1: lambda = 0.1 -> (1,1) (as for voronoi); p = 0.5: lambda = 0.5 -> (0,1)
    assert alloc.assign(world, need, torch.ones(1, 2))[0, 0].tolist() == [1, 1]
    assert alloc.assign(world, need, torch.full((1, 2), 0.5))[0, 0].tolist() == [0, 1]


def test_fidelity_weights__eq6():
    lam, rho = fidelity_weights(torch.tensor([1.0, 0.0, 0.25]), 0.5, 1.0, 0.2, 2.0)
    assert lam.tolist() == pytest.approx([0.5, 1.5, 1.25])
    assert rho.tolist() == pytest.approx([0.2, 2.2, 1.7])


def test_coupled_score__eq4():
    u = torch.tensor([[1.0, 0.0]])
    d = torch.tensor([[0.5, 0.0]])
    r = torch.tensor([[1.0, 0.5]])
    phi = coupled_score(u, d, r, torch.tensor([2.0]), torch.tensor([0.5]))
    assert phi.tolist() == [[pytest.approx(1 - 1 - 0.5), pytest.approx(-0.25)]]


def test_minmax_normalize__constant_vector_is_zero():
    x = torch.tensor([[3.0, 3.0, 3.0], [1.0, 2.0, 5.0]])
    mask = torch.tensor([[True, True, False], [True, False, True]])
    out = minmax_normalize(x, mask)
    assert out[0].tolist() == [0.0, 0.0, 0.0]
    assert out[1].tolist() == [0.0, 0.0, 1.0]  # over the set {1, 5}; 0 outside it
    assert minmax_normalize(x, torch.zeros_like(mask)).abs().sum() == 0  # empty set


def test_voronoi_partition__ties_go_to_the_lower_index():
    d = torch.tensor([[[2, 1, UNREACHABLE, 4], [2, 3, UNREACHABLE, 1], [1, 1, UNREACHABLE, 4]]])
    owner = voronoi_partition(d, torch.ones(1, 4, dtype=torch.bool))
    assert owner.tolist() == [[2, 0, -1, 1]]


def test_candidate_sets__empty_cell_picks_from_all_reachable():
    d = torch.tensor([[[1, 1, 5], [2, 2, UNREACHABLE]]])  # robot 1 owns nothing
    valid = torch.ones(1, 3, dtype=torch.bool)
    owner = voronoi_partition(d, valid)
    cand = candidate_sets(d, owner.unsqueeze(1), torch.arange(2).view(1, 2), valid.unsqueeze(1))
    assert cand[0].tolist() == [[True, True, True], [True, True, False]]


def test_best_candidate__ties_to_lower_index_and_empty():
    score = torch.tensor([[0.5, 0.7, 0.7], [1.0, 2.0, 3.0]])
    mask = torch.tensor([[True, True, True], [False, False, False]])
    assert best_candidate(score, mask).tolist() == [1, -1]


def test_repulsion__single_robot_is_zero():
    d = torch.zeros(2, 1, 4, dtype=torch.int32)
    assert repulsion(d, d, 3, 1.0, 1.0, 1.0).abs().sum() == 0


def _random_known(gen, B, H, W):
    u = torch.rand(B, H, W, generator=gen)
    return torch.where(u < 0.25, 2, torch.where(u < 0.45, 0, 1)).to(torch.int8)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.integers(1, 3))
def test_utility__matches_brute_force(seed, radius):
    gen = torch.Generator().manual_seed(seed)
    known = _random_known(gen, 2, 7, 9)
    cells = torch.stack(torch.meshgrid(torch.arange(7), torch.arange(9), indexing="ij"), -1)
    cells = cells.view(1, -1, 2).expand(2, -1, 2)
    u = utility(known, cells, radius)
    for b in range(2):
        for k, (r, c) in enumerate(cells[b].tolist()):
            win = known[b, max(r - radius, 0) : r + radius + 1, max(c - radius, 0) : c + radius + 1]
            assert u[b, k] == (win == 0).sum()


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.integers(1, 4))
def test_local_distances__equal_bounded_bfs(seed, radius):
    gen = torch.Generator().manual_seed(seed)
    B, K, H, W = 2, 3, 8, 9
    free = torch.rand(B, H, W, generator=gen) > 0.3
    src = torch.stack(
        (torch.randint(0, H, (B, K), generator=gen), torch.randint(0, W, (B, K), generator=gen)), -1
    )
    valid = torch.rand(B, K, generator=gen) > 0.2
    cells = torch.stack(torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij"), -1)
    cells = cells.view(1, -1, 2).expand(B, -1, 2)
    got = local_distances(free, src, valid, cells, radius)
    for b in range(B):
        for k in range(K):
            ref = bfs_reference(free[b].numpy(), tuple(src[b, k].tolist())).reshape(-1)
            ref = (
                np.where(ref <= radius, ref, UNREACHABLE)
                if valid[b, k]
                else np.full_like(ref, UNREACHABLE)
            )
            assert got[b, k].tolist() == ref.tolist()


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), N=st.integers(1, 5))
def test_repulsion_at__equals_dense_eq5(seed, N):
    gen = torch.Generator().manual_seed(seed)
    B, H, W, R = 2, 8, 9, 3
    free = torch.rand(B, H, W, generator=gen) > 0.25
    pos = torch.stack(
        (torch.randint(0, H, (B, N), generator=gen), torch.randint(0, W, (B, N), generator=gen)), -1
    )
    goals = torch.stack(
        (torch.randint(0, H, (B, N), generator=gen), torch.randint(0, W, (B, N), generator=gen)), -1
    )
    goals[torch.rand(B, N, generator=gen) < 0.3] = -1
    fr = frontier_cells(torch.rand(B, H, W, generator=gen) < 0.4)
    has = goals[..., 0] >= 0
    every = torch.ones(B, N, dtype=torch.bool)
    dense = repulsion(
        local_distances(free, pos, every, fr.cells, R), local_distances(free, goals, has, fr.cells, R),
        R, 1.5, 2.5, 0.7,
    )  # fmt: skip
    k_pos = repulsion_kernel(window_distances(free, pos, every, R), R, 1.5)
    k_goal = repulsion_kernel(window_distances(free, goals, has, R), R, 2.5)
    pb, pi, pf = (fr.valid.unsqueeze(1) & every.unsqueeze(2)).nonzero(as_tuple=True)
    got = repulsion_at(
        k_pos, k_goal, pos, goals, fr.cells, fr.flat, fr.valid, (pb, pi, pf), 0.7, (H, W)
    )
    assert torch.allclose(got, dense[pb, pi, pf], atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_segment_versions__equal_dense(seed):
    gen = torch.Generator().manual_seed(seed)
    M, F = 4, 6
    x = torch.randint(0, 4, (M, F), generator=gen).float()  # small ints: ties and constant rows
    mask = torch.rand(M, F, generator=gen) < 0.6
    seg, item = mask.nonzero(as_tuple=True)
    flat = segment_minmax_normalize(x[seg, item], seg, M)
    assert torch.equal(flat, minmax_normalize(x, mask)[seg, item])
    assert segment_best(x[seg, item], seg, item, M).tolist() == best_candidate(x, mask).tolist()


def _dense_coupled(world, need, p, cfg):
    """The allocator written densely from the reference functions, one [B, N, F] tensor each."""
    B, N = need.shape
    fr = frontier_cells(world.frontier)
    free = world.known == 1
    every = torch.ones(B, N, dtype=torch.bool)
    d = frontier_distances(free, world.robot_pos, every, fr.flat, fr.valid)
    owner = voronoi_partition(d, fr.valid)
    cand = candidate_sets(d, owner.unsqueeze(1), torch.arange(N).view(1, N), fr.valid.unsqueeze(1))
    u = utility(world.known, fr.cells, world.cfg.sense_radius).unsqueeze(1).expand(B, N, -1)
    R = cfg.repulsion_radius
    has = world.goals[..., 0] >= 0
    r = repulsion(
        local_distances(free, world.robot_pos, every, fr.cells, R),
        local_distances(free, world.goals, has, fr.cells, R), R, cfg.sigma_x, cfg.sigma_g, cfg.beta,
    )  # fmt: skip
    lam, rho = fidelity_weights(p, cfg.lambda0, cfg.lambda1, cfg.rho0, cfg.rho1)
    phi = coupled_score(
        minmax_normalize(u, cand), minmax_normalize(d, cand), minmax_normalize(r, cand),
        lam.unsqueeze(-1), rho.unsqueeze(-1),
    )  # fmt: skip
    index = torch.where(need, best_candidate(phi, cand), -1)
    picked = fr.cells.gather(1, index.clamp_min(0).unsqueeze(-1).expand(B, N, 2))
    return torch.where((index >= 0).unsqueeze(-1), picked, -1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coupled_allocator__equals_the_dense_reference(seed):
    from vorl_trl.env import EnvConfig, NearestFrontierGoals, World
    from vorl_trl.execution.astar import AstarExecutor

    world = World(EnvConfig(size=24, robots=5, dynamic_obstacles=4), 6, seed=seed)
    from vorl_trl.execution.loop import run_step

    goals, ex = NearestFrontierGoals(), AstarExecutor()
    for _ in range(8):  # a mid-episode map with previous goals and robots near each other
        run_step(world, goals, ex)
    goals.update(world)
    gen = torch.Generator().manual_seed(seed)
    need = torch.rand(6, 5, generator=gen) < 0.7
    p = torch.rand(6, 5, generator=gen)
    cfg = CoupledAllocatorConfig(lambda0=0.7, lambda1=1.3, rho0=0.9, rho1=2.0,
                                 approach_unreachable=False)  # the eq. 3-6 path alone
    got = CoupledAllocator(cfg).assign(world, need, p)
    assert torch.equal(got, _dense_coupled(world, need, p, cfg))
