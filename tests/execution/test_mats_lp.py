"""MATS-LP (executor=mats_lp): the batched MCTS behind the executor interface."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.hand_worlds import hand_world
from vorl_trl.env import EnvConfig, World
from vorl_trl.env.goals import NearestFrontierGoals
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.rollout import rollout
from vorl_trl.execution.mats_lp import MATS_LP_PRIOR, MatsLpExecutor, MatsLpExecutorConfig
from vorl_trl.execution.policy import EpomPolicy, PolicyConfig, load_policy


def _flat_net() -> EpomPolicy:
    """A network with a uniform prior and zero value: whatever the search picks, it found."""
    net = EpomPolicy(PolicyConfig(obs_radius=5, goal_distance=True, visited=True))
    with torch.no_grad():
        for head in (net.policy_head, net.value_head):
            head.weight.zero_()
            head.bias.zero_()
    return net.eval()


@pytest.mark.parametrize(
    ("robot", "goal", "action"),
    [((3, 3), (3, 8), 4), ((3, 8), (3, 3), 3), ((1, 5), (6, 5), 2), ((6, 5), (1, 5), 1)],
)
def test_mats_lp__one_robot_open_map_takes_the_shortest_path_move(robot, goal, action):
    rows = ["." * 10] * 7 + ["?" + "." * 9]  # (7,0) unknown: a frontier off every shortest path
    world = hand_world(rows, [robot], [goal])
    assert not world.done.any()
    ex = MatsLpExecutor(MatsLpExecutorConfig(expansions=60), net=_flat_net())
    out = ex.act(world)
    assert int(out.actions[0, 0]) == action


def test_mats_lp__search_beats_a_flat_prior_around_a_wall():
    """The goal is behind a wall: the straight move gains nothing, the detour does."""
    rows = ["......", ".####.", "......", "?#####"]  # (3,0) unknown: a frontier off the paths
    world = hand_world(rows, [(0, 2)], [(2, 2)])
    assert not world.done.any()
    ex = MatsLpExecutor(MatsLpExecutorConfig(expansions=120), net=_flat_net())
    assert int(ex.act(world).actions[0, 0]) in (3, 4)  # left or right, both are shortest


def _run(batch: int, offset: int, cfg: MatsLpExecutorConfig, net) -> dict:
    env = EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=12)
    world = World(env, batch, seed=3, world_offset=offset)
    ex = MatsLpExecutor(cfg, seed=3, net=net)
    seen = {"masked": 0, "actions": []}

    class Spy:
        def __getattr__(self, name):
            return getattr(ex, name)

        def act(self, w):
            out = ex.act(w)
            ok = w.action_mask().gather(2, out.actions.unsqueeze(2)).squeeze(2)
            seen["masked"] += int((~ok).sum())
            seen["actions"].append(out.actions.clone())
            return out

    res = rollout(world, NearestFrontierGoals(), Spy(), progress=False)
    return {"metrics": res.metrics, **seen}


@pytest.mark.parametrize("net", ["trained", "flat"])
def test_mats_lp__masked_never_and_same_result_whatever_the_batch(net):
    """Worlds 2 and 3 alone give the same episode as inside a batch of 4. With the flat prior
    the search and its keyed rollout draws decide every move (a draw keyed by the batch row
    instead of the world fails this, checked); the trained prior runs the real network's batches."""
    net = load_policy(MATS_LP_PRIOR) if net == "trained" else _flat_net()
    cfg = MatsLpExecutorConfig(expansions=24, rollout_steps=2)
    big = _run(4, 0, cfg, net)
    small = _run(2, 2, cfg, net)
    assert big["masked"] == 0 and small["masked"] == 0
    for key in ("el_all", "overlap", "collisions", "blocked", "steps", "coverage"):
        np.testing.assert_array_equal(big["metrics"][key][2:], small["metrics"][key])
    for a, b in zip(big["actions"], small["actions"], strict=True):
        np.testing.assert_array_equal(a[2:].numpy(), b.numpy())


def test_mats_lp__default_prior_is_its_own_asset_not_the_shipped_reactive_policy():
    """Retraining the reactive branch must not move MATS-LP's Table I rows (its prior is kept)."""
    net = MatsLpExecutor().net.state_dict()
    own, shipped = load_policy(MATS_LP_PRIOR).state_dict(), load_policy().state_dict()
    assert all(torch.equal(net[k], own[k]) for k in net)
    assert not all(torch.equal(net[k], shipped[k]) for k in net)


@pytest.mark.parametrize(
    ("field", "value"),
    [("gamma", math.nan), ("gamma", 0.0), ("gamma", 1.5), ("puct_c", math.inf), ("puct_c", -1.0),
     ("random_action_chance", 1.2), ("progress_reward", math.nan), ("agents_to_plan", 4),
     ("expansions", -1)],
)
def test_mats_lp__config_rejects_invalid(field, value):
    with pytest.raises(ConfigError, match=f"executor.{field}"):
        MatsLpExecutorConfig(**{field: value}).validate()


class _PriorIntoTheWall(torch.nn.Module):
    """A prior that ignores the action mask and puts almost all its mass on `up`."""

    def __init__(self):
        super().__init__()
        self.cfg = PolicyConfig(obs_radius=5, goal_distance=True, visited=True)

    def forward(self, window, goal_vec, mask):
        M = window.shape[0]
        logits = torch.tensor([0.0, 8.0, 0.0, 0.0, 0.0]).expand(M, 5)
        return logits, torch.zeros(M, 1), None


def test_mats_lp__a_prior_on_a_masked_move_never_sends_it():
    """The wall above the robot masks `up`; the prior wants `up` anyway: the search gives a
    masked action no prior (so no visit) and the feasibility filter would catch it."""
    rows = ["......", "..#...", "......", "?#####"]  # (3,0) unknown: a frontier off the paths
    world = hand_world(rows, [(2, 2)], [(0, 2)])
    assert not world.done.any()
    assert not bool(world.action_mask()[0, 0, 1])
    ex = MatsLpExecutor(MatsLpExecutorConfig(expansions=60), net=_PriorIntoTheWall())
    out = ex.act(world)
    assert int(out.actions[0, 0]) in (3, 4)  # around the wall, the only moves that progress
