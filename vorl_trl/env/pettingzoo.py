"""A PettingZoo face: one exploration world as a `pettingzoo.ParallelEnv`, for agents written
against PettingZoo or POGEMA (`pip install "vorl-trl[pettingzoo]"`).

Agents are the robots, "robot_0" .. "robot_{N-1}" (`ExplorationEnv.group_map`). Each robot's
observation is a dict, as PettingZoo's masked-action environments give it:

* "observation": its local window, float32 [C, S, S] (`env.observation.CHANNELS`),
* "goal_vec": the offset to its frontier goal, float32 [2] in [-1, 1],
* "action_mask": the feasible moves S_{i,t}, int8 [5] (0 stay, 1 up, 2 down, 3 left, 4 right),
  which `action_space(agent).sample(mask=obs["action_mask"])` honours.

Rewards are the env's per-robot rewards; the robots share their world's episode: all terminate
together when the world is explored and are truncated together at T_max, then `agents` is
empty until `reset`. `infos[agent]` holds the robot's goal cell and whether it reached it. The
world itself is an `ExplorationEnv` of one world (the batched code), `render()` its frame.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as err:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        'vorl_trl.env.pettingzoo needs PettingZoo: pip install "vorl-trl[pettingzoo]"'
    ) from err

from vorl_trl.env.exploration_env import ExplorationEnv, make_env

ACTIONS = 5


class ExplorationParallelEnv(ParallelEnv):
    """One world of `robots` robots (see the module). The keywords are `make_env`'s (size,
    robots, dynamic_obstacles, seed, any `EnvConfig` field); `render_mode="rgb_array"` makes
    `render()` return the frame, uint8 [h, w, 3]."""

    metadata = {
        "name": "vorl_exploration_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, **env_kwargs: Any):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.env: ExplorationEnv = make_env(batch_size=1, **env_kwargs)
        self.possible_agents = list(self.env.group_map["agents"])
        self.agents: list[str] = []
        self._td = None
        side = 2 * self.env.cfg.R_obs + 1
        self._observation_space = spaces.Dict({
            "observation": spaces.Box(0.0, 1.0, (self.env.channels, side, side), np.float32),
            "goal_vec": spaces.Box(-1.0, 1.0, (2,), np.float32),
            "action_mask": spaces.Box(0, 1, (ACTIONS,), np.int8),
        })  # fmt: skip

    @functools.cache  # noqa: B019 - one space object per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._observation_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(ACTIONS)

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """A new episode; with `seed`, the episode that seed draws first (the same for the same
        seed). Returns (observations, infos)."""
        if seed is not None:
            self.env.world.seed = int(seed)
            self.env.world.episode.fill_(-1)  # the seed's first episode, whatever ran before
        self._td = self.env.reset()
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def step(self, actions: dict[str, int]):
        """Move every live robot (a robot missing from `actions` stays); returns
        (observations, rewards, terminations, truncations, infos) of the robots that acted."""
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        chosen = torch.zeros(1, len(self.possible_agents), dtype=torch.long)  # [1, N]
        for i, agent in enumerate(self.possible_agents):
            if agent in actions:
                chosen[0, i] = int(actions[agent])
        self._td.set(("agents", "action"), chosen.to(self.env.device))
        self._td = self.env.step(self._td)["next"]
        reward = self._td.get(("agents", "reward"))[0, :, 0].cpu().tolist()
        done = bool(self._td.get("done")[0, 0])
        success = bool(self._td.get("terminated")[0, 0])
        obs, infos = self._observations(), self._infos()
        agents = self.agents
        rewards = {a: float(reward[self.possible_agents.index(a)]) for a in agents}
        terminations = dict.fromkeys(agents, done and success)
        truncations = dict.fromkeys(agents, done and not success)
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        robots = self._td.get("agents")
        window = robots.get("observation")[0].cpu().numpy()  # [N, C, S, S]
        goal_vec = robots.get("goal_vec")[0].cpu().numpy()
        mask = robots.get("action_mask")[0].cpu().numpy().astype(np.int8)
        return {
            a: {"observation": window[i].copy(), "goal_vec": goal_vec[i].copy(), "action_mask": mask[i].copy()}
            for i, a in enumerate(self.possible_agents) if a in self.agents
        }  # fmt: skip

    def _infos(self) -> dict[str, dict[str, Any]]:
        robots = self._td.get("agents")
        goals = robots.get("goal")[0].cpu().tolist()
        reached = robots.get("reached")[0, :, 0].cpu().tolist()
        return {
            a: {"goal": tuple(goals[i]), "reached": bool(reached[i])}
            for i, a in enumerate(self.possible_agents) if a in self.agents
        }  # fmt: skip

    def render(self) -> np.ndarray | None:
        """The world's frame, uint8 [h, w, 3] (`ExplorationEnv.render`), with
        render_mode="rgb_array"; None otherwise."""
        if self.render_mode != "rgb_array":
            return None
        return self.env.render()[0].numpy()

    def close(self) -> None:
        self.env.close()


def parallel_env(**kwargs: Any) -> ExplorationParallelEnv:
    """PettingZoo's constructor convention (`module.parallel_env(...)`)."""
    return ExplorationParallelEnv(**kwargs)
