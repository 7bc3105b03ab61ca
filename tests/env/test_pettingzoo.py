"""The PettingZoo face (env/pettingzoo.py): PettingZoo's own API and seed tests, masks, render."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo", reason="the `pettingzoo` extra is not installed")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from vorl_trl.env import ExplorationParallelEnv  # noqa: E402

KW = dict(size=10, robots=3, dynamic_obstacles=2, max_steps=25, seed=3)


def test_pettingzoo__passes_parallel_api_test():
    parallel_api_test(ExplorationParallelEnv(**KW), num_cycles=60)


def test_pettingzoo__the_same_seed_gives_the_same_episode():
    parallel_seed_test(lambda: ExplorationParallelEnv(**KW), num_cycles=30)


def test_pettingzoo__masked_samples_are_feasible_and_robots_end_together():
    env = ExplorationParallelEnv(render_mode="rgb_array", **KW)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.possible_agents) == {"robot_0", "robot_1", "robot_2"}
    first = obs["robot_0"]
    assert env.observation_space("robot_0").contains(first)
    blocked = steps = 0
    while env.agents:
        mask = {a: obs[a]["action_mask"] for a in env.agents}
        blocked += sum(int(not m.all()) for m in mask.values())
        actions = {a: env.action_space(a).sample(mask=mask[a]) for a in env.agents}
        assert all(mask[a][actions[a]] == 1 for a in env.agents)
        before = list(env.agents)
        obs, rewards, term, trunc, infos = env.step(actions)
        steps += 1
        assert set(rewards) == set(term) == set(trunc) == set(before)
        assert len(set(term.values())) == 1 and len(set(trunc.values())) == 1  # one episode
    assert blocked > 0  # some moves were infeasible: the masks mattered
    assert steps <= 25 and (all(term.values()) or all(trunc.values()))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    again, _ = env.reset(seed=0)
    assert np.array_equal(
        again["robot_1"]["observation"], first_obs_of(0)["robot_1"]["observation"]
    )


def first_obs_of(seed: int) -> dict:
    return ExplorationParallelEnv(**KW).reset(seed=seed)[0]
