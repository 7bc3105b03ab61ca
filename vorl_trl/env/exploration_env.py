"""TorchRL `EnvBase` around the batched world: per-robot keys under ("agents", ...)."""

from __future__ import annotations

from collections import deque

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from vorl_trl.env import action_mask
from vorl_trl.env.action_mask import LiveMaskCategorical
from vorl_trl.env.config import EnvConfig, RewardConfig, resolve_device
from vorl_trl.env.goals import GoalProvider, NearestFrontierGoals
from vorl_trl.env.observation import EXTRA_CHANNELS, SPEC_CHANNELS
from vorl_trl.env.render import draw_frames
from vorl_trl.env.world import World
from vorl_trl.errors import ConfigError

MASK_KEY = ("agents", "action_mask")
TRAIL = 4  # previous cells of each robot that render() shows
action_mask.install()  # feasible rand_action under SerialEnv / ParallelEnv too


class ExplorationEnv(EnvBase):
    """B exploration worlds of N robots each, `batch_size=[B]`.

    Inputs: ("agents", "action") [B, N] in 0..4, and optionally ("agents", "fidelity") [B, N]
    (the executor's p_{i,t}), which is passed to the goal provider. Outputs per robot:
    "observation" [B, N, 5, S, S] (channels of `CHANNELS`; 7 with `env.obs_extras`, 8 with `env.obs_trail` too), "goal_vec" [B, N, 2], "action_mask"
    [B, N, 5], "goal" [B, N, 2] (-1 for none), "reached" [B, N, 1], "reward" [B, N, 1]; shared
    "done"/"terminated" (explored) /"truncated" (T_max) [B, 1] at the root, and the same flags
    per robot [B, N, 1] under ("agents", ...) (TorchRL's multi-agent convention, as VMAS and
    PettingZoo give them: GAE and the losses read one flag per reward).

    The action mask is also the mask of the action spec (`LiveMaskCategorical`), updated at
    every reset and step and shared with the spec's copies, so `env.rand_action()`, a
    `TransformedEnv`'s and a collector's `policy=None` draw feasible moves only; under `SerialEnv`
    / `ParallelEnv`, `rand_action(td)` draws from the mask in `td` (env/action_mask.py). `group_map`:
    {"agents": ["robot_0", ...]}, one group of N robots sharing the policy.
    """

    batch_locked = True

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int,
        seed: int = 0,
        device: str | torch.device = "cpu",
        goal_provider: GoalProvider | None = None,
        world_offset: int = 0,
        static_map=None,
        reset_redraws: int = 16,
        backend: str = "auto",
    ):
        """`reset_redraws`: how many further episodes a world may draw when its reset comes
        out explored at t = 0 (TorchRL rejects a reset that is done). `backend`: the world's
        and the observation's ("auto": numba kernels on the CPU, tensor functions elsewhere)."""
        dev = resolve_device(device)
        # the world first: it validates every argument before TorchRL sees one
        world = World(
            cfg, batch_size, seed=seed, device=dev, world_offset=world_offset,
            static_map=static_map, backend=backend,
        )  # fmt: skip
        super().__init__(device=dev, batch_size=torch.Size([batch_size]))
        self.cfg = cfg
        self.world = world
        self.goal_provider = goal_provider or NearestFrontierGoals(cfg.reassign_every)
        self.group_map = {"agents": [f"robot_{i}" for i in range(self.world.N)]}
        self.reset_redraws = reset_redraws
        self._collision: torch.Tensor | None = None  # [B, N] of the last step, for render()
        self._trail: deque[torch.Tensor] | None = None  # kept once render() was called
        self._make_specs()

    @property
    def n_agents(self) -> int:
        """Robots per world (N)."""
        return self.world.N

    def render(
        self, mode: str = "rgb_array", cell: int | None = None, title: str | None = None
    ) -> torch.Tensor:
        """One RGB frame per world, uint8 [B, h, w, 3] on the CPU (env/render.py: the true world
        and the shared map, robots with ids, goals, short trails, collisions, a legend). Only
        `mode="rgb_array"`. `cell`: pixels per grid cell (default: panels about 400 px wide);
        `title`: the header's first line (default: the world's size, N and D). The trails start
        at the first call. For TorchRL's `PixelRenderTransform` / `VideoRecorder`."""
        if mode != "rgb_array":
            raise ValueError(f"render: mode {mode!r} is not supported; use mode='rgb_array'")
        w = self.world
        if self._trail is None:
            self._trail = deque(maxlen=TRAIL)
        trails = torch.stack(list(self._trail), 1) if self._trail else None  # [B, K, N, 2]
        if title is None:
            title = f"{w.H}x{w.W}, N = {w.N}, D = {w.D}"
        return draw_frames(
            w.static, w.known, w.robot_pos, w.dyn_pos, w.goals, collisions=self._collision,
            trails=trails, t=w.t, title=title, cell=cell,
        )  # fmt: skip

    @property
    def channels(self) -> int:
        """Channels of the observation: the SPEC's 5, 7 with env.obs_extras, 8 with env.obs_trail
        too (CHANNELS)."""
        if not self.cfg.obs_extras:
            return SPEC_CHANNELS
        return EXTRA_CHANNELS + self.cfg.obs_trail

    def _make_specs(self) -> None:
        B, N = self.world.B, self.world.N
        side = 2 * self.cfg.R_obs + 1
        agents = Composite(
            observation=Bounded(
                0.0, 1.0, shape=(B, N, self.channels, side, side), dtype=torch.float32
            ),
            goal_vec=Bounded(-1.0, 1.0, shape=(B, N, 2), dtype=torch.float32),
            action_mask=Binary(n=5, shape=(B, N, 5), dtype=torch.bool),
            goal=Unbounded(shape=(B, N, 2), dtype=torch.int64),
            reached=Binary(n=1, shape=(B, N, 1), dtype=torch.bool),
            shape=(B, N),
        )
        self.observation_spec = Composite(agents=agents, shape=(B,))
        mask = torch.ones(B, N, 5, dtype=torch.bool, device=self.device)
        self.action_spec = Composite(
            agents=Composite(
                action=LiveMaskCategorical(
                    5, shape=(B, N), device=self.device, mask=mask, mask_key=MASK_KEY, live=True
                ),
                shape=(B, N),
            ),
            shape=(B,),
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded(shape=(B, N, 1)), shape=(B, N)), shape=(B,)
        )
        flag = Categorical(2, shape=(B, 1), dtype=torch.bool)
        robot_flag = Categorical(2, shape=(B, N, 1), dtype=torch.bool)
        self.done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(),
            agents=Composite(
                done=robot_flag, terminated=robot_flag.clone(), truncated=robot_flag.clone(),
                shape=(B, N),
            ),
            shape=(B,),
        )  # fmt: skip
        # the spec object whose mask follows the robots' feasible moves
        self._action_leaf = self.full_action_spec["agents", "action"]

    # ------------------------------------------------------------------
    def _observe(self, reached: torch.Tensor) -> TensorDict:
        w = self.world
        c = self.cfg
        window, goal_vec, mask = w.observe(c.R_obs, c.obs_extras, c.stale_marks, c.obs_trail)
        self._action_leaf.update_mask(mask)
        done = w.done.unsqueeze(1)  # [B, 1]
        flags = {
            "done": done.clone(),
            "terminated": done & w.success.unsqueeze(1),
            "truncated": done & ~w.success.unsqueeze(1),
        }
        robot = {k: v.unsqueeze(1).expand(w.B, w.N, 1).clone() for k, v in flags.items()}
        agents = TensorDict(
            {
                "observation": window,
                "goal_vec": goal_vec,
                "action_mask": mask,
                "goal": w.goals.clone(),
                "reached": reached.unsqueeze(-1),
                **robot,
            },
            batch_size=(w.B, w.N),
            device=self.device,
        )
        return TensorDict({"agents": agents, **flags}, batch_size=(w.B,), device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        w = self.world
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(w.B).to(self.device)
        elif tensordict is not None and ("agents", "_reset") in tensordict.keys(True):
            # robots share their world's episode: any robot's reset resets its world
            mask = tensordict.get(("agents", "_reset")).reshape(w.B, -1).any(1).to(self.device)
        mask = torch.ones(w.B, dtype=torch.bool, device=self.device) if mask is None else mask
        if self._trail is not None:  # a new episode starts without a trail
            for cells in self._trail:
                cells[mask] = -1
        if self._collision is not None:
            self._collision = self._collision & ~mask.unsqueeze(1)
        w.reset(mask)
        # A world explored at t = 0 (a tiny free component) would start done, which TorchRL
        # rejects: draw that world's next episode instead (bounded; deterministic per world).
        for _ in range(self.reset_redraws):
            again = mask & w.done
            if not bool(again.any()):
                break
            w.reset(again)
        self.goal_provider.update(w, mask=mask)
        return self._observe(torch.zeros(w.B, w.N, dtype=torch.bool, device=self.device))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        w = self.world
        actions = tensordict.get(("agents", "action"))
        fidelity = tensordict.get(("agents", "fidelity"), None)
        active = ~w.done
        if self._trail is not None:
            self._trail.append(w.robot_pos.clone())  # [B, N, 2], before the step
        info = w.step(actions)
        self._collision = info.collision
        reward = shaped_reward(self.cfg.reward, info.reached, info.moved, info.collision, info.new_cells)
        reward = reward * active.unsqueeze(1)
        self.goal_provider.update(w, fidelity)
        out = self._observe(info.reached)
        out.set(("agents", "reward"), reward.unsqueeze(-1))
        return out

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self.world.seed = int(seed)


def shaped_reward(
    cfg: RewardConfig,
    reached: torch.Tensor,
    moved: torch.Tensor,
    collision: torch.Tensor,
    new_cells: torch.Tensor,
) -> torch.Tensor:
    """EPOM-like per-robot reward [B, N] (README: reward shaping), plus `new_cell` per cell
    of new team coverage in the robot's window (off by default)."""
    reward = (
        cfg.goal * reached.float()
        + cfg.step
        + cfg.no_move * (~moved).float()
        + cfg.collision * collision.float()
    )
    return reward + cfg.new_cell * new_cells.float() if cfg.new_cell else reward


def make_env(
    size: int = 40,
    robots: int = 4,
    dynamic_obstacles: int = 8,
    batch_size: int = 4,
    seed: int = 0,
    device: str | torch.device = "cpu",
    goal_provider: GoalProvider | None = None,
    static_map=None,
    backend: str = "auto",
    **more,
) -> ExplorationEnv:
    """The exploration env of B=`batch_size` worlds; `more` are further `EnvConfig` fields,
    `static_map` an optional [H, W] bool array (True = obstacle) shared by every world,
    `backend` the world step's (World, "auto": numba on the CPU, tensor functions elsewhere).
    ConfigError (one line) on a bad argument: a wrong type, a value out of range, a misspelt
    keyword, a world with nothing to explore."""
    valid = [f for f in EnvConfig.__dataclass_fields__ if f not in ("size", "robots", "dynamic_obstacles")]
    unknown = sorted(set(more) - set(valid))
    if unknown:
        raise ConfigError(
            f"make_env: unknown keyword {unknown[0]!r}; valid: size, robots, dynamic_obstacles, "
            f"batch_size, seed, device, goal_provider, static_map, backend, {', '.join(valid)}"
        )
    cfg = EnvConfig(size=size, robots=robots, dynamic_obstacles=dynamic_obstacles, **more)
    return ExplorationEnv(
        cfg,
        batch_size,
        seed=seed,
        device=device,
        goal_provider=goal_provider,
        static_map=static_map,
        backend=backend,
    )
