"""The reactive policy of docs/spec.md section 5: an EPOM-like network shared by all robots.

Robots are batch entries: the network maps one robot's local observation (the (2R+1)^2 window
of `vorl_trl.env.observation.CHANNELS`), its goal offset and its action mask S_{i,t} to masked
action logits and a state value. Any leading batch dims ([B, N], [B, T, N], [M]) pass through.

`make_actor_critic` wraps it for TorchRL: a `ProbabilisticActor` over a `MaskedCategorical`
and a value operator, both on the ("agents", ...) keys of `ExplorationEnv`, sharing the trunk.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MaskedCategorical, ProbabilisticActor

from vorl_trl.env.observation import CHANNELS
from vorl_trl.execution.config import (  # noqa: F401 - re-exported
    _BEFORE_FIELD,
    POLICIES,
    PolicyConfig,
    policy_config_from_dict,
)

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
    """(observation [*, C, S, S], goal_vec [*, 2], action_mask [*, 5], and h [*, hidden] when
    `cfg.gru`) -> features [*, hidden] (and the next GRU state [*, hidden] when `cfg.gru`)."""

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


def policy_stale_marks(path: str | Path | None = None) -> str:
    """How the policy of checkpoint `path` (the shipped one when None) reads stale marks."""
    from vorl_trl.integrity import load_verified

    ckpt = load_verified(Path(path) if path is not None else default_checkpoint())
    return policy_config_from_dict(ckpt.get("policy_config", {})).stale_marks


def load_policy(path: str | Path | None = None, device: str | torch.device = "cpu") -> EpomPolicy:
    """The network of a `vorl-train` checkpoint (the shipped one when `path` is None), in eval
    mode. Loaded with `weights_only=True`."""
    path = Path(path) if path is not None else default_checkpoint()
    from vorl_trl.integrity import CorruptFile, check_tensors, load_verified

    ckpt = load_verified(path, map_location=device)
    if "policy" not in ckpt or "policy_config" not in ckpt:
        raise CorruptFile(f"checkpoint {path} is no policy checkpoint (no 'policy' entry)")
    try:
        net = EpomPolicy(policy_config_from_dict(ckpt["policy_config"])).to(device)
        check_tensors(path, "policy", ckpt["policy"], net.state_dict())
        net.load_state_dict(ckpt["policy"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:  # a config or weights that do not fit
        lines = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()] or [type(err).__name__]
        what = f"{lines[0]} {lines[1][:200]}" if lines[0].endswith(":") and len(lines) > 1 else lines[0]
        raise CorruptFile(f"checkpoint {path}: {what} ({type(err).__name__})") from err
    return net.eval()


def policy_config_dict(cfg: PolicyConfig) -> dict:
    return asdict(cfg)
