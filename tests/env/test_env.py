"""The TorchRL environment: specs, partial reset, observation, goal flow."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from vorl_trl.env import EnvConfig, ExplorationEnv, GoalProvider, World, make_env
from vorl_trl.env.observation import local_observation


def test_env__check_env_specs():
    check_env_specs(make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=2))


def test_env__keys_and_shapes():
    env = make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=2)
    td = env.rollout(5)
    assert td.batch_size == (2, 5)
    assert td["agents", "observation"].shape == (2, 5, 3, 6, 7, 7)
    assert td["next", "agents", "reward"].shape == (2, 5, 3, 1)
    assert td["next", "done"].shape == (2, 5, 1)
    assert td["agents", "action_mask"][..., 0].all()


def test_env__partial_reset_only_touches_masked_worlds():
    env = make_env(size=12, robots=2, dynamic_obstacles=2, batch_size=3, seed=4)
    td = env.reset()
    td["agents", "action"] = torch.zeros(3, 2, dtype=torch.long)
    env.step(td)
    static = env.world.static.clone()
    out = env.reset(
        TensorDict({"_reset": torch.tensor([[False], [True], [False]])}, batch_size=[3])
    )
    assert env.world.t.tolist() == [1, 0, 1]
    assert torch.equal(env.world.static[0], static[0]) and torch.equal(
        env.world.static[2], static[2]
    )
    assert not out["done"].any()


def test_env__observation_matches_world():
    env = make_env(size=12, robots=3, dynamic_obstacles=4, batch_size=2)
    td = env.reset()
    w = env.world
    window, goal_vec = local_observation(
        w.known, w.dyn_pos, w.robot_pos, w.goals, 3, backend="torch"
    )
    assert torch.equal(td["agents", "observation"], window)
    assert torch.equal(td["agents", "goal_vec"], goal_vec)
    # the centre of the robots channel is the robot itself: always empty
    assert not td["agents", "observation"][:, :, 2, 3, 3].any()


def test_env__goal_channel_projects_far_goals_onto_the_border():
    cfg = EnvConfig(size=20, robots=1, dynamic_obstacles=0, map="empty")
    env = ExplorationEnv(cfg, 1)
    w = env.world
    w.place(robot_pos=[[[10, 10]]])
    w.goals[:] = torch.tensor([[[0, 11]]])  # 10 rows up, 1 column right
    window, goal_vec = local_observation(w.known, w.dyn_pos, w.robot_pos, w.goals, 3)
    assert window[0, 0, 4].nonzero().tolist() == [[0, 4]]
    assert goal_vec[0, 0].tolist() == pytest.approx([-0.5, 0.05])


def test_env__goal_distance_channel_is_bfs_inside_the_window():
    from vorl_trl.env.observation import window_goal_distance

    rows = [  # '#' obstacle, 'G' goal, the robot at the centre (2, 2)
        "..#..",
        ".#G#.",
        ".#.#.",
        ".....",
        "##.##",
    ]
    window = torch.zeros(1, 6, 5, 5)
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            window[0, 0, r, c] = ch == "#"
            window[0, 4, r, c] = ch == "G"
    d = (window_goal_distance(window)[0] * 25).round().int().tolist()
    assert d[1][2] == 0 and d[2][2] == 1 and d[3][2] == 2 and d[4][2] == 3
    assert d[3][0] == 4 and d[0][0] == 7 and d[0][1] == 8  # round the left wall, up column 0
    assert d[1][1] == 25 and d[0][2] == 25  # obstacles: "no path"
    # the numba kernel gives the same channel
    cfg = EnvConfig(size=5, robots=1, dynamic_obstacles=0, sense_radius=2)
    w = World(cfg, 1, seed=0)
    static = window[0, 0].bool()
    w.place(robot_pos=[[[2, 2]]], static=static)
    w.known = torch.where(static, 2, 1).to(torch.int8).unsqueeze(0)
    w.goals[:] = torch.tensor([[[1, 2]]])
    ref, _ = local_observation(w.known, w.dyn_pos, w.robot_pos, w.goals, 2, backend="torch")
    fast, _ = local_observation(w.known, w.dyn_pos, w.robot_pos, w.goals, 2, backend="numba")
    assert torch.equal(ref, fast)
    assert torch.equal((ref[0, 0, 5] * 25).round().int(), torch.tensor(d))


class RecordingGoals(GoalProvider):
    """Remembers the fidelity it was given; sends every robot to its own cell."""

    def assign(self, world, need, fidelity):
        self.fidelity = fidelity.clone()
        return world.robot_pos.clone()


def test_env__fidelity_flows_to_the_goal_provider():
    provider = RecordingGoals(reassign_every=1)
    env = make_env(size=12, robots=2, dynamic_obstacles=0, batch_size=2, goal_provider=provider)
    td = env.reset()
    td["agents", "action"] = torch.zeros(2, 2, dtype=torch.long)
    td["agents", "fidelity"] = torch.tensor([[0.1, 0.2], [0.3, 0.4]])
    out = env.step(td)
    assert torch.allclose(provider.fidelity, td["agents", "fidelity"])
    # standing on one's goal is rewarded
    assert out["next", "agents", "reached"].all()
    assert (out["next", "agents", "reward"] > 0.9).all()


def test_env__rollout_with_autoreset_keeps_running():
    env = make_env(size=8, robots=2, dynamic_obstacles=1, batch_size=2, max_steps=5)
    td = env.rollout(12, break_when_any_done=False)
    assert td["next", "done"].any()
    assert (env.world.episode >= 1).all()


def test_env__reset_never_returns_an_explored_world():
    # 6x6 at high density: the free component is often sensed whole at t = 0
    env = make_env(size=6, robots=1, dynamic_obstacles=0, batch_size=16, p_occ=0.45, seed=3)
    td = env.reset()
    assert not td["done"].any()
