"""comm=ideal / comm=limited in the evaluation: identity, wrappers, records."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch

from vorl_trl.allocation.allocators import (
    CoupledAllocatorConfig,
    ExploreLiteAllocatorConfig,
    GreedyAllocatorConfig,
)
from vorl_trl.env.comm import CommConfig
from vorl_trl.env.config import EnvConfig
from vorl_trl.env.dynamics import FREE, frontiers
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.comm import wrap
from vorl_trl.evaluation.config import EvalConfig
from vorl_trl.evaluation.record import check_record, read_episode
from vorl_trl.evaluation.rollout import rollout
from vorl_trl.evaluation.runner import prepare, run_setting
from vorl_trl.execution.astar import AstarExecutorConfig
from vorl_trl.execution.gate import GateConfig, WarmStaticGate
from vorl_trl.execution.hybrid import HybridExecutorConfig
from vorl_trl.execution.mats_lp import MATS_LP_PRIOR
from vorl_trl.planning.bfs import goal_distances

TINY = dict(size=16, robots=3, dynamic_obstacles=3, max_steps=60)
# The hybrid's digest reads its policy and warm gate: pinned to the assets it was taken with (the
# first shipped policy, kept as MATS-LP's prior, and the paper-feature gate fitted for it).
OLD_GATE = Path(__file__).resolve().parents[1] / "data" / "gate_warm_paper_k3.pt"

# Digests of the records and metrics of 3 worlds (seed 10000) per method, computed with the code
# before comm existed (main at 0b39e8a): comm=ideal must reproduce them bit for bit.
TODAY = {
    "astar_greedy": ("154b320eeee923f6", [27, 18, 60]),
    "astar_explore_lite": ("bd3c0c44fc148127", [33, 23, 41]),
    "hybrid_coupled": ("929e42c61c890aca", [25, 18, 26]),
}
METHODS = {
    "astar_greedy": (AstarExecutorConfig, GreedyAllocatorConfig),
    "astar_explore_lite": (AstarExecutorConfig, ExploreLiteAllocatorConfig),
    "hybrid_coupled": (HybridExecutorConfig, CoupledAllocatorConfig),
}


def config(method: str, comm: CommConfig | None = None, **over) -> EvalConfig:
    ex, al = METHODS[method]
    # the gate that gate=auto resolved to when the digests were taken (the paper's features, no
    # prior, dwell 3); gate=auto is the whole warm_static preset since
    hybrid = ex is HybridExecutorConfig
    old = WarmStaticGate(features="paper", prior=0.0, dwell=3, checkpoint=str(OLD_GATE))
    gate = old if hybrid else GateConfig(name="auto")
    # the digest was taken with no_path stay
    executor = ex(checkpoint=str(MATS_LP_PRIOR), no_path="stay") if hybrid else ex()
    over = {"runs": 3, "record": 3, **over}
    cfg = EvalConfig(seed=10_000, progress=False, env=EnvConfig(**TINY),
                     executor=executor, allocator=al(), gate=gate, **over)  # fmt: skip
    if comm is not None:
        cfg.comm = comm
    return cfg.validate()


def digest(res) -> str:
    h = hashlib.sha256()
    for rec in res.records:
        for k in sorted(rec):
            h.update(k.encode())
            h.update(np.ascontiguousarray(rec[k]).tobytes())
    for k in sorted(res.metrics):
        h.update(k.encode())
        h.update(np.ascontiguousarray(res.metrics[k]).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("method", sorted(TODAY))
def test_comm__ideal_gives_todays_results_on_fixed_seeds(method):
    cfg = config(method, CommConfig(name="ideal"))
    world, allocator, executor = prepare(cfg)
    res = rollout(world, allocator, executor, record=3, progress=False)
    assert (digest(res), res.steps.tolist()) == TODAY[method]
    assert res.extra == {}


def test_comm__limited_changes_results_and_records_robot_maps(tmp_path):
    comm = CommConfig(name="limited", range=6, delay=2, loss=0.3)
    cfg = config("astar_greedy", comm, record_robot_maps=True)
    out = run_setting(cfg, tmp_path)
    assert out.setting.setting.endswith("_comm-r6-d2-p0.3")
    agg = out.entry["aggregate"]
    for key in ("messages_sent", "messages_lost", "redundant_share", "conflicting_claims"):
        assert agg[key]["n"] == 3, key
    assert 0 < agg["messages_lost"]["mean"] < agg["messages_sent"]["mean"]
    assert out.entry["comm"]["delay"] == 2
    for path in out.records:
        arrays, metrics = read_episode(path)
        sizes = check_record(arrays)
        robot = arrays["robot_known"]
        assert robot.shape == (sizes["T"] + 1, 3, 16, 16) and robot.dtype == np.int8
        # `known` is the union: a cell is known when some robot knows it
        assert np.array_equal((robot != 0).any(1), arrays["known"] != 0)
        assert (robot[:, 0] != arrays["known"]).any()  # robot 0 missed some cells at times
        assert "messages_lost" in metrics
    world, allocator, executor = prepare(config("astar_greedy", comm))
    allocator, executor, _ = wrap(comm, world, 10_000, allocator, executor)
    res = rollout(world, allocator, executor, record=3, progress=False)
    assert digest(res) != TODAY["astar_greedy"][0]


def test_comm__record_robot_maps_needs_limited():
    with pytest.raises(Exception, match="record_robot_maps"):
        config("astar_greedy", record_robot_maps=True)


def test_comm__each_robot_is_sent_to_a_frontier_of_its_own_map():
    comm = CommConfig(name="limited", range=4, delay=3, loss=0.5)
    cfg = config("astar_greedy", comm)
    world, allocator, executor = prepare(cfg)
    allocator, executor, channel = wrap(comm, world, cfg.seed, allocator, executor)
    executor.reset(world)
    differs = 0
    for _ in range(40):
        allocator.update(world, executor.fidelity(world))
        own = frontiers(channel.state.maps.view(-1, 16, 16)).view(3, 3, 16, 16)
        has = (world.goals[..., 0] >= 0) & ~world.done.unsqueeze(1)  # done worlds are frozen
        approach = allocator.inner.approaching  # [B * N, N]: a goal beside an unreachable frontier
        if approach is not None:
            has = has & ~approach.view(3, 3, 3).diagonal(dim1=1, dim2=2)
        b, i = has.nonzero(as_tuple=True)
        g = world.goals[b, i]
        assert bool(own[b, i, g[:, 0], g[:, 1]].all())  # a frontier of robot i's map
        differs += int((~world.frontier[b, g[:, 0], g[:, 1]]).sum())
        out = executor.act(world)
        info = world.step(out.actions)
        executor.observe(world, out, info)
    assert differs > 0  # some goals were stale for the team (not frontiers of the union)


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("radius", [None, 3])
def test_comm__planner_on_per_robot_maps_equals_the_shared_one_when_they_agree(backend, radius):
    g = torch.Generator().manual_seed(0)
    B, N, H, W = 3, 4, 12, 12
    free = torch.rand(B, H, W, generator=g) < 0.75
    pos = torch.randint(0, H, (B, N, 2), generator=g)
    goals = torch.randint(0, H, (B, N, 2), generator=g)
    valid = torch.rand(B, N, generator=g) < 0.9
    shared = goal_distances(free, pos, goals, valid, radius, backend)
    # every robot's cell is free in the shared call (all robots' cells count as traversable)
    cells = torch.zeros(B, H * W, dtype=torch.bool)
    cells.scatter_(1, pos[..., 0] * W + pos[..., 1], True)
    maps = (free | cells.view(B, H, W)).unsqueeze(1).expand(B, N, H, W).contiguous()
    assert torch.equal(goal_distances(maps, pos, goals, valid, radius, backend), shared)
    # and each robot's own map is what its plan reads
    blind = maps.clone()
    blind[:, 1] = False
    d = goal_distances(blind, pos, goals, valid, radius, backend)
    assert torch.equal(d[:, [0, 2, 3]], shared[:, [0, 2, 3]])
    assert not torch.equal(d[:, 1], shared[:, 1])


def test_comm__hybrid_runs_on_per_robot_maps():
    comm = CommConfig(name="limited", range=8, delay=1, loss=0.2, relay=True, bandwidth=20)
    cfg = config("hybrid_coupled", comm)
    world, allocator, executor = prepare(cfg)
    allocator, executor, channel = wrap(comm, world, cfg.seed, allocator, executor)
    res = rollout(world, allocator, executor, progress=False)
    assert bool(world.done.all()) and res.metrics["success"].any()
    assert int(channel.state.counts[:, 0].sum()) > 0
    assert (world.known == FREE).any()


@pytest.mark.parametrize("method", ["astar_greedy", "hybrid_coupled"])
def test_world_offset__a_part_equals_the_same_worlds_of_the_whole_run(tmp_path, method):
    # a setting's runs split into parts: worlds 2..3 of runs=4 are runs=2 world_offset=2,
    # episode for episode, through a lossy delayed channel keyed by the world's index
    comm = CommConfig(name="limited", range=6, delay=2, loss=0.5)
    whole = run_setting(config(method, comm, runs=4, record=0), tmp_path / "whole").entry
    part = run_setting(config(method, comm, runs=2, record=0, world_offset=2), tmp_path / "part").entry
    drop = ("episode", "wall_s", "wall_s_per_step")

    def same(e: dict) -> dict:
        return {k: v for k, v in e.items() if k not in drop}

    assert part["world_offset"] == 2
    assert [same(e) for e in part["episodes"]] == [same(e) for e in whole["episodes"][2:]]
    assert [same(e) for e in part["episodes"]] != [same(e) for e in whole["episodes"][:2]]


def test_world_offset__negative_is_refused():
    with pytest.raises(ConfigError, match="world_offset must be >= 0"):
        config("astar_greedy", world_offset=-1)
