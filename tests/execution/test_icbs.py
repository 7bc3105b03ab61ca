"""ICBS (executor=icbs): conflict-free, optimal windowed plans; the executor behind the interface."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from vorl_trl.env import EnvConfig, World
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.rollout import rollout
from vorl_trl.execution.icbs import IcbsExecutor, IcbsExecutorConfig
from vorl_trl.execution.icbs_kernels import BIG, SOLVED, TIMEOUT, bfs_field, solve_world

_DR = (0, -1, 1, 0, 0)
_DC = (0, 0, 0, -1, 1)


def _grid(rows: list[str]) -> tuple[np.ndarray, int, int]:
    H, W = len(rows), len(rows[0])
    return np.array([[ch != "#" for ch in r] for r in rows], dtype=np.uint8).reshape(-1), H, W


def _cell(r: int, c: int, W: int) -> int:
    return r * W + c


def _solve(rows, starts, goals, w=8, merge_bound=5, max_meta=3):
    p, H, W = _grid(rows)
    s = np.array([_cell(*x, W) for x in starts], dtype=np.int64)
    g = np.array([_cell(*x, W) for x in goals], dtype=np.int64)
    out = np.zeros((len(starts), w + 1), dtype=np.int32)
    status, exp, nodes, merges = solve_world(p, s, g, H, W, w, merge_bound, max_meta, 2000, 200_000, out)
    return status, out, merges, (p, H, W, s, g)


def _check_moves(paths: np.ndarray, p: np.ndarray, H: int, W: int, starts: np.ndarray) -> None:
    """Every step is a unit move or a wait onto a passable cell, from the start."""
    assert (paths[:, 0] == starts).all()
    for row in paths:
        for t in range(1, len(row)):
            a, b = divmod(int(row[t - 1]), W), divmod(int(row[t]), W)
            assert abs(a[0] - b[0]) + abs(a[1] - b[1]) <= 1 and p[row[t]]


def _conflicts(paths: np.ndarray) -> int:
    n = 0
    N, T = paths.shape
    for t in range(1, T):
        for a, b in itertools.combinations(range(N), 2):
            if paths[a, t] == paths[b, t]:
                n += 1
            elif paths[a, t] == paths[b, t - 1] and paths[b, t] == paths[a, t - 1]:
                n += 1
    return n


def _path_cost(path: np.ndarray, goal: int, h: np.ndarray) -> int:
    """Windowed cost, computed independently of the solver: the final arrival time when the
    path ends on the goal, else w + h(last cell)."""
    w = len(path) - 1
    if path[-1] != goal:
        return w + int(h[path[-1]])
    t = w
    while t > 0 and path[t - 1] == goal:
        t -= 1
    return t


def _costs(paths, p, H, W, goals):
    out = []
    for a in range(len(goals)):
        h = np.empty(H * W, dtype=np.int32)
        bfs_field(p, int(goals[a]), H, W, h)
        out.append(_path_cost(paths[a], int(goals[a]), h))
    return out


def _all_paths(start, p, H, W, w):
    paths = [[start]]
    for _ in range(w):
        nxt = []
        for q in paths:
            r, c = divmod(q[-1], W)
            for a in range(5):
                rr, cc = r + _DR[a], c + _DC[a]
                if 0 <= rr < H and 0 <= cc < W and p[rr * W + cc]:
                    nxt.append(q + [rr * W + cc])
        paths = nxt
    return np.array(paths, dtype=np.int64)


def _brute_force_two(p, H, W, s, g, w) -> int:
    """Optimal windowed sum of costs of two agents by enumerating every pair of paths."""
    P = [_all_paths(int(s[a]), p, H, W, w) for a in range(2)]
    C = []
    for a in range(2):
        h = np.empty(H * W, dtype=np.int32)
        bfs_field(p, int(g[a]), H, W, h)
        C.append(np.array([_path_cost(q, int(g[a]), h) for q in P[a]]))
    A, B = P[0][:, None, :], P[1][None, :, :]
    vertex = (A[..., 1:] == B[..., 1:]).any(-1)
    swap = ((A[..., 1:] == B[..., :-1]) & (A[..., :-1] == B[..., 1:])).any(-1)
    total = C[0][:, None] + C[1][None, :]
    return int(np.where(vertex | swap, BIG, total).min())


def test_icbs__vertex_conflict_resolved_optimally():
    rows = ["#.#", "...", "#.#"]
    status, paths, _, (p, H, W, s, g) = _solve(rows, [(1, 0), (0, 1)], [(1, 2), (2, 1)], w=5)
    assert status == SOLVED
    _check_moves(paths, p, H, W, s)
    assert _conflicts(paths) == 0
    # both shortest paths cross the centre at t = 2: one agent waits one step
    assert sum(_costs(paths, p, H, W, g)) == 5 == _brute_force_two(p, H, W, s, g, 5)


def test_icbs__swap_conflict_in_a_corridor_with_a_pocket():
    rows = [".....", "##.##"]
    status, paths, _, (p, H, W, s, g) = _solve(rows, [(0, 0), (0, 4)], [(0, 4), (0, 0)], w=8)
    assert status == SOLVED
    _check_moves(paths, p, H, W, s)
    assert _conflicts(paths) == 0
    assert sum(_costs(paths, p, H, W, g)) == _brute_force_two(p, H, W, s, g, 8) == 11


def test_icbs__corridor_meta_agent_same_optimum():
    """merge_bound 0 merges the two corridor agents at their first conflict: the joint A*
    of the meta-agent finds the same optimum as plain splitting."""
    rows = [".....", "##.##"]
    st0, paths0, merges0, (p, H, W, s, g) = _solve(rows, [(0, 0), (0, 4)], [(0, 4), (0, 0)], merge_bound=0)
    st1, paths1, merges1, _ = _solve(rows, [(0, 0), (0, 4)], [(0, 4), (0, 0)], merge_bound=10**6)
    assert st0 == st1 == SOLVED
    assert merges0 >= 1 and merges1 == 0
    assert _conflicts(paths0) == 0
    _check_moves(paths0, p, H, W, s)
    assert sum(_costs(paths0, p, H, W, g)) == sum(_costs(paths1, p, H, W, g)) == 11


def test_icbs__corridor_that_needs_a_meta_agent():
    """Three agents in a corridor with two pockets: plain CBS (no merging) exhausts 2000 CT
    nodes, ICBS with meta-agents solves it in a few, with the same cost whatever the bound B."""
    rows = ["......", "##.#.#"]
    starts, goals = [(0, 0), (0, 5), (1, 2)], [(0, 5), (0, 0), (0, 3)]
    costs = set()
    for bound in (0, 1, 5):
        status, paths, merges, (p, H, W, s, g) = _solve(rows, starts, goals, w=12, merge_bound=bound)
        assert status == SOLVED and merges >= 1
        _check_moves(paths, p, H, W, s)
        assert _conflicts(paths) == 0
        costs.add(sum(_costs(paths, p, H, W, g)))
    assert len(costs) == 1
    status, *_ = _solve(rows, starts, goals, w=12, merge_bound=10**6)
    assert status != SOLVED


@pytest.mark.parametrize("seed", range(6))
def test_icbs__cost_equals_brute_force_on_tiny_instances(seed):
    rng = np.random.default_rng(seed)
    H, W, w = 3, 4, 5
    while True:
        p = (rng.random(H * W) > 0.2).astype(np.uint8)
        free = np.flatnonzero(p)
        if len(free) >= 4:
            break
    s = rng.choice(free, 2, replace=False)
    g = rng.choice(free, 2, replace=False)
    for a in range(2):  # keep the goal reachable (else the solver holds the agent in place)
        h = np.empty(H * W, dtype=np.int32)
        bfs_field(p, int(g[a]), H, W, h)
        if h[s[a]] >= BIG:
            g[a] = s[a]
    for bound in (0, 10**6):
        out = np.zeros((2, w + 1), dtype=np.int32)
        status = solve_world(p, s.astype(np.int64), g.astype(np.int64), H, W, w, bound, 3, 5000, 10**6, out)[0]
        assert status == SOLVED
        assert _conflicts(out) == 0
        assert sum(_costs(out, p, H, W, g)) == _brute_force_two(p, H, W, s, g, w)


def test_icbs__config_rejects_out_of_range():
    with pytest.raises(ConfigError, match="executor.window"):
        IcbsExecutorConfig(window=0).validate()
    with pytest.raises(ConfigError, match="executor.replan_every"):
        IcbsExecutorConfig(window=4, replan_every=5).validate()
    with pytest.raises(ConfigError, match="executor.max_meta"):
        IcbsExecutorConfig(max_meta=4).validate()


def _run(batch: int, offset: int, executor) -> dict:
    from vorl_trl.env.goals import NearestFrontierGoals

    cfg = EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=40)
    world = World(cfg, batch, seed=3, world_offset=offset)
    masks = []

    class Spy:
        def __getattr__(self, name):
            return getattr(executor, name)

        def act(self, w):
            out = executor.act(w)
            m = w.action_mask().gather(2, out.actions.unsqueeze(2)).squeeze(2)
            masks.append(bool(m.all()))
            return out

    res = rollout(world, NearestFrontierGoals(), Spy(), progress=False)
    return {"metrics": res.metrics, "masks": masks}


def test_icbs_executor__masked_never_and_batch_independent():
    big = _run(4, 0, IcbsExecutor(IcbsExecutorConfig(window=6, replan_every=2)))
    small = _run(2, 2, IcbsExecutor(IcbsExecutorConfig(window=6, replan_every=2)))
    assert all(big["masks"]) and all(small["masks"])
    for key in ("el_all", "overlap", "collisions", "blocked", "steps"):
        np.testing.assert_array_equal(big["metrics"][key][2:], small["metrics"][key])


def test_icbs__time_limit_times_out_and_off_is_the_deterministic_search():
    """A 1 ns limit stops the search before its first low-level search (TIMEOUT, nothing
    expanded); a generous one and none give the same paths and counts as before."""
    rows = ["......", "##.#.#"]
    p, H, W = _grid(rows)
    s = np.array([_cell(0, 0, W), _cell(0, 5, W), _cell(1, 2, W)], dtype=np.int64)
    g = np.array([_cell(0, 5, W), _cell(0, 0, W), _cell(0, 3, W)], dtype=np.int64)
    runs = {}
    for limit in (0, 1, 60_000_000_000):
        out = np.zeros((3, 13), dtype=np.int32)
        runs[limit] = (solve_world(p, s, g, H, W, 12, 1, 3, 2000, 200_000, out, limit), out)
    assert runs[1][0] == (TIMEOUT, 0, 0, 0)
    assert runs[0][0][0] == SOLVED and runs[0][0][1] > 0
    assert runs[60_000_000_000][0] == runs[0][0]
    np.testing.assert_array_equal(runs[60_000_000_000][1], runs[0][1])


def _icbs_rollout(cfg: IcbsExecutorConfig) -> tuple[dict, dict, IcbsExecutor]:
    from vorl_trl.env.goals import NearestFrontierGoals

    world = World(EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=30), 3, seed=5)
    ex = IcbsExecutor(cfg)
    res = rollout(world, NearestFrontierGoals(), ex, progress=False)
    return res.metrics, ex.episode_metrics(), ex


def test_icbs_executor__tiny_time_limit_falls_back_and_is_counted():
    base, counts0, ex0 = _icbs_rollout(IcbsExecutorConfig(window=6))
    tiny, counts1, ex1 = _icbs_rollout(IcbsExecutorConfig(window=6, time_limit_ms=1e-6))
    # no limit: no timeouts; every call either solved or ran out of a budget
    assert counts0["icbs_calls"].sum() > 0 and counts0["icbs_timeouts"].sum() == 0
    assert ex0.stats["timeouts"] == 0
    # a 1 ns limit: every call times out, is counted as such (not as a budget fallback), and the
    # planner ran every step
    assert (counts1["icbs_timeouts"] == counts1["icbs_calls"]).all()
    assert counts1["icbs_calls"].sum() > 0 and counts1["icbs_budget_fallbacks"].sum() == 0
    assert ex1.stats["timeouts"] == ex1.stats["fallbacks"] == ex1.stats["calls"]
    assert ex1.stats["solved"] == 0


def test_icbs_executor__episode_counts_reach_metrics_json(tmp_path):
    from vorl_trl.env.goals import NearestFrontierGoals
    from vorl_trl.evaluation.aggregate import aggregate, episode_metrics

    world = World(EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=20), 2, seed=5)
    ex = IcbsExecutor(IcbsExecutorConfig(window=6, time_limit_ms=1e-6))
    res = rollout(world, NearestFrontierGoals(), ex, progress=False)
    res.extra.update(ex.episode_metrics())
    episodes = episode_metrics(res)
    assert all(e["icbs_timeouts"] == e["icbs_calls"] > 0 for e in episodes)
    assert aggregate(episodes)["icbs_timeouts"]["mean"] > 0


def test_icbs__config_time_limit():
    assert IcbsExecutorConfig().time_limit_ns == 0
    assert IcbsExecutorConfig(time_limit_ms=2.5).validate().time_limit_ns == 2_500_000
    for bad in (0, -1.0, math.nan, math.inf, True):
        with pytest.raises(ConfigError, match="executor.time_limit_ms"):
            IcbsExecutorConfig(time_limit_ms=bad).validate()


def _brute_force_three(p, H, W, s, g, w) -> int:
    """Optimal windowed sum of costs of three agents: every triple of paths (pairwise
    vertex / swap conflict tables, then the cheapest conflict-free triple)."""
    P, C = [], []
    for a in range(3):
        P.append(_all_paths(int(s[a]), p, H, W, w))
        h = np.empty(H * W, dtype=np.int32)
        bfs_field(p, int(g[a]), H, W, h)
        C.append(np.array([_path_cost(q, int(g[a]), h) for q in P[a]]))

    def free(x, y):  # [Px, Py] bool: paths x_i and y_j never meet nor swap
        A, B = P[x][:, None, :], P[y][None, :, :]
        vertex = (A[..., 1:] == B[..., 1:]).any(-1)
        swap = ((A[..., 1:] == B[..., :-1]) & (A[..., :-1] == B[..., 1:])).any(-1)
        return ~(vertex | swap)

    f01, f02, f12 = free(0, 1), free(0, 2), free(1, 2)
    pair12 = np.where(f12, C[1][:, None] + C[2][None, :], BIG)
    best = BIG
    for i in range(len(P[0])):
        ok = f01[i][:, None] & f02[i][None, :]
        best = min(best, int(C[0][i] + np.where(ok, pair12, BIG).min()))
    return best


@pytest.mark.parametrize("seed", [0, 1, 2, 5, 9])
def test_icbs__three_agents_cost_equals_brute_force(seed):
    """Three agents on a 3x3 grid with one obstacle, half of them cycling through each other's
    cells (instances where coordination costs: the optimum is above the sum of the shortest
    paths): plain ICBS and ICBS with meta-agents (merge_bound 0, joint A*) reach the optimum."""
    rng = np.random.default_rng(seed)
    H, W, w = 3, 3, 5
    p = np.ones(H * W, dtype=np.uint8)
    p[rng.integers(H * W)] = 0
    free = np.flatnonzero(p)
    s = rng.choice(free, 3, replace=False).astype(np.int64)
    g = np.roll(s, 1) if rng.random() < 0.5 else rng.choice(free, 3, replace=False).astype(np.int64)
    optimum = _brute_force_three(p, H, W, s, g, w)
    shortest = 0
    for a in range(3):
        h = np.empty(H * W, dtype=np.int32)
        bfs_field(p, int(g[a]), H, W, h)
        shortest += int(h[s[a]])
    assert shortest < optimum < BIG
    for bound in (0, 10**6):
        out = np.zeros((3, w + 1), dtype=np.int32)
        status, _, nodes, merges = solve_world(p, s, g, H, W, w, bound, 3, 5000, 10**6, out)
        assert status == SOLVED and (merges > 0) == (bound == 0)
        _check_moves(out, p, H, W, s)
        assert _conflicts(out) == 0
        assert sum(_costs(out, p, H, W, g)) == optimum


def test_icbs_executor__never_sends_a_masked_move():
    """The search may route through a cell the mask forbids (a stale dynamic-obstacle mark it
    reads as passable; here patched to be adjacent, as sensing at radius >= 1 never leaves it
    in practice): the feasibility filter turns that move into a stay."""
    import torch

    from tests.hand_worlds import hand_world

    rows = ["#####", "..#..", "####?"]  # (2,4) unknown: a frontier keeps the episode going
    world = hand_world(rows, [(1, 1)], [(1, 4)])
    assert not world.done.any()
    world.static[:, 1, 2] = False  # (1, 2) is a dynamic obstacle's mark, not a wall
    stale = torch.zeros_like(world.static)
    stale[:, 1, 2] = True
    world.stale_marks = lambda: stale
    ex = IcbsExecutor(IcbsExecutorConfig(window=6))
    out = ex.act(world)
    assert ex.plan[0, 0, 1] == _cell(1, 2, 5)  # the plan goes through the mark
    assert not bool(world.action_mask()[0, 0, 4])
    assert int(out.actions[0, 0]) == 0
