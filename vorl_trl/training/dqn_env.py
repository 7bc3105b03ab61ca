"""The DHC / PICO training env and the replay items built from what the collector gathers.

`DhcTransform` turns an `ExplorationEnv` into DHC's interface: the 6-channel 9x9 observation
("agents", "dhc_obs"), the robots' cells ("agents", "pos") for the communication mask, DHC's
reward in place of the env's, and, for PICO, the implicit priority labels of a coupled planner
("agents", "priority_label" / "label_valid"). `make_replay_items` cuts the collected [B, T]
batches into stored-state sequences with n-step returns, one item per world and step.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import Compose, StepCounter, TensorDictPrimer, Transform, TransformedEnv

from vorl_trl.env import ExplorationEnv
from vorl_trl.env.config import EnvConfig
from vorl_trl.execution.dhc import DHC_CHANNELS, dhc_observation
from vorl_trl.training.dqn_config import DhcRewardConfig
from vorl_trl.training.envs import TRAIN_RESET_REDRAWS, make_goal_provider

OBS, POS, H = ("agents", "dhc_obs"), ("agents", "pos"), ("agents", "dhc_h")
LABEL, LABEL_OK = ("agents", "priority_label"), ("agents", "label_valid")
ACTION, MASK, REWARD = ("agents", "action"), ("agents", "action_mask"), ("agents", "reward")
PAD_POS = -100_000  # padded robots of a replay item: out of everyone's view


def dhc_reward(cfg: DhcRewardConfig, action, moved, on_goal_before, reached) -> torch.Tensor:
    """DHC's per-robot reward [B, N]: stay on goal / stay off goal / move / failed move
    (collision), and `goal` on reaching the goal (in place of the step's term)."""
    r = torch.where(on_goal_before, cfg.stay_on_goal, cfg.stay_off_goal)
    r = torch.where(action != 0, torch.where(moved, cfg.move, cfg.collision), r)
    return torch.where(reached, cfg.goal, r)


def goal_achieved(world, goal: torch.Tensor, reached: torch.Tensor) -> torch.Tensor:
    """[B, N] bool: the robot stands on the goal it held before the step, or that frontier goal
    stopped being a frontier on this step while within the robot's sensing reach (Chebyshev
    R_s + 1: its own sensing uncovered it). A frontier goal is retired as soon as it is sensed
    past, usually before the robot stands on it, so DHC's goal reward would almost never fire
    on standing alone (ours: the interface adaptation to frontier goals)."""
    has = goal[..., 0] >= 0
    g = goal.clamp_min(0)
    B = goal.shape[0]
    still = world.frontier[torch.arange(B, device=g.device).view(B, 1), g[..., 0], g[..., 1]]
    near = (world.robot_pos - g).abs().amax(-1) <= world.cfg.sense_radius + 1
    return reached | (has & ~still & near)


def implicit_priority_labels(world, planner) -> tuple[torch.Tensor, torch.Tensor]:
    """PICO's implicit priorities, label [B, N] float and valid [B, N] bool: a robot has the
    priority (1) when the coupled planner's joint move takes it in a direction that reduces its
    Manhattan distance to its goal, or keeps it on its goal; a robot the plan makes wait or
    detour yields (0). As PICO's pico_training.py derives them from ODrM*; the coupled planner
    here is the project's ICBS (`executor=icbs`). Robots without a goal are not labelled."""
    moves = planner.act(world).actions  # [B, N]
    pos, goal = world.robot_pos, world.goals
    from vorl_trl.env.dynamics import ACTION_DELTAS

    nxt = pos + ACTION_DELTAS.to(pos.device)[moves]
    before = (goal - pos).abs().sum(-1)
    after = (goal - nxt).abs().sum(-1)
    label = torch.where(moves == 0, before == 0, after < before)
    valid = (goal[..., 0] >= 0) & ~world.done.unsqueeze(1)
    return label.float(), valid


class DhcTransform(Transform):
    """DHC's observation and reward (and PICO's labels) on an `ExplorationEnv`; reads the world
    of the env it wraps (`parent.base_env.world`), like `ExplorationShaping`."""

    def __init__(self, radius: int, reward: DhcRewardConfig, labels: bool = False):
        super().__init__(in_keys=[], out_keys=[])
        self.radius, self.reward_cfg, self.labels = radius, reward, labels
        self._before = None
        self._planner = None

    def _world(self):
        env = getattr(self.parent, "base_env", None)
        if not isinstance(env, ExplorationEnv):
            raise RuntimeError(f"DhcTransform must wrap an ExplorationEnv, not {type(env).__name__}")
        return env.world

    def _observe(self, td: TensorDictBase) -> TensorDictBase:
        w = self._world()
        td.set(OBS, dhc_observation(w, self.radius))
        td.set(POS, w.robot_pos.clone())
        if self.labels:
            if self._planner is None:
                from vorl_trl.execution.icbs import IcbsExecutor

                self._planner = IcbsExecutor()
            label, ok = implicit_priority_labels(w, self._planner)
            td.set(LABEL, label)
            td.set(LABEL_OK, ok)
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        self._before = None
        if self._planner is not None:
            w = self._world()
            mask = tensordict.get("_reset", None) if tensordict is not None else None
            self._planner.reset(w, None if mask is None else mask.reshape(w.B))
        return self._observe(tensordict_reset)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        w = self._world()
        self._before = (w.robot_pos.clone(), w.goals.clone(), ~w.done)
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        w = self._world()
        pos, goal, active = self._before
        self._before = None
        moved = (w.robot_pos != pos).any(-1)
        reached = goal_achieved(w, goal, next_tensordict.get(("agents", "reached")).squeeze(-1))
        on_goal = (pos == goal).all(-1)
        r = dhc_reward(self.reward_cfg, tensordict.get(ACTION), moved, on_goal, reached)
        next_tensordict.set(REWARD, (r * active.unsqueeze(1)).unsqueeze(-1))
        return self._observe(next_tensordict)

    def transform_observation_spec(self, observation_spec):
        agents = observation_spec["agents"]
        B, N = agents.shape
        side = 2 * self.radius + 1
        dev = observation_spec.device
        agents[OBS[1]] = Unbounded(shape=(B, N, len(DHC_CHANNELS), side, side), dtype=torch.uint8, device=dev)
        agents[POS[1]] = Unbounded(shape=(B, N, 2), dtype=torch.int64, device=dev)
        if self.labels:
            agents[LABEL[1]] = Unbounded(shape=(B, N), dtype=torch.float32, device=dev)
            agents[LABEL_OK[1]] = Binary(n=N, shape=(B, N), dtype=torch.bool, device=dev)
        return observation_spec


def make_dqn_env(env_cfg: EnvConfig, allocator, num_envs: int, seed: int, world_offset: int,
                 radius: int, hidden: int, reward: DhcRewardConfig, labels: bool,
                 device="cpu") -> TransformedEnv:  # fmt: skip
    """`num_envs` worlds with DHC's interface, a step counter and a zero GRU-state primer."""
    base = ExplorationEnv(env_cfg, num_envs, seed=seed, device=device,
                          goal_provider=make_goal_provider(allocator, env_cfg),
                          world_offset=world_offset, reset_redraws=TRAIN_RESET_REDRAWS)  # fmt: skip
    B, N = num_envs, env_cfg.robots
    h = Unbounded(shape=(B, N, hidden), device=base.device)
    # the "agents" level keeps its robot dimension (a flat {H: spec} makes it [B])
    spec = Composite(agents=Composite(dhc_h=h, shape=(B, N)), shape=(B,))
    primer = TensorDictPrimer(spec, expand_specs=False, reset_key="_reset")
    return TransformedEnv(base, Compose(DhcTransform(radius, reward, labels), StepCounter(), primer))


# ---------------------------------------------------------------------- replay items
def make_replay_items(hist: TensorDictBase, seq_len: int, n_step: int, gamma: float,
                      n_max: int, labels: bool) -> tuple[TensorDict, int]:  # fmt: skip
    """Cut `hist` (collected steps [B, T], oldest first) into replay items, one per world and
    step t with seq_len - 1 steps before it and n_step - 1 after it inside `hist`. Returns the
    items [I] (robots padded to `n_max`, "valid" False on padding) and the number of leading
    steps of `hist` that no later item needs (the caller keeps hist[:, consumed:])."""
    B, T = hist.shape
    S, n = seq_len, n_step
    first, last = S - 1, T - n  # item steps t in [first, last]
    if last < first:
        return None, 0
    tt = torch.arange(first, last + 1)  # [M]
    M = tt.numel()
    agents, nagents = hist.get("agents"), hist.get("next").get("agents")
    done = hist.get(("next", "done")).squeeze(-1)  # [B, T]
    term = hist.get(("next", "terminated")).squeeze(-1)
    init = hist.get("step_count").squeeze(-1) == 0  # [B, T]
    reward = nagents.get("reward").squeeze(-1)  # [B, T, N]
    N = reward.shape[-1]
    # n-step: k = steps to the first episode end within n, else n
    k = torch.full((B, M), n, dtype=torch.long)
    ret = torch.zeros(B, M, N)
    alive = torch.ones(B, M, dtype=torch.bool)
    for j in range(n):
        ret += alive.unsqueeze(-1) * (gamma**j) * reward[:, tt + j]
        ended = alive & done[:, tt + j]
        k = torch.where(ended, j + 1, k)
        alive &= ~done[:, tt + j]
    b = torch.arange(B).view(B, 1)
    lastj = tt.view(1, M) + k - 1  # [B, M] step whose "next" is the bootstrap state
    win = tt.view(1, M, 1) + torch.arange(S).view(1, 1, S) - (S - 1)  # [1, M, S]
    # the window shifted by k: its last step (t + k, possibly past `hist`) reads "next" of lastj
    nwin = (lastj.unsqueeze(-1) + 1 + torch.arange(S).view(1, 1, S) - (S - 1)).clamp_max(T - 1)

    def seq(src: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        # src [B, T, N, ...], idx [B or 1, M, S] -> [B, M, N, S, ...]
        out = src[b.unsqueeze(-1), idx.expand(B, M, S)]  # [B, M, S, N, ...]
        return out.transpose(2, 3)

    obs, nobs = agents.get("dhc_obs"), nagents.get("dhc_obs")
    pos, npos = agents.get("pos"), nagents.get("pos")
    h, nh = agents.get("dhc_h"), nagents.get("dhc_h")
    o_seq, p_seq = seq(obs, win), seq(pos, win)
    n_o, n_p = seq(obs, nwin), seq(pos, nwin)
    # the bootstrap step reads the "next" entry of step lastj (root of lastj + 1 may be a reset)
    n_o[:, :, :, -1] = nobs[b, lastj]
    n_p[:, :, :, -1] = npos[b, lastj]
    h0 = h[b, win[..., 0].expand(B, M)]  # [B, M, N, hid]
    nh0 = nh[b, lastj] if S == 1 else h[b, nwin[..., 0]]
    i_seq = init[b.unsqueeze(-1), win.expand(B, M, S)]  # [B, M, S]
    n_i = init[b.unsqueeze(-1), nwin]
    n_i[..., -1] = False  # the bootstrap step continues the episode of step lastj
    items = {
        "obs": o_seq, "pos": p_seq, "h0": h0,
        "action": agents.get("action")[b, tt.view(1, M)],
        "action_mask": agents.get("action_mask")[b, tt.view(1, M)],
        "steps_to_next_obs": k.unsqueeze(-1).expand(B, M, N).unsqueeze(-1).float(),
    }  # fmt: skip
    nxt = {
        "obs": n_o, "pos": n_p, "h0": nh0,
        "action_mask": nagents.get("action_mask")[b, lastj],
        "reward": ret.unsqueeze(-1),
        "done": done[b, lastj].view(B, M, 1, 1).expand(B, M, N, 1),
        "terminated": term[b, lastj].view(B, M, 1, 1).expand(B, M, N, 1),
    }  # fmt: skip
    if labels:
        items["label"] = agents.get("priority_label")[b, tt.view(1, M)]
        items["label_valid"] = agents.get("label_valid")[b, tt.view(1, M)]
    items = {key: _pad(v.flatten(0, 1), n_max, key) for key, v in items.items()}
    nxt = {key: _pad(v.flatten(0, 1), n_max, key) for key, v in nxt.items()}
    valid = torch.zeros(B * M, n_max, dtype=torch.bool)
    valid[:, :N] = True
    items["valid"] = valid
    out = TensorDict(
        {
            "agents": TensorDict(items, batch_size=[B * M, n_max]),
            "init": i_seq.flatten(0, 1),
            "next": TensorDict(
                {"agents": TensorDict(nxt, batch_size=[B * M, n_max]), "init": n_i.flatten(0, 1)},
                batch_size=[B * M],
            ),
        },
        batch_size=[B * M],
    )
    # steps t >= last + 1 - (S - 1) are still needed as the windows of later items
    return out, last + 1 - (S - 1)


_PAD_FILL = {"pos": PAD_POS, "action_mask": True}


def _pad(x: torch.Tensor, n_max: int, key: str) -> torch.Tensor:
    """Pad the robot dimension (dim 1 of [I, N, ...]) to n_max."""
    N = x.shape[1]
    if N == n_max:
        return x
    shape = (x.shape[0], n_max - N, *x.shape[2:])
    fill = torch.full(shape, _PAD_FILL.get(key, 0), dtype=x.dtype)
    return torch.cat((x, fill), 1)
