"""The A* planner branch: shortest-path moves on hand-made maps, infeasibility, tie-break,
teammate avoidance, prioritized moves, and the two backends against each other."""

from __future__ import annotations

import pytest
import torch
from hand_worlds import hand_world
from hypothesis import given, settings
from hypothesis import strategies as st

from vorl_trl.env import EnvConfig, NearestFrontierGoals, World
from vorl_trl.execution.astar import AstarExecutor
from vorl_trl.execution.base import EXECUTORS, PLANNER
from vorl_trl.execution.loop import advance, decide
from vorl_trl.planning import UNREACHABLE, bfs_reference
from vorl_trl.planning.bfs import goal_distances
from vorl_trl.planning.planner import moves_from_distances, plan_step, yield_to_lower

MAZE = [
    ".....#....",
    ".###.#.##.",
    ".#...#..#.",
    ".#.###..#.",
    "?#........",  # an unknown cell off the path keeps a frontier, so the episode goes on
]


def test_registry__astar_is_registered():
    assert EXECUTORS.cls("astar") is AstarExecutor


def test_executor__follows_a_shortest_path_to_the_goal():
    world = hand_world(MAZE, [(0, 0)], [(0, 9)])
    free = (world.known[0] == 1).numpy()
    assert not world.done.any()
    dist = bfs_reference(free, (0, 9))
    start = int(dist[0, 0])
    ex = AstarExecutor()
    for _ in range(start):
        out = ex.act(world)
        assert out.branch.eq(PLANNER).all() and bool(ex.last_ok.all())
        before = tuple(world.robot_pos[0, 0].tolist())
        world.step(out.actions)
        after = tuple(world.robot_pos[0, 0].tolist())
        assert dist[after] == dist[before] - 1  # every move is one cell closer
    assert world.robot_pos[0, 0].tolist() == [0, 9]
    actions, ok, d = plan_step(world)
    assert actions.tolist() == [[0]] and ok.tolist() == [[True]] and d.tolist() == [[0]]


def test_plan_step__no_path_or_no_goal_stays_with_ok_false():
    rows = ["?.#..", "..#..", "..#.."]  # (0,0) unknown: a frontier keeps the episode going
    world = hand_world(rows, [(1, 0), (0, 1)], [(1, 4), (-1, -1)])
    assert not world.done.any()
    actions, ok, d = plan_step(world)
    assert actions.tolist() == [[0, 0]] and ok.tolist() == [[False, False]]
    assert d.tolist() == [[UNREACHABLE, UNREACHABLE]]


def test_plan_step__unknown_and_occupied_cells_are_not_traversed():
    rows = ["...", ".?.", "..."]
    world = hand_world(rows, [(1, 0)], [(1, 2)])  # through (1,1) would be 2; around it is 4
    _, ok, d = plan_step(world)
    assert ok.tolist() == [[True]] and d.tolist() == [[4]]


def test_plan_step__ties_broken_by_action_order():
    # the row of walls with one unknown cell below keeps the episode going, off every path
    world = hand_world(["....."] * 5 + ["?####"], [(2, 2), (4, 4), (0, 4)], [(0, 0), (0, 0), (4, 0)])
    assert not world.done.any()
    actions, _, _ = plan_step(world)
    # (2,2)->(0,0): up and left both closer -> up (1); (4,4)->(0,0): up; (0,4)->(4,0): down (2)
    assert actions.tolist() == [[1, 1, 2]]
    world.goals = torch.tensor([[[2, 0], [4, 0], [0, 4]]])
    actions, _, _ = plan_step(world)
    assert actions.tolist() == [[3, 3, 0]]  # left only, left only, already there


def test_moves_from_distances__strictly_smaller_first_in_order():
    d = torch.tensor(
        [[[3, 3, 2, 2, 4], [0, 1, 1, 1, 1], [UNREACHABLE, 1, 2, 3, 4]]], dtype=torch.int32
    )
    actions, ok, own = moves_from_distances(d)
    assert actions.tolist() == [[2, 0, 0]]
    assert ok.tolist() == [[True, True, False]] and own.tolist() == [[3, 0, UNREACHABLE]]


def test_avoid_robots__teammate_within_sense_radius_is_blocked():
    rows = [".....", ".....", ".....", "####?"]  # (3,4) unknown: a frontier off every path
    # robot 0 at (1,0) to (1,2); robot 1 stands at (1,1), right in the way
    world = hand_world(rows, [(1, 0), (1, 1)], [(1, 2), (1, 1)], sense_radius=1)
    assert not world.done.any()
    plain, _, d_plain = plan_step(world, avoid_robots=False)
    avoid, ok, d_avoid = plan_step(world, avoid_robots=True)
    assert plain[0, 0] == 4 and d_plain[0, 0] == 2  # straight through the teammate's cell
    assert avoid[0, 0] == 1 and ok[0, 0] and d_avoid[0, 0] == 4  # around it (up first)
    # in a corridor there is no way around: no path
    corridor = hand_world([".....", "####?"], [(0, 0), (0, 1)], [(0, 4), (0, 1)])
    assert not corridor.done.any()
    _, ok, _ = plan_step(corridor, avoid_robots=True)
    assert ok.tolist() == [[False, True]]


def test_avoid_robots__far_teammates_are_ignored():
    world = hand_world([".......", "######?"], [(0, 0), (0, 5)], [(0, 6), (0, 5)], sense_radius=1)
    assert not world.done.any()
    _, ok, d = plan_step(world, avoid_robots=True)
    assert ok[0, 0] and d[0, 0] == 6  # teammate 5 cells away, beyond R_s = 1


def test_yield_to_lower__contested_cell_goes_to_lower_index():
    pos = torch.tensor([[[1, 1], [0, 2], [2, 2], [3, 3]]])
    actions = torch.tensor([[4, 2, 1, 1]])  # robots 0, 1, 2 aim at (1,2); 3 at (2,3)
    assert yield_to_lower(pos, actions, 5).tolist() == [[4, 0, 0, 1]]
    # off-grid targets do not alias grid cells
    edge = torch.tensor([[[0, 4], [2, 0]]])  # (0,5) would alias (1,0) on an unpadded grid
    assert yield_to_lower(edge, torch.tensor([[4, 1]]), 5).tolist() == [[4, 1]]


def test_executor__priority_breaks_a_same_cell_deadlock():
    rows = ["...?", "....", "...."]  # (0,3) unknown: a frontier keeps the episode going
    world = hand_world(rows, [(0, 1), (1, 0)], [(2, 1), (1, 2)])  # both want (1,1) first
    blocked = AstarExecutor(priority=False)
    info = world.step(blocked.act(world).actions)
    assert info.blocked.tolist() == [[True, True]]
    out = AstarExecutor().act(world)
    assert out.actions.tolist() == [[2, 0]]


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.sampled_from([None, 1, 2]))
def test_goal_distances__numba_equals_torch(seed, radius):
    gen = torch.Generator().manual_seed(seed)
    B, N, H, W = 3, 4, 9, 10
    free = torch.rand(B, H, W, generator=gen) > 0.3
    pos = torch.stack(
        (torch.randint(0, H, (B, N), generator=gen), torch.randint(0, W, (B, N), generator=gen)), -1
    )
    goals = torch.stack(
        (torch.randint(0, H, (B, N), generator=gen), torch.randint(0, W, (B, N), generator=gen)), -1
    )
    valid = torch.rand(B, N, generator=gen) > 0.2
    a = goal_distances(free, pos, goals, valid, radius, backend="numba")
    b = goal_distances(free, pos, goals, valid, radius, backend="torch")
    assert torch.equal(a[..., 0], b[..., 0])
    closer = b[..., 1:] < b[..., :1]  # exact wherever it matters: closer than the robot
    assert torch.equal(torch.where(closer, a[..., 1:], -1), torch.where(closer, b[..., 1:], -1))
    assert torch.equal(moves_from_distances(a)[0], moves_from_distances(b)[0])


def test_plan_step__done_worlds_do_nothing():
    world = hand_world([".....", "....."], [(0, 0)], [(0, 4)])  # every cell known: explored
    assert world.done.all() and world.success.all()
    actions, ok, _ = plan_step(world)
    assert actions.tolist() == [[0]] and ok.tolist() == [[False]]


@pytest.mark.parametrize("avoid", [False, True])
def test_executor__random_worlds_moves_are_feasible(avoid):
    world = World(EnvConfig(size=20, robots=4, dynamic_obstacles=4), 3, seed=1)
    alloc, ex = NearestFrontierGoals(), AstarExecutor(avoid_robots=avoid)
    for _ in range(30):
        out = decide(world, alloc, ex)
        mask = world.action_mask().gather(2, out.actions.unsqueeze(2)).squeeze(2)
        assert mask.all()
        advance(world, ex, out)


def test_stale_marks__passable_out_of_view_blocked_in_view():
    from vorl_trl.allocation import ALLOCATORS

    rows = ["#########", "........?", "#########"]
    for marks, out_of_view_ok in (("passable", True), ("blocked", False)):
        w = hand_world(rows, [(1, 0)], [(1, 7)], stale_marks=marks)
        w.known[0, 1, 4] = 2  # a dynamic obstacle was seen at (1, 4); no robot sees it now
        w.refresh()
        assert w.stale_marks()[0, 1, 4].item()
        _, ok, dist = plan_step(w)
        assert ok.item() is out_of_view_ok
        assert dist.item() == (7 if out_of_view_ok else UNREACHABLE)
        # the allocator's reachability is the planner's: the frontier (1, 7) behind the mark
        alloc = ALLOCATORS.cls("greedy")(ALLOCATORS.config("greedy")(approach_unreachable=False))
        w.goals.fill_(-1)
        goals = alloc.update(w)
        assert goals[0, 0].tolist() == ([1, 7] if out_of_view_ok else [-1, -1])
    # a mark inside a robot's window is what is seen now: blocked either way
    w = hand_world(rows, [(1, 3)], [(1, 7)], stale_marks="passable")
    w.known[0, 1, 4] = 2
    w.refresh()
    assert not w.stale_marks()[0, 1, 4].item() and not plan_step(w)[1].item()


def test_stale_marks__policy_window_reads_them_as_its_policy_was_trained():
    """A `passable` policy's window shows a stale mark as free (the obstacle channel and the
    goal-distance channel); a `blocked` one, and a mark in view, stay obstacles."""
    from vorl_trl.env.observation import local_observation

    rows = ["#########", "........?", "#########"]
    w = hand_world(rows, [(1, 0)], [(1, 7)], stale_marks="passable")
    w.known[0, 1, 4] = 2  # seen at (1, 4), out of every robot's view now
    w.refresh()
    assert w.known_as("blocked") is w.known
    assert w.known_as("passable")[0, 1, 4].item() == 1 and w.known[0, 1, 4].item() == 2

    def obstacle_at_mark(marks):  # window of radius 5 around (1, 0): the mark is at offset +4
        window, _ = local_observation(w.known_as(marks), w.dyn_pos, w.robot_pos, w.goals, 5, w.visited)
        return window[0, 0, 0, 5, 5 + 4].item(), window[0, 0, 5, 5, 5].item()

    (blocked_obst, blocked_dist), (free_obst, free_dist) = obstacle_at_mark("blocked"), obstacle_at_mark("passable")
    assert blocked_obst == 1.0 and free_obst == 0.0
    assert free_dist < blocked_dist  # the corridor to the goal is open only when the mark is free
    from vorl_trl.execution.policy import EpomPolicy, PolicyConfig
    from vorl_trl.execution.rl_executor import RlExecutor

    for marks, expected in (("blocked", 1.0), ("passable", 0.0)):  # the executor's window
        ex = RlExecutor(net=EpomPolicy(PolicyConfig(stale_marks=marks)))
        assert ex.observation(w)[0][0, 0, 0, 5, 9].item() == expected
    w2 = hand_world(rows, [(1, 3)], [(1, 7)], stale_marks="passable")
    w2.known[0, 1, 4] = 2  # next to the robot: in view, what is seen now
    w2.refresh()
    assert w2.known_as("passable")[0, 1, 4].item() == 2


def test_stale_marks__auto_follows_the_policy_in_training_and_evaluation(tmp_path, monkeypatch):
    from vorl_trl.errors import ConfigError
    from vorl_trl.execution.policy import PolicyConfig, policy_stale_marks
    from vorl_trl.training.config import TrainConfig

    assert TrainConfig().validate().env.stale_marks == "blocked"  # PolicyConfig() trains as the shipped weights were
    cfg = TrainConfig(policy=PolicyConfig(stale_marks="passable")).validate()
    assert cfg.env.stale_marks == "passable"
    bad = TrainConfig(policy=PolicyConfig(stale_marks="passable"))
    bad.env.stale_marks = "blocked"
    with pytest.raises(ConfigError, match="policy.stale_marks"):
        bad.validate()
    assert policy_stale_marks() == "passable"  # the shipped checkpoint reads them as free
    seen = []
    # the evaluation config imports the reader when it needs it (validation imports no torch)
    from vorl_trl.execution import policy as policy_module

    monkeypatch.setattr(policy_module, "policy_stale_marks", lambda path: seen.append(path) or "passable")
    from vorl_trl.evaluation.config import EvalConfig
    from vorl_trl.execution.rl_executor import RlExecutorConfig

    ev = EvalConfig(executor=RlExecutorConfig(checkpoint="x.pt")).validate()
    assert ev.env.stale_marks == "passable" and seen == ["x.pt"]
