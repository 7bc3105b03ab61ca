"""The allocators on hand-made states, Hungarian against brute force, and the round's helpers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hand_worlds import hand_world
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from vorl_trl.allocation import (
    ALLOCATORS,
    AuctionAllocator,
    AuctionAllocatorConfig,
    ExploreLiteAllocator,
    ExploreLiteAllocatorConfig,
    GreedyAllocator,
    HungarianAllocator,
)
from vorl_trl.allocation.allocators import hungarian_assign, window_overlap
from vorl_trl.allocation.base import approach_goals, observe_dynamic_marks
from vorl_trl.allocation.frontiers import frontier_cells, frontier_clusters
from vorl_trl.allocation.scoring import voronoi_partition
from vorl_trl.env import EnvConfig, World
from vorl_trl.env.goals import GoalProvider
from vorl_trl.planning import UNREACHABLE
from vorl_trl.planning.bfs import frontier_distances, voronoi_distances

NAMES = ["greedy", "hungarian", "auction", "explore_lite", "voronoi", "coupled"]


def assign_all(alloc, world):
    need = torch.ones(world.B, world.N, dtype=torch.bool)
    return alloc.assign(world, need, torch.ones(world.B, world.N))[0].tolist()


def test_registry__names_classes_and_configs_agree():
    assert ALLOCATORS.names() == sorted([*NAMES, "nearest"])
    for name in NAMES:
        cls, config = ALLOCATORS.cls(name), ALLOCATORS.config(name)
        assert issubclass(cls, GoalProvider) and config().name == name
        assert cls.__name__.lower() == name.replace("_", "") + "allocator"
        built = ALLOCATORS.build(config(), reassign_every=7, seed=0)
        assert type(built) is cls and built.reassign_every == 7 and type(cls().cfg) is config


# ---------------------------------------------------------------- hungarian


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), R=st.integers(1, 4), extra=st.integers(0, 2))
def test_hungarian_assign__equals_brute_force(seed, R, extra):
    rng = np.random.default_rng(seed)
    F = R + extra
    cost = rng.integers(-5, 20, size=(R, F)).astype(float)
    feasible = rng.random((R, F)) < 0.8
    col = hungarian_assign(cost, feasible)
    assert len(set(col[col >= 0].tolist())) == int((col >= 0).sum())  # one-to-one
    assert all(feasible[r, c] for r, c in enumerate(col) if c >= 0)

    def score(cols):  # (matched pairs, -cost): more feasible pairs first, then cheaper
        pairs = [(r, c) for r, c in enumerate(cols) if feasible[r, c]]
        return len(pairs), -sum(cost[r, c] for r, c in pairs)

    best = max(score(p) for p in itertools.permutations(range(F), R))
    got = (int((col >= 0).sum()), -sum(cost[r, c] for r, c in enumerate(col) if c >= 0))
    assert got == pytest.approx(best)


def test_hungarian_assign__more_rows_than_columns_leaves_rows_out():
    col = hungarian_assign(np.array([[1.0], [0.0], [2.0]]), np.ones((3, 1), dtype=bool))
    assert col.tolist() == [-1, 0, -1]


# ---------------------------------------------------------------- hand-made corridors

CORRIDOR = ["#########", "?.......?", "#########"]  # frontiers (1,1) and (1,7), u = 1 each


def test_greedy__nearest_by_bfs_ties_to_lower_cell():
    world = hand_world(CORRIDOR, [(1, 3), (1, 4)])
    # robot 0: (1,1) at 2; robot 1: both at 3 -> the lower flat cell (1,1); uncoordinated
    assert assign_all(GreedyAllocator(), world) == [[1, 1], [1, 1]]


def test_hungarian__spreads_robots():
    world = hand_world(CORRIDOR, [(1, 3), (1, 4)])
    # cost d - u: robot 0 (1, 3), robot 1 (2, 2): the matching 1 + 2 beats 3 + 2
    assert assign_all(HungarianAllocator(), world) == [[1, 1], [1, 7]]


def test_auction__highest_bid_first_then_the_rest():
    world = hand_world(CORRIDOR, [(1, 3), (1, 4)])
    # bids u - d: robot 0 (-1, -3), robot 1 (-2, -2): robot 0 wins (1,1), robot 1 gets (1,7)
    assert assign_all(AuctionAllocator(), world) == [[1, 1], [1, 7]]


POCKET = ["#########", "#??####?#", "#.......#", "#########"]


def test_auction__won_frontier_discounts_its_neighbours():
    # frontiers (2,1) u=2, (2,2) u=2, (2,7) u=1; robots at (2,3), (2,4); R_s = 1
    world = hand_world(POCKET, [(2, 3), (2, 4)])
    # round 1: robot 0 bids 2 - 1 on (2,2) and wins. Discount: (2,1)'s window shares 6/9 of
    # (2,2)'s, so u(2,1) = 2/3 and robot 1 bids 2/3 - 3 < 1 - 3 on (2,7).
    assert assign_all(AuctionAllocator(), world) == [[2, 2], [2, 7]]
    # without the discount robot 1 would take (2,1) (bid -1 > -2)
    no_discount = AuctionAllocator(AuctionAllocatorConfig(discount_radius=-1))
    assert assign_all(no_discount, world) == [[2, 2], [2, 1]]


def test_window_overlap__shares_of_3x3_windows():
    cells = torch.tensor([[[2, 1], [2, 2], [2, 7], [3, 3]]])
    won = torch.tensor([[[2, 2]]])
    assert window_overlap(cells, won, 1)[0, 0].tolist() == pytest.approx([6 / 9, 1.0, 0.0, 4 / 9])


# ---------------------------------------------------------------- explore_lite

# Two clusters: A = (0,2), (1,0), (1,1) (3 cells, centroid (2/3, 1)); B = (0,5), (1,6..11)
# (7 cells, centroid (6/7, 8)). Robot at (4,2): nearest cells at sqrt(10) and 5.
OPEN = ["??....??????", "............", "............", "............", "............"]


def test_explore_lite__cost_and_centroid_goal():
    world = hand_world(OPEN, [(4, 2)], sense_radius=1)
    fr = frontier_cells(world.frontier)
    labels, C = frontier_clusters(world.frontier, fr)
    cells = fr.cells[0].tolist()
    groups = {}
    for cell, lab in zip(cells, labels[0].tolist(), strict=True):
        groups.setdefault(lab, []).append(tuple(cell))
    assert C == 2 and sorted(map(len, groups.values())) == [3, 7]
    # cost A = 3 sqrt(10) - 3 = 6.49 < cost B = 3 * 5 - 7 = 8: A, goal nearest its centroid
    assert assign_all(ExploreLiteAllocator(), world) == [[1, 1]]
    # gain_scale 3: A = 9.49 - 9 > B = 15 - 21: B, goal (1, 8) at the centroid's column
    gain = ExploreLiteAllocator(ExploreLiteAllocatorConfig(gain_scale=3.0))
    assert assign_all(gain, world) == [[1, 8]]
    # min_frontier_size 4 drops A
    big = ExploreLiteAllocator(ExploreLiteAllocatorConfig(min_frontier_size=4))
    assert assign_all(big, world) == [[1, 8]]


def test_frontier_clusters__match_scipy_per_world():
    gen = torch.Generator().manual_seed(3)
    frontier = torch.rand(4, 9, 11, generator=gen) < 0.3
    fr = frontier_cells(frontier)
    labels, _ = frontier_clusters(frontier, fr)
    for b in range(4):
        ref, _ = ndimage.label(frontier[b].numpy(), structure=np.ones((3, 3)))
        got = {}
        for k in range(int(fr.valid[b].sum())):
            r, c = fr.cells[b, k].tolist()
            got.setdefault(int(ref[r, c]), set()).add(int(labels[b, k]))
        assert all(len(v) == 1 for v in got.values())  # same partition
        assert len({next(iter(v)) for v in got.values()}) == len(got)


# ---------------------------------------------------------------- shared behaviour


@pytest.mark.parametrize("name", NAMES)
def test_single_frontier__every_robot_shares_it(name):
    rows = ["#######", "#.....?", "#.....#", "#######"]
    world = hand_world(rows, [(1, 1), (2, 2), (2, 4)])
    assert assign_all(ALLOCATORS.cls(name)(), world) == [[1, 5]] * 3


@pytest.mark.parametrize("name", NAMES)
def test_single_robot__gets_a_reachable_frontier(name):
    world = hand_world(CORRIDOR, [(1, 3)])
    assert assign_all(ALLOCATORS.cls(name)(), world) == [[1, 1]]


@pytest.mark.parametrize("name", NAMES)
def test_unreachable__no_goal_and_only_due_robots_change(name):
    rows = ["#########", "?...#...?", "#########"]  # each robot reaches one frontier only
    world = hand_world(rows, [(1, 2), (1, 6)], goals=[(1, 1), (-1, -1)])
    need = torch.tensor([[False, True]])  # robot 0 is not due: assign leaves it out
    new = ALLOCATORS.cls(name)().assign(world, need, torch.ones(1, 2))
    assert new[0].tolist() == [[-1, -1], [1, 7]]
    enclosed = hand_world(["#####", "#.#.?", "#####"], [(1, 1)])
    assert assign_all(ALLOCATORS.cls(name)(), enclosed) == [[-1, -1]]


def test_update__reassigns_only_due_robots():
    world = hand_world(CORRIDOR, [(1, 3), (1, 4)], goals=[(1, 7), (-1, -1)])
    world.t[:] = 3  # not a periodic round: robot 0 keeps (1,7), robot 1 has none
    goals = GreedyAllocator(reassign_every=10).update(world)
    assert goals[0].tolist() == [[1, 7], [1, 1]]


def test_approach_goals__goes_next_to_the_mark_in_the_way():
    rows = ["#######", "#..#..?", "#######"]  # (1,3) occupied; the frontier (1,5) lies past it
    world = hand_world(rows, [(1, 1)])
    marks = torch.zeros(1, 3, 7, dtype=torch.bool)
    assert assign_all(GreedyAllocator(), world) == [[-1, -1]]
    fr = frontier_cells(world.frontier)
    robots = torch.ones(1, 1, dtype=torch.bool)
    # (1,3) is static: no path through known cells... but unknown cells count: none here
    assert approach_goals(world, robots, fr, marks)[0].tolist() == [[-1, -1]]
    marks[0, 1, 3] = True  # a dynamic obstacle was last seen there
    assert approach_goals(world, robots, fr, marks)[0].tolist() == [[1, 2]]


def test_approach_goal__kept_until_reached_or_the_periodic_round():
    rows = ["#######", "#..#..?", "#######"]  # cut off from the frontier (1,5) by a mark at (1,3)
    world = hand_world(rows, [(1, 1)])
    alloc = GreedyAllocator(reassign_every=10)
    alloc.dyn_marks = torch.zeros(1, 3, 7, dtype=torch.bool)
    alloc.dyn_marks[0, 1, 3] = True
    need = torch.ones(1, 1, dtype=torch.bool)
    world.goals = alloc.assign(world, need, torch.ones(1, 1))
    assert world.goals[0].tolist() == [[1, 2]] and alloc.approaching.all()
    world.t[:] = 3  # not a frontier, yet not due: no recomputation on every step
    assert not alloc.due(world).any()
    world.t[:] = 10  # the periodic round
    assert alloc.due(world).all()
    world.t[:] = 3
    world.robot_pos[:] = torch.tensor([1, 2])  # reached
    assert alloc.due(world).all()


def test_observe_dynamic_marks__window_takes_what_is_seen_now():
    cfg = EnvConfig(size=9, robots=1, dynamic_obstacles=1, map="empty", sense_radius=1)
    world = World(cfg, 1, seed=0)
    world.place(torch.tensor([[[4, 4]]]), torch.tensor([[[4, 5]]]))
    marks = observe_dynamic_marks(world, None)
    assert marks[0].nonzero().tolist() == [[4, 5]]
    world.dyn_pos = torch.tensor([[[0, 0]]])  # moved out of view: the mark stays until seen
    world.robot_pos = torch.tensor([[[7, 7]]])
    world.t[:] = 1
    assert observe_dynamic_marks(world, marks)[0].nonzero().tolist() == [[4, 5]]
    world.robot_pos = torch.tensor([[[4, 4]]])
    assert not observe_dynamic_marks(world, marks).any()


@pytest.mark.parametrize("name", NAMES)
def test_batched__equals_one_world_at_a_time(name):
    cfg = EnvConfig(size=16, robots=3, dynamic_obstacles=0)
    world = World(cfg, 4, seed=5)
    alloc = ALLOCATORS.cls(name)()
    need = torch.ones(4, 3, dtype=torch.bool)
    fid = torch.rand(4, 3, generator=torch.Generator().manual_seed(0))
    batched = alloc.assign(world, need, fid)
    for b in range(4):
        one = World(cfg, 1, seed=5, world_offset=b)
        assert torch.equal(alloc.assign(one, need[b : b + 1], fid[b : b + 1])[0], batched[b])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_frontier_distances__numba_equals_torch(seed):
    gen = torch.Generator().manual_seed(seed)
    B, K, H, W = 3, 4, 9, 11
    free = torch.rand(B, H, W, generator=gen) > 0.3
    src = torch.stack(
        (torch.randint(0, H, (B, K), generator=gen), torch.randint(0, W, (B, K), generator=gen)), -1
    )
    valid = torch.rand(B, K, generator=gen) > 0.2
    fr = frontier_cells(free & (torch.rand(B, H, W, generator=gen) < 0.3))
    a = frontier_distances(free, src, valid, fr.flat, fr.valid, backend="numba")
    b = frontier_distances(free, src, valid, fr.flat, fr.valid, backend="torch")
    assert torch.equal(a, b)
    assert (a[~valid] == UNREACHABLE).all()


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), K=st.integers(1, 5))
def test_voronoi_distances__one_search_equals_per_robot_partition(seed, K):
    gen = torch.Generator().manual_seed(seed)
    B, H, W = 3, 9, 11
    free = torch.rand(B, H, W, generator=gen) > 0.3
    src = torch.stack(
        (torch.randint(0, 3, (B, K), generator=gen), torch.randint(0, 3, (B, K), generator=gen)), -1
    )
    valid = torch.rand(B, K, generator=gen) > 0.2
    fr = frontier_cells(free & (torch.rand(B, H, W, generator=gen) < 0.3))
    d = frontier_distances(free, src, valid, fr.flat, fr.valid)
    owner = voronoi_partition(d, fr.valid)
    for backend in ("numba", "torch"):
        dist, got = voronoi_distances(free, src, valid, fr.flat, fr.valid, backend=backend)
        assert torch.equal(got, owner)  # sources crowd a 3x3 corner: many ties and shared cells
        assert torch.equal(dist, torch.where(owner >= 0, d.amin(1), UNREACHABLE))


def test_frontier_distances__nearest_only_keeps_the_nearest():
    gen = torch.Generator().manual_seed(0)
    free = torch.rand(4, 12, 12, generator=gen) > 0.3
    src = torch.randint(0, 12, (4, 3, 2), generator=gen)
    valid = torch.ones(4, 3, dtype=torch.bool)
    fr = frontier_cells(free & (torch.rand(4, 12, 12, generator=gen) < 0.2))
    full = frontier_distances(free, src, valid, fr.flat, fr.valid)
    near = frontier_distances(free, src, valid, fr.flat, fr.valid, nearest_only=True)
    nearest = full.amin(-1, keepdim=True)
    at_min = (full == nearest) & (nearest < UNREACHABLE)
    assert torch.equal(torch.where(at_min, near, 0), torch.where(at_min, full, 0))
    assert ((near == full) | (near == UNREACHABLE)).all()
