"""World dynamics: invariants under random actions, hand-computed metrics, determinism."""

from __future__ import annotations

import pytest
import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from vorl_trl.env import EnvConfig, World
from vorl_trl.env.dynamics import ACTION_DELTAS
from vorl_trl.errors import ConfigError


def random_feasible(world: World, gen: torch.Generator) -> torch.Tensor:
    u = torch.rand(world.B, world.N, 5, generator=gen)
    return torch.where(world.action_mask(), u, -1.0).argmax(-1)


def truth(world: World) -> torch.Tensor:
    occ = world.static.clone().view(world.B, -1)
    occ.scatter_(1, world.dyn_pos[..., 0] * world.W + world.dyn_pos[..., 1], True)
    return torch.where(occ.view_as(world.static), 2, 1).to(torch.int8)


def check_invariants(w: World, prev: dict, info) -> None:
    B, N, H, W, R = w.B, w.N, w.H, w.W, w.cfg.sense_radius
    pos, dpos = w.robot_pos, w.dyn_pos
    assert ((pos >= 0) & (pos[..., 0:1] < H) & (pos[..., 1:2] < W)).all(), "robot off the grid"
    rflat = pos[..., 0] * W + pos[..., 1]
    dflat = dpos[..., 0] * W + dpos[..., 1]
    assert not w.static.view(B, -1).gather(1, rflat).any(), "robot on a static obstacle"
    assert not w.static.view(B, -1).gather(1, dflat).any(), "dynamic obstacle on a static one"
    for b in range(B):
        assert len(set(rflat[b].tolist())) == N, "two robots in one cell"
        assert len(set(dflat[b].tolist())) == w.D, "two dynamic obstacles in one cell"
        assert not set(rflat[b].tolist()) & set(dflat[b].tolist()), (
            "robot shares a cell with an obstacle"
        )
    step = pos - prev["robot_pos"]
    assert (step.abs().sum(-1) <= 1).all(), "robot moved more than one cell"
    assert torch.equal(step, ACTION_DELTAS[info.action]), "move disagrees with the executed action"
    dmoved = (dpos != prev["dyn_pos"]).any(-1)
    assert ((dpos - prev["dyn_pos"]).abs().sum(-1) <= 1).all()
    if w.cfg.speed == 0.5:
        assert not (dmoved & prev["dyn_moved"]).any(), "obstacle moved on two consecutive steps"
    prev["dyn_moved"] = dmoved
    assert not ((prev["known"] != 0) & (w.known == 0)).any(), "known cell reverted to unknown"
    true = truth(w)
    for b in range(B):
        if not (prev["active"][b]):
            continue
        for i in range(N):
            r, c = pos[b, i].tolist()
            win = (slice(max(r - R, 0), r + R + 1), slice(max(c - R, 0), c + R + 1))
            assert torch.equal(w.known[b][win], true[b][win]), "sensed window differs from truth"
    prev.update(robot_pos=pos.clone(), dyn_pos=dpos.clone(), known=w.known.clone(), active=~w.done)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    size=st.integers(4, 14),
    p_occ=st.floats(0.0, 0.45),
    robots=st.integers(1, 5),
    dynamic=st.integers(0, 8),
    seed=st.integers(0, 2**31 - 1),
    patrol=st.booleans(),
    backend=st.sampled_from(["numba", "torch"]),
)
def test_world__invariants_under_random_actions(
    size, p_occ, robots, dynamic, seed, patrol, backend
):
    cfg = EnvConfig(
        size=size,
        robots=robots,
        dynamic_obstacles=dynamic,
        p_occ=p_occ,
        pattern="patrol" if patrol else "random",
        max_steps=40,
    )
    try:
        w = World(cfg, 3, seed=seed, backend=backend)
    except ConfigError:
        assume(False)
    for b in range(w.B):  # all free cells connected
        _, n = ndimage.label(
            ~w.static[b].numpy(), structure=ndimage.generate_binary_structure(2, 1)
        )
        assert n == 1
    gen = torch.Generator().manual_seed(seed)
    prev = dict(
        robot_pos=w.robot_pos.clone(),
        dyn_pos=w.dyn_pos.clone(),
        known=w.known.clone(),
        dyn_moved=torch.zeros(w.B, w.D, dtype=torch.bool),
        active=~w.done,
    )
    while not w.done.all():
        info = w.step(random_feasible(w, gen))
        check_invariants(w, prev, info)
    assert (w.t <= cfg.t_max).all()
    assert (w.success == (w.frontier_count == 0)).all()


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_world__backends_agree_step_by_step(backend):
    cfg = EnvConfig(size=16, robots=6, dynamic_obstacles=20, max_steps=60)
    ref = World(cfg, 6, seed=5, backend="torch")
    other = World(cfg, 6, seed=5, backend=backend)
    gen = torch.Generator().manual_seed(1)
    keys = [
        "robot_pos",
        "dyn_pos",
        "dyn_heading",
        "dyn_phase",
        "known",
        "frontier",
        "frontier_count",
        "known_count",
        "t",
        "done",
        "success",
        "visited",
        "collisions",
        "blocked",
        "coverage",
    ]
    while not ref.done.all():
        act = random_feasible(ref, gen)
        a, b = ref.step(act), other.step(act)
        for k in keys:
            assert torch.equal(getattr(ref, k), getattr(other, k)), k
        for k in ("action", "moved", "collision", "blocked", "reached", "new_cells", "newly_done"):
            assert torch.equal(getattr(a, k), getattr(b, k)), k


def test_world__parallel_build_agrees_with_torch():
    # PARALLEL_MIN worlds: the numba step runs its parallel build (the test above, the serial)
    from vorl_trl.env.kernels import PARALLEL_MIN

    cfg = EnvConfig(size=12, robots=4, dynamic_obstacles=6, max_steps=30)
    ref = World(cfg, PARALLEL_MIN, seed=3, backend="torch")
    other = World(cfg, PARALLEL_MIN, seed=3, backend="numba")
    gen = torch.Generator().manual_seed(2)
    keys = ("robot_pos", "dyn_pos", "known", "frontier", "frontier_count", "known_count", "done",
            "visited", "coverage")  # fmt: skip
    while not ref.done.all():
        act = random_feasible(ref, gen)
        a, b = ref.step(act), other.step(act)
        for k in keys:
            assert torch.equal(getattr(ref, k), getattr(other, k)), k
        assert torch.equal(a.new_cells, b.new_cells) and torch.equal(a.moved, b.moved)


def corridor(robots: int, **kw) -> World:
    """A 2x10 empty corridor with sensing radius 1."""
    cfg = EnvConfig(
        height=2,
        width=10,
        robots=robots,
        dynamic_obstacles=0,
        p_occ=0.0,
        map="empty",
        sense_radius=1,
        **kw,
    )
    return World(cfg, 1, seed=0)


def test_world__metrics_single_robot_by_hand():
    w = corridor(1)
    w.place(robot_pos=[[[0, 0]]])
    assert w.known_fraction().item() == pytest.approx(4 / 20)
    right = torch.tensor([[4]])
    while not w.done.all():
        w.step(right)
    m = w.episode_metrics()
    # at t the robot stands in column t and sees columns <= t + 1: all known at t = 8
    assert m["success"].item() and m["t_star"].item() == 8 and m["el_all"].item() == 8
    assert m["overlap"].item() == 0.0
    expected = [min(c + 2, 10) * 2 / 20 for c in range(9)]
    assert w.coverage[0, :9].tolist() == pytest.approx(expected)


def test_world__overlap_two_robots_by_hand():
    w = corridor(2)
    w.place(robot_pos=[[[0, 1], [0, 0]]])  # robot 1 follows robot 0 along row 0
    while not w.done.all():
        w.step(torch.tensor([[4, 4]]))
    m = w.episode_metrics()
    assert m["t_star"].item() == 7
    # visited at t < 7: robot 0 columns 1..7, robot 1 columns 0..6 -> 6 of 8 cells twice
    assert m["overlap"].item() == pytest.approx(6 / 8)
    assert m["blocked"].item() == 0  # following a robot that moves away is no conflict


def test_world__failure_counts_until_t_max():
    w = corridor(1, max_steps=3)
    w.place(robot_pos=[[[0, 0]]])
    while not w.done.all():
        w.step(torch.tensor([[4]]))
    m = w.episode_metrics()
    assert not m["success"].item() and m["el_all"].item() == 3 and m["t_star"].item() == -1
    assert w.visited[0, 0].sum().item() == 3  # columns 0, 1, 2 (t < T_max)


def test_world__conflicts_are_blocked_moves():
    cfg = EnvConfig(size=12, robots=3, dynamic_obstacles=0, map="empty", sense_radius=1)
    w = World(cfg, 1, seed=0)
    # robots 0 and 1 try to swap; robot 2 moves freely
    w.place(robot_pos=[[[0, 0], [0, 1], [2, 2]]])
    info = w.step(torch.tensor([[4, 3, 1]]))  # 0 right, 1 left (swap), 2 up
    assert w.robot_pos[0].tolist() == [[0, 0], [0, 1], [1, 2]]
    assert info.blocked[0].tolist() == [True, True, False]
    # two robots to one cell: both stay
    w.place(robot_pos=[[[0, 0], [0, 2], [4, 4]]])
    info = w.step(torch.tensor([[4, 3, 0]]))
    assert w.robot_pos[0, :2].tolist() == [[0, 0], [0, 2]] and info.blocked[0, :2].all()
    # a chain behind a robot held back is held back too
    w.place(robot_pos=[[[0, 0], [0, 1], [0, 3]]])
    info = w.step(torch.tensor([[4, 4, 3]]))  # 1 and 2 both want (0,2); 0 follows 1
    assert w.robot_pos[0].tolist() == [[0, 0], [0, 1], [0, 3]]
    assert info.blocked[0].tolist() == [True, True, True]


def test_world__collision_undoes_the_move():
    cfg = EnvConfig(
        size=12,
        robots=1,
        dynamic_obstacles=1,
        map="empty",
        speed=1.0,
        turn_prob=0.0,
        sense_radius=1,
    )
    w = World(cfg, 1, seed=0)
    # the obstacle at (2, 4) heads left (heading 2) into (2, 3); the robot at (2, 2) moves right
    w.place(robot_pos=[[[2, 2]]], dyn_pos=[[[2, 4]]], dyn_heading=[[2]])
    info = w.step(torch.tensor([[4]]))
    assert info.collision.item() and w.robot_pos[0, 0].tolist() == [2, 2]
    assert w.dyn_pos[0, 0].tolist() == [2, 3] and w.collisions.item() == 1


def test_world__same_seed_same_worlds_whatever_the_batch():
    cfg = EnvConfig(size=12, robots=3, dynamic_obstacles=4, max_steps=30)
    big = World(cfg, 4, seed=11)
    small = World(cfg, 1, seed=11, world_offset=2)
    assert torch.equal(big.static[2], small.static[0])
    assert torch.equal(big.robot_pos[2], small.robot_pos[0])
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        act = random_feasible(big, gen)
        big.step(act)
        small.step(act[2:3])
        assert torch.equal(big.dyn_pos[2], small.dyn_pos[0])
        assert torch.equal(big.known[2], small.known[0])
    one = World(cfg, 1, seed=11)
    assert torch.equal(one.static[0], big.static[0])


def test_world__partial_reset_regenerates_only_masked_worlds():
    cfg = EnvConfig(size=10, robots=2, dynamic_obstacles=2)
    w = World(cfg, 3, seed=1)
    before = w.static.clone()
    w.step(torch.zeros(3, 2, dtype=torch.long))
    w.reset(torch.tensor([False, True, False]))
    assert w.episode.tolist() == [0, 1, 0]
    assert torch.equal(w.static[0], before[0]) and not torch.equal(w.static[1], before[1])
    assert w.t.tolist() == [1, 0, 1]


def test_world__cluster_start_is_compact():
    cfg = EnvConfig(size=20, robots=9, dynamic_obstacles=0, p_occ=0.0, start="cluster")
    w = World(cfg, 2, seed=0)
    span = w.robot_pos.amax(1) - w.robot_pos.amin(1)
    assert (span <= 2).all()  # nine robots fill a 3x3 patch of an empty map


def test_kernels__serial_and_parallel_builds_cache_apart():
    # numba's cache keys entries by qualified name, signature and bytecode, not by parallel=:
    # one name for both builds let whichever compiled first serve both (tests compile them in
    # a different order than training does).
    from vorl_trl.env import kernels

    for name in ("step_kernel", "observation_kernel", "action_mask_kernel"):
        kernel = getattr(kernels, name)
        assert kernel.parallel.targetoptions.get("parallel") is True
        assert not kernel.serial.targetoptions.get("parallel", False)
        assert kernel.parallel.py_func.__qualname__ != kernel.serial.py_func.__qualname__
        assert kernel.parallel.py_func.__code__ is kernel.serial.py_func.__code__


def test_kernels__training_batch_runs_parallel_a_small_evaluation_batch_serial():
    from vorl_trl.env import kernels

    assert kernels.parallel_worthwhile(16, 64)  # 16 worlds x 64 robots: the training batch
    assert not kernels.parallel_worthwhile(16, 4)  # 16 x 4: an evaluation batch
    assert kernels.parallel_worthwhile(kernels.PARALLEL_MIN, 1)


def test_kernels__dispatch_reads_the_robots_by_argument_name(monkeypatch):
    # the step kernel's robots are a field of its packed state, the others' an argument
    from vorl_trl.env import kernels

    calls = []
    monkeypatch.setattr(kernels, "parallel_worthwhile", lambda b, n: calls.append((b, n)) or False)
    cfg = EnvConfig(size=8, robots=3, dynamic_obstacles=1)
    w = World(cfg, 2, seed=0)
    w.step(torch.zeros(2, 3, dtype=torch.long))
    w.action_mask()
    assert calls == [(2, 3), (2, 0)]  # step (per robot), then the mask (per world)
