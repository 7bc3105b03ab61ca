"""Tests for vorl_trl.env.comm: per-robot maps and the limited channel."""

from __future__ import annotations

import pytest
import torch

from vorl_trl.env import ConfigError, EnvConfig, World
from vorl_trl.env.comm import COUNTS, CommChannel, CommConfig
from vorl_trl.env.dynamics import UNKNOWN, window_cells
from vorl_trl.execution.base import RandomExecutor

SMALL = dict(size=16, robots=4, dynamic_obstacles=3, max_steps=50)


def limited(**kw) -> CommConfig:
    return CommConfig(name="limited", **kw)


def roll(comm: CommConfig, runs: int = 4, steps: int = 50, offset: int = 0, seed: int = 7,
         env: dict | None = None, each=None):  # fmt: skip
    """Random feasible moves on `runs` worlds with the channel stepped after each World.step;
    `each(world, channel)` after the reset and every step. Returns (world, channel)."""
    world = World(EnvConfig(**(env or SMALL)), batch_size=runs, seed=seed, world_offset=offset)
    channel = CommChannel(comm, world, seed=seed)
    channel.reset(world)
    ex = RandomExecutor(seed)
    if each is not None:
        each(world, channel)
    for _ in range(steps):
        running = ~world.done
        world.goals = world.robot_pos.flip(1)  # some claims to send
        world.step(ex.act(world).actions)
        channel.step(world, running)
        if each is not None:
            each(world, channel)
    return world, channel


def snapshot(world: World, channel: CommChannel) -> list[torch.Tensor]:
    st = channel.state
    planes = channel.robot_planes(world)  # routable cells, marks seen now, frontiers
    return [x.clone() for x in (st.maps, st.stamp, st.rank, st.team_seen, st.mate_pos,
                                st.mate_goal, st.mate_time, st.counts, *planes)]  # fmt: skip


CHANNELS = [
    dict(),
    dict(range=4),
    dict(range=5, delay=3, loss=0.3),
    dict(range=4, relay=True, loss=0.2),
    dict(range=6, delay=2, loss=0.5, relay=True, bandwidth=5),
    dict(bandwidth=1, delay=1),
    dict(range=5, loss=0.5, resync=0),
    dict(range=5, delay=1, loss=0.5, resync=3, bandwidth=40),
]


@pytest.mark.parametrize("kw", CHANNELS)
def test_comm__numba_and_torch_backends_agree_step_by_step(kw):
    got = {}
    for backend in ("torch", "numba"):
        got[backend] = trace = []
        roll(limited(backend=backend, **kw), each=lambda w, c, into=trace: into.append(snapshot(w, c)))
    for t, (a, b) in enumerate(zip(got["torch"], got["numba"], strict=True)):
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert torch.equal(x, y), f"step {t}, state field {k}"


@pytest.mark.parametrize("kw", [dict(), dict(range=3, delay=2, loss=0.4, bandwidth=3)])
def test_comm__union_of_the_robot_maps_is_the_shared_map(kw):
    def check(world, channel):
        st = channel.state
        newest = st.stamp.long().argmax(1, keepdim=True)  # the robot with the newest stamp
        union = st.maps.gather(1, newest).squeeze(1).view_as(world.known)
        assert torch.equal(union, world.known)
        assert torch.equal((st.maps != UNKNOWN).any(1).view_as(world.known), world.known != UNKNOWN)

    roll(limited(**kw), each=check)


def test_comm__a_perfect_channel_gives_every_robot_the_shared_map():
    def check(world, channel):
        maps = channel.robot_known()
        assert torch.equal(maps, world.known.unsqueeze(1).expand_as(maps))

    roll(limited(), each=check)
    with pytest.raises(AssertionError):  # and a lossy one does not
        roll(limited(loss=0.5), each=check)


def test_comm__range_zero_without_relay_keeps_only_what_each_robot_sensed():
    seen = {}

    def track(world, channel):
        B, N, H, W = world.B, world.N, world.H, world.W
        stepped = world.t != seen["t"] if "t" in seen else torch.ones(B, dtype=torch.bool)
        seen["t"] = world.t.clone()
        idx, inside = window_cells(world.robot_pos, world.cfg.sense_radius, H, W)
        inside = inside & stepped.view(B, 1)
        win = torch.zeros(B, N, H * W + 1, dtype=torch.bool)
        win.scatter_(2, torch.where(inside, idx, H * W).view(B, N, -1), True)
        seen["own"] = seen.get("own", False) | win[..., : H * W]
        assert torch.equal(channel.state.maps != UNKNOWN, seen["own"])

    world, channel = roll(limited(range=0), each=track)
    counts = channel.episode_metrics()
    assert int(counts["messages_sent"].sum()) == 0  # robots never share a cell
    assert int(counts["redundant_cells"].sum()) > 0  # so they re-observe each other's cells


@pytest.mark.parametrize("backend", ["numba", "torch"])
@pytest.mark.parametrize("delay", [0, 1, 4])
def test_comm__a_message_sent_at_t_arrives_at_t_plus_delay(delay, backend):
    """Robot 0 stays in one corner of an empty map, robot 1 in the far one: robot 0's start
    window reaches robot 1 at t = delay exactly, and not before."""
    cfg = EnvConfig(size=16, robots=2, dynamic_obstacles=0, map="empty", max_steps=30)
    world = World(cfg, batch_size=1, seed=0)
    world.place(torch.tensor([[[0, 0], [15, 15]]]))
    channel = CommChannel(limited(delay=delay, backend=backend), world, seed=0)
    channel.reset(world)
    corner = 1 * 16 + 1  # cell (1, 1): in robot 0's window only
    for t in range(delay + 2):
        if t > 0:
            world.step(torch.zeros(1, 2, dtype=torch.long))
            channel.step(world, torch.ones(1, dtype=torch.bool))
        assert int(world.t) == t
        has = int(channel.state.maps[0, 1, corner]) != UNKNOWN
        assert has == (t >= delay), f"t={t}"
        if has:
            assert int(channel.state.stamp[0, 1, corner]) == 0  # observed at t = 0
            assert int(channel.state.mate_time[0, 1, 0]) == t - delay  # the newest message


def test_comm__losses_do_not_depend_on_the_batch():
    comm = limited(range=6, delay=2, loss=0.4, relay=True)
    _, four = roll(comm, runs=4, seed=11)
    for k in range(4):
        _, one = roll(comm, runs=1, offset=k, seed=11)
        assert torch.equal(one.state.counts[0], four.state.counts[k]), k
        assert torch.equal(one.state.maps[0], four.state.maps[k]), k


def test_comm__losses_follow_the_loss_probability():
    for p, lo, hi in ((0.0, 0.0, 0.0), (0.5, 0.4, 0.6), (1.0, 1.0, 1.0)):
        _, ch = roll(limited(loss=p), steps=30)
        m = ch.episode_metrics()
        share = int(m["messages_lost"].sum()) / int(m["messages_sent"].sum())
        assert lo <= share <= hi, (p, share)


def test_comm__bandwidth_caps_the_cells_of_a_message_and_queues_the_rest():
    _, ch = roll(limited(bandwidth=2), steps=20)
    N = SMALL["robots"]
    sent = ch.state.counts[:, COUNTS.index("cells_sent")]
    assert int(sent.max()) <= 2 * N * 21  # 20 steps and the reset exchange
    assert bool((ch.state.rank >= 0).any())  # a backlog is left
    _, free = roll(limited(), steps=20)
    assert int(free.state.counts[:, 2].sum()) > int(sent.sum())


def test_comm__views_give_each_robot_its_map_and_its_fresh_claims():
    world, ch = roll(limited(range=5, delay=1, loss=0.3, claim_ttl=3), steps=12)
    views = ch.allocator_views(world)
    B, N = world.B, world.N
    assert views.B == B * N and views.known.shape == (B * N, world.H, world.W)
    assert torch.equal(views.known.view(B, N, -1), ch.state.maps)
    assert torch.equal(views.own(views.robot_pos), world.robot_pos)
    assert torch.equal(views.own(views.goals), world.goals)
    old = (world.t.view(B, 1, 1) - ch.state.mate_time > 3) | (ch.state.mate_time < 0)
    mates = views.goals.view(B, N, N, 2)
    eye = torch.eye(N, dtype=torch.bool)
    assert bool((mates[old & ~eye] == -1).all())  # expired claims are dropped


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(name="limited", loss=1.5), "comm.loss"),
        (dict(name="limited", loss=float("nan")), "comm.loss"),
        (dict(name="limited", range=-1), "comm.range"),
        (dict(name="limited", delay=-2), "comm.delay"),
        (dict(name="limited", bandwidth=0), "comm.bandwidth"),
        (dict(name="ideal", loss=0.2), "comm=ideal"),
        (dict(name="lossy"), "unknown comm"),
        (dict(name="limited", delay=1.5), "comm.delay"),
    ],
)
def test_comm__config_refuses_bad_values_with_one_line(kw, match):
    with pytest.raises(ConfigError, match=match):
        CommConfig(**kw).validate()


@pytest.mark.parametrize("kw", [dict(range=10, delay=5, loss=0.2), dict(range=6, delay=2, loss=0.5, relay=True, bandwidth=5)])
def test_comm__the_parallel_numba_build_agrees_with_torch(kw):
    # PARALLEL_MIN worlds: the prange build runs (when the machine gives numba 2+ workers);
    # the other tests' 4 worlds run the serial build only
    from vorl_trl.env.kernels import PARALLEL_MIN

    got = {}
    for backend in ("torch", "numba"):
        _, channel = roll(limited(backend=backend, **kw), runs=PARALLEL_MIN, steps=25)
        got[backend] = [x.clone() for x in (channel.state.maps, channel.state.stamp, channel.state.counts)]
    for x, y in zip(got["torch"], got["numba"], strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_comm__hop_range_goes_around_a_wall_that_chebyshev_ignores(backend):
    # 9x9 empty map, a wall in column 4 (rows 0-7); robots at (1, 2) and (1, 6): Chebyshev 4,
    # BFS hops on the known map around the wall's end (row 8) 4 + 2 * 7 = 18
    env = dict(size=9, robots=2, dynamic_obstacles=0, map="empty", sense_radius=1, max_steps=50)
    wall = torch.zeros(1, 9, 9, dtype=torch.bool)
    wall[0, :8, 4] = True
    sent = {}
    for metric in ("chebyshev", "hops"):
        world = World(EnvConfig(**env), batch_size=1, seed=0)
        world.place(robot_pos=[[[1, 2], [1, 6]]], static=wall)
        world.known.copy_(torch.where(wall, 2, 1).to(torch.int8))  # the whole map known
        channel = CommChannel(limited(range=5, range_metric=metric, backend=backend), world, seed=0)
        channel.reset(world)
        channel.step(world, torch.ones(1, dtype=torch.bool))
        sent[metric] = int(channel.episode_metrics()["messages_sent"].sum())
    assert sent == {"chebyshev": 4, "hops": 0}  # 2 directed links at each of 2 exchanges
