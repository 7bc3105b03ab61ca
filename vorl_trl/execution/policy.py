"""The reactive policy of SPEC section 5: an EPOM-like network shared by all robots.

Robots are batch entries: the network maps one robot's local observation (the (2R+1)^2 window
of `vorl_trl.env.observation.CHANNELS`), its goal offset and its action mask S_{i,t} to masked
action logits and a state value. Any leading batch dims ([B, N], [B, T, N], [M]) pass through.

`make_actor_critic` wraps it for TorchRL: a `ProbabilisticActor` over a `MaskedCategorical`
and a value operator, both on the ("agents", ...) keys of `ExplorationEnv`, sharing the trunk.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MaskedCategorical, ProbabilisticActor

from vorl_trl.env.observation import CHANNELS, SPEC_CHANNELS
from vorl_trl.registry import Registry

N_ACTIONS = 5
OBS = ("agents", "observation")
GOAL_VEC = ("agents", "goal_vec")
MASK = ("agents", "action_mask")
ACTION = ("agents", "action")
LOGITS = ("agents", "logits")
VALUE = ("agents", "state_value")
HIDDEN = ("agents", "hidden")
RNN = ("agents", "rnn_h")  # GRU state fed to the step
NEXT_RNN = ("next", "agents", "rnn_h")  # GRU state after the step


# The `policy` group (vorl-train): the network classes of the reactive branch.
POLICIES = Registry("policy")


@POLICIES.register
@dataclass
class PolicyConfig:
    """The network of the reactive branch (`policy=epom`); the defaults are the trained one's.

    `conv_channels`: 3x3 'valid' convolutions over the window (each shrinks it by 2 cells);
    `conv_strides`: their strides (empty: all 1; a stride-2 first convolution maps the 11x11
    window to 5x5 centred cells, the centre one seeing the robot's full 3x3 neighbourhood);
    `hidden`: width of the fully connected layer that joins the window features with the goal
    offset and the action mask; `gru`: a GRU cell of width `hidden` after it (recurrent memory,
    off by default for speed); `obs_radius`: R_obs of the window the network was built for;
    `goal_distance`: read the window's goal-distance channel (CHANNELS[5]) and, beside the goal
    offset, which of the 4 moves is strictly closer to the goal by it; `visited`: read the
    robot's own-trail channel (CHANNELS[6]); `dynamic_trail`: read the dynamic obstacles'
    previous cells (CHANNELS[7]: with channel 1, where each obstacle is heading; off for the
    shipped weights). Checkpoints made before a channel existed load with it off.
    """

    name: str = "epom"
    conv_channels: list[int] = field(default_factory=lambda: [16, 32])  # 11x11 -> 5x5 -> 3x3
    conv_strides: list[int] = field(default_factory=lambda: [2, 1])
    hidden: int = 128
    gru: bool = False
    obs_radius: int = 5  # EPOM's 11x11 window (R_s stays 3; README: reactive policy)
    goal_distance: bool = True
    visited: bool = True
    dynamic_trail: bool = False
    # how the window reads a stale dynamic-obstacle mark (no robot sees the cell now):
    # `blocked` as the map holds it (an obstacle; how the shipped weights were trained),
    # `passable` as free (how the shipped checkpoint reads them: README, issue 11); the training
    # env's and the allocator's `env.stale_marks` follow it
    stale_marks: str = "blocked"

    @staticmethod
    def associated_class() -> type:
        return EpomPolicy

    @property
    def channel_index(self) -> list[int]:
        """The indices into CHANNELS the network reads."""
        return [0, 1, 2, 3, 4] + [5] * self.goal_distance + [6] * self.visited + [7] * self.dynamic_trail

    @property
    def channels(self) -> int:
        return len(self.channel_index)

    @property
    def reads_extras(self) -> bool:
        """The network reads a channel beyond the SPEC's five (env.obs_extras needed)."""
        return self.channels > SPEC_CHANNELS

    @property
    def side(self) -> int:
        return 2 * self.obs_radius + 1

    @property
    def strides(self) -> list[int]:
        return list(self.conv_strides) or [1] * len(self.conv_channels)

    @property
    def feature_sides(self) -> list[int]:
        """The side of the window after each convolution ('valid', 3x3)."""
        sides, side = [], self.side
        for stride in self.strides:
            side = (side - 3) // stride + 1
            sides.append(side)
        return sides

    def validate(self) -> PolicyConfig:
        from vorl_trl.errors import ConfigError

        if self.stale_marks not in ("blocked", "passable"):
            raise ConfigError(f"policy.stale_marks must be blocked or passable, got {self.stale_marks!r}")
        if len(self.strides) != len(self.conv_channels) or any(s < 1 for s in self.strides):
            raise ConfigError(
                "policy.conv_strides: one positive stride per convolution (or [] for all 1)"
            )
        side = self.side
        for stride in self.strides:
            if side < 3 or (side - 3) % stride:
                raise ConfigError(
                    f"policy.conv_channels/conv_strides: {len(self.conv_channels)} 3x3 "
                    f"convolutions with strides {self.strides} do not tile a "
                    f"{self.side}x{self.side} window (obs_radius={self.obs_radius})"
                )
            side = (side - 3) // stride + 1
        if self.hidden < 1 or any(c < 1 for c in self.conv_channels):
            raise ConfigError("policy.hidden and policy.conv_channels must be positive")
        return self


def goal_features(goal_vec: torch.Tensor) -> torch.Tensor:
    """[M, 2] goal offset / (H, W) -> [M, 4]: the offset and its direction (offset / |offset|_1,
    zero without a goal). The offset of a goal a few cells away is ~0.05 on a 64x64 map; the
    direction makes "which move gets closer" linear in the input, which PPO otherwise struggles
    to find before the policy collapses onto `stay`."""
    direction = goal_vec / goal_vec.abs().sum(-1, keepdim=True).clamp_min(1e-6)
    return torch.cat((goal_vec, direction), -1)


def closer_moves(dist: torch.Tensor) -> torch.Tensor:
    """[M, S, S] goal-distance channel -> [M, 4]: 1 where the cell of move up, down, left, right
    from the centre is strictly closer to the goal than the centre (by that channel)."""
    r = dist.shape[-1] // 2
    centre = dist[:, r, r].unsqueeze(1)
    nbrs = torch.stack((dist[:, r - 1, r], dist[:, r + 1, r], dist[:, r, r - 1], dist[:, r, r + 1]), 1)
    return (nbrs < centre).float()


class EpomTrunk(nn.Module):
    """(observation [*, C, S, S], goal_vec [*, 2], action_mask [*, 5] [, h [*, hidden]]) ->
    features [*, hidden] (and the next GRU state [*, hidden] when `cfg.gru`)."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        cin = cfg.channels
        for cout, stride in zip(cfg.conv_channels, cfg.strides, strict=True):
            layers += [nn.Conv2d(cin, cout, 3, stride=stride), nn.ReLU()]
            cin = cout
        side = cfg.feature_sides[-1]
        self.conv = nn.Sequential(*layers, nn.Flatten())
        extra = 4 + N_ACTIONS + (4 if cfg.goal_distance else 0)
        self.fc = nn.Sequential(nn.Linear(cin * side * side + extra, cfg.hidden), nn.ReLU())
        self.gru = nn.GRUCell(cfg.hidden, cfg.hidden) if cfg.gru else None
        self.channel_index = cfg.channel_index
        self.in_order = self.channel_index == list(range(len(self.channel_index)))

    def _read(self, obs: torch.Tensor) -> torch.Tensor:
        """The channels the network reads ([M, C, S, S]; no copy when they are all of them)."""
        if self.in_order:
            return obs if obs.shape[1] == len(self.channel_index) else obs[:, : len(self.channel_index)]
        return obs[:, self.channel_index]

    def forward(
        self,
        obs: torch.Tensor,
        goal_vec: torch.Tensor,
        mask: torch.Tensor,
        h: torch.Tensor | None = None,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        lead = obs.shape[:-3]
        obs = obs.reshape(-1, *obs.shape[-3:])  # [M, 5, 7 or 8, S, S]
        feats = [
            self.conv(self._read(obs)),  # [M, F]
            goal_features(goal_vec.reshape(-1, 2)),
            mask.reshape(-1, N_ACTIONS).float(),
        ]
        if self.cfg.goal_distance:
            feats.append(closer_moves(obs[:, CHANNELS.index("goal_distance")]))
        x = torch.cat(feats, 1)
        x = self.fc(x)  # [M, hidden]
        if self.gru is None:
            return x.view(*lead, -1)
        h = torch.zeros_like(x) if h is None else h.reshape(-1, x.shape[1])
        x = self.gru(x, h)
        return x.view(*lead, -1), x.view(*lead, -1)


class EpomPolicy(nn.Module):
    """Trunk + policy head (5 logits) + value head; `forward` gives masked logits and values."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.cfg = cfg.validate()
        self.trunk = EpomTrunk(cfg)
        self.policy_head = nn.Linear(cfg.hidden, N_ACTIONS)
        self.value_head = nn.Linear(cfg.hidden, 1)
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Conv2d)):
                nn.init.orthogonal_(m.weight, gain=2**0.5)
                nn.init.zeros_(m.bias)
        # A near-uniform first policy and a near-zero first value (CleanRL's init).
        nn.init.orthogonal_(self.policy_head.weight, gain=0.01)
        nn.init.orthogonal_(self.value_head.weight, gain=1.0)

    def forward(
        self,
        obs: torch.Tensor,
        goal_vec: torch.Tensor,
        mask: torch.Tensor,
        h: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """logits [*, 5] (-inf where mask is False), value [*, 1], next GRU state or None."""
        out = self.trunk(obs, goal_vec, mask, h)
        feat, h_next = out if self.cfg.gru else (out, None)
        logits = masked_logits(self.policy_head(feat), mask)
        return logits, self.value_head(feat), h_next

    @torch.no_grad()
    def act(
        self,
        obs: torch.Tensor,
        goal_vec: torch.Tensor,
        mask: torch.Tensor,
        h: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Deterministic actions [*] (argmax of the masked logits) and the next GRU state."""
        logits, _, h_next = self(obs, goal_vec, mask, h)
        return logits.argmax(-1), h_next


def masked_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """logits [*, 5] with -inf where mask [*, 5] is False (stay is always feasible)."""
    return logits.masked_fill(~mask, float("-inf"))


def make_actor_critic(
    net: EpomPolicy,
) -> tuple[ProbabilisticActor, TensorDictSequential, TensorDictModule]:
    """TorchRL modules over the ("agents", ...) keys, sharing `net`'s trunk.

    actor: observation, goal_vec, action_mask (+ rnn_h) -> hidden, logits, state_value, action,
    action_log_prob (+ next rnn_h); one trunk pass gives both heads, so collected data already
    holds V(s_t). critic: the same inputs -> state_value [*, 1] (for GAE). value_head: hidden ->
    state_value, the critic of the PPO loss, which reads the hidden features the actor has just
    written into the same tensordict (one trunk pass per minibatch instead of two).
    """
    in_keys = [OBS, GOAL_VEC, MASK] + ([RNN] if net.cfg.gru else [])
    out_keys = [HIDDEN] + ([NEXT_RNN] if net.cfg.gru else [])
    trunk = TensorDictModule(net.trunk, in_keys=in_keys, out_keys=out_keys)
    head = TensorDictModule(net.policy_head, in_keys=[HIDDEN], out_keys=[LOGITS])
    value_head = TensorDictModule(net.value_head, in_keys=[HIDDEN], out_keys=[VALUE])
    actor = ProbabilisticActor(
        TensorDictSequential(trunk, head, value_head),
        in_keys={"logits": LOGITS, "mask": MASK},
        out_keys=[ACTION],
        distribution_class=MaskedCategorical,
        return_log_prob=True,
    )
    critic = TensorDictSequential(trunk, value_head)
    return actor, critic, value_head


# ---------------------------------------------------------------------- checkpoints
def default_checkpoint() -> Path:
    """The checkpoint shipped inside the package (trained by `vorl-train`, see its JSON)."""
    return Path(__file__).resolve().parent.parent / "assets" / "rl_policy.pt"


# What a checkpoint saved before a field existed meant by its absence (not the defaults).
_BEFORE_FIELD = {"conv_strides": [], "goal_distance": False, "visited": False}


def policy_config_from_dict(d: dict) -> PolicyConfig:
    """The PolicyConfig a checkpoint was saved with (one saved before `goal_distance` existed
    did not read that channel)."""
    d = {**_BEFORE_FIELD, **d}
    return PolicyConfig(**{k: v for k, v in d.items() if k in PolicyConfig.__dataclass_fields__})


def policy_stale_marks(path: str | Path | None = None) -> str:
    """How the policy of checkpoint `path` (the shipped one when None) reads stale marks."""
    from vorl_trl.integrity import load_verified

    ckpt = load_verified(Path(path) if path is not None else default_checkpoint())
    return policy_config_from_dict(ckpt.get("policy_config", {})).stale_marks


def load_policy(path: str | Path | None = None, device: str | torch.device = "cpu") -> EpomPolicy:
    """The network of a `vorl-train` checkpoint (the shipped one when `path` is None), in eval
    mode. Loaded with `weights_only=True`."""
    path = Path(path) if path is not None else default_checkpoint()
    from vorl_trl.integrity import CorruptFile, load_verified

    ckpt = load_verified(path, map_location=device)
    if "policy" not in ckpt or "policy_config" not in ckpt:
        raise CorruptFile(f"checkpoint {path} is no policy checkpoint (no 'policy' entry)")
    try:
        net = EpomPolicy(policy_config_from_dict(ckpt["policy_config"])).to(device)
        net.load_state_dict(ckpt["policy"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:  # a config or weights that do not fit
        lines = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()] or [type(err).__name__]
        what = f"{lines[0]} {lines[1][:200]}" if lines[0].endswith(":") and len(lines) > 1 else lines[0]
        raise CorruptFile(f"checkpoint {path}: {what} ({type(err).__name__})") from err
    return net.eval()


def policy_config_dict(cfg: PolicyConfig) -> dict:
    return asdict(cfg)
