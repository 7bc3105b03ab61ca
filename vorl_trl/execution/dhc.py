"""DHC (Ma, Luo, Ma, ICRA 2021) and PICO (Li et al., ICRA 2022) as learned executors.

DHC: every robot reads a 6-channel (2r+1)^2 window (r = 4: 9x9) of its own view of the world:
obstacles (cells its map treats as blocked, off-grid cells included), other robots, and four
*heuristic* channels, one per move (up, down, left, right): the cells from which that move
reduces the BFS distance to the robot's goal on the shared map M_t (the robot's known map; its
traversable cells as the planner reads them, `World.traversable`). A residual CNN encodes the
window, a GRU cell carries it over time, a communication block (multi-head attention, then a
GRU-cell update, repeated per layer) mixes the hidden states of the robot and at most
`max_comm - 1` teammates in view (Chebyshev distance <= r, nearest first), and a dueling head
gives Q(o, a) for the 5 actions. The feasibility filter S_{i,t} masks the argmax.

PICO adds a priority head (a sigmoid unit on the GRU output, trained by imitation of a coupled
planner's implicit priorities, `vorl_trl.training.dqn`) and its priority-based topology: a robot
attends only to teammates whose learned priority is higher than its own (messages flow down the
priority order), the same in-view / nearest rule on top.

Sources of every constant: `DhcNetConfig` and conf/train_dqn.yaml.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from vorl_trl.env.dynamics import UNKNOWN
from vorl_trl.env.world import World
from vorl_trl.errors import ConfigError
from vorl_trl.execution.base import REACTIVE, ExecOutput, Executor
from vorl_trl.execution.config import DhcExecutorConfig, DhcNetConfig, PicoExecutorConfig  # noqa: F401 - re-exported
from vorl_trl.integrity import CorruptFile, check_tensors, load_verified
from vorl_trl.planning.bfs import UNREACHABLE, distance_fields

DHC_CHANNELS = ("obstacle", "robots", "h_up", "h_down", "h_left", "h_right")
ASSETS = Path(__file__).resolve().parent.parent / "assets"


# ---------------------------------------------------------------------- observation
def _crops(maps: torch.Tensor, robot_pos: torch.Tensor, radius: int, fill) -> torch.Tensor:
    """maps [B, M, H, W] (M = 1: shared by the robots, M = N: one per robot) -> the (2r+1)^2
    windows around every robot [B, N, 2r+1, 2r+1]; cells off the grid read `fill`."""
    B, M, H, W = maps.shape
    N = robot_pos.shape[1]
    side = 2 * radius + 1
    padded = F.pad(maps, (radius, radius, radius, radius), value=fill)  # [B, M, H+2r, W+2r]
    ar = torch.arange(side, device=maps.device)
    rows = (robot_pos[..., 0:1] + ar).unsqueeze(-1)  # [B, N, side, 1] (padded coordinates)
    cols = (robot_pos[..., 1:2] + ar).unsqueeze(-2)  # [B, N, 1, side]
    b = torch.arange(B, device=maps.device).view(B, 1, 1, 1)
    m = torch.arange(N, device=maps.device).view(1, N, 1, 1) * (M == N)  # M = 1: map 0
    return padded[b, m, rows, cols]


def heuristic_channels(field: torch.Tensor, robot_pos: torch.Tensor, radius: int) -> torch.Tensor:
    """The four DHC heuristic channels [B, N, 4, S, S] (bool): channel k is True at a window
    cell whose neighbour in direction k (up, down, left, right) is one step closer to the robot's
    goal. field [B, N, H, W] int32: BFS distance to robot i's goal (UNREACHABLE where none)."""
    window = _crops(field, robot_pos, radius + 1, UNREACHABLE)  # [B, N, S+2, S+2]
    c = window[..., 1:-1, 1:-1]
    nbrs = (window[..., :-2, 1:-1], window[..., 2:, 1:-1], window[..., 1:-1, :-2], window[..., 1:-1, 2:])
    ok = c < UNREACHABLE
    return torch.stack([ok & (n == c - 1) for n in nbrs], dim=2)


def goal_fields(world: World) -> torch.Tensor:
    """BFS distance to each robot's goal over the robot's known map, [B, N, H, W] int32."""
    valid = (world.goals[..., 0] >= 0) & ~world.done.unsqueeze(1)
    return distance_fields(world.traversable(), world.goals.clamp_min(0), valid)


def dhc_observation(world: World, radius: int = 4) -> torch.Tensor:
    """The DHC observation of every robot, [B, N, 6, 2r+1, 2r+1] uint8 (DHC_CHANNELS)."""
    known, pos = world.known, world.robot_pos
    blocked = ~world.traversable() & (known != UNKNOWN)  # [B, H, W]
    obstacle = _crops(blocked.unsqueeze(1), pos, radius, True)  # off-grid = obstacle
    robots = _crops(world.robot_occ().unsqueeze(1), pos, radius, False).clone()
    robots[..., radius, radius] = False  # the robot itself
    heur = heuristic_channels(goal_fields(world), pos, radius)
    return torch.cat((obstacle.unsqueeze(2), robots.unsqueeze(2), heur), dim=2).to(torch.uint8)


def comm_mask(
    robot_pos: torch.Tensor, radius: int, max_comm: int, priority: torch.Tensor | None = None
) -> torch.Tensor:
    """[B, N, N] bool, [b, i, j]: robot i reads robot j's message. j is in i's view (Chebyshev
    distance <= radius) and among the `max_comm` nearest such robots (Euclidean, i itself
    included, ties to the lower index), as DHC's model.py; with `priority` [B, N] (PICO) only
    teammates of higher priority (ties: the lower index counts as higher) are candidates."""
    B, N, _ = robot_pos.shape
    d = (robot_pos.unsqueeze(2) - robot_pos.unsqueeze(1)).float()  # [B, N, N, 2]
    cand = d.abs().amax(-1) <= radius
    idx = torch.arange(N, device=robot_pos.device)
    eye = idx.view(N, 1) == idx.view(1, N)
    if priority is not None:
        p_i, p_j = priority.unsqueeze(2), priority.unsqueeze(1)
        higher = (p_j > p_i) | ((p_j == p_i) & (idx.view(1, N) < idx.view(N, 1)))
        cand = cand & (higher | eye)
    score = (d * d).sum(-1) + idx.view(1, 1, N) * 1e-3  # index tie-break
    score = score.masked_fill(~cand, float("inf"))
    k = min(max_comm, N)
    nearest = torch.zeros(B, N, N, dtype=torch.bool, device=robot_pos.device)
    nearest.scatter_(2, score.topk(k, dim=2, largest=False).indices, True)
    return nearest & cand


class _ResBlock(nn.Module):
    def __init__(self, ch: int):
        super().__init__()
        self.c1, self.c2 = nn.Conv2d(ch, ch, 3, 1, 1), nn.Conv2d(ch, ch, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.c2(F.relu(self.c1(x))) + x)


class _Attention(nn.Module):
    """Multi-head dot-product attention over the robots of one world, masked by `mask`."""

    def __init__(self, dim: int, out: int, heads: int):
        super().__init__()
        self.heads, self.out = heads, out
        self.qkv = nn.Linear(dim, 3 * out * heads)
        self.proj = nn.Linear(out * heads, out, bias=False)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        B, N, _ = x.shape
        q, k, v = self.qkv(x).view(B, N, 3, self.heads, self.out).permute(2, 0, 3, 1, 4)
        scores = q @ k.transpose(-1, -2) / self.out**0.5  # [B, heads, N, N]
        scores = scores.masked_fill(~mask.unsqueeze(1), float("-inf"))
        ctx = scores.softmax(-1) @ v  # [B, heads, N, out]
        return self.proj(ctx.transpose(1, 2).reshape(B, N, self.heads * self.out))


class DhcNet(nn.Module):
    """DHC's Q-network (PICO's with `cfg.priority`). `step` is one time step of B worlds."""

    def __init__(self, cfg: DhcNetConfig | None = None):
        super().__init__()
        self.cfg = cfg = (cfg or DhcNetConfig()).validate()
        side = 2 * cfg.obs_radius - 1  # after the first 3x3 valid convolution
        self.encoder = nn.Sequential(
            nn.Conv2d(len(DHC_CHANNELS), cfg.cnn_channels, 3), nn.ReLU(),
            *[_ResBlock(cfg.cnn_channels) for _ in range(cfg.res_blocks)],
            nn.Conv2d(cfg.cnn_channels, cfg.latent_channels, 1), nn.ReLU(), nn.Flatten(),
        )  # fmt: skip
        self.gru = nn.GRUCell(cfg.latent_channels * side * side, cfg.hidden)
        self.attn = _Attention(cfg.hidden, cfg.comm_dim, cfg.comm_heads)
        self.update = nn.GRUCell(cfg.comm_dim, cfg.hidden)
        self.adv, self.value = nn.Linear(cfg.hidden, 5), nn.Linear(cfg.hidden, 1)
        self.priority_head = nn.Linear(cfg.hidden, 1) if cfg.priority else None
        for m in self.modules():  # DHC's init: Xavier-uniform weights, zero biases
            if isinstance(m, (nn.Linear, nn.Conv2d)):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def communicate(self, h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """h [B, N, hidden], mask [B, N, N] -> h; robots with no teammate in the mask keep h."""
        talks = (mask.sum(-1) > 1).unsqueeze(-1)  # [B, N, 1]
        for _ in range(self.cfg.comm_layers):
            info = self.attn(h, mask)
            new = self.update(info.reshape(-1, info.shape[-1]), h.reshape(-1, h.shape[-1]))
            h = torch.where(talks, new.view_as(h), h)
        return h

    def q_values(self, h: torch.Tensor) -> torch.Tensor:
        """Dueling head: V(h) + A(h) - mean A(h), [..., 5]."""
        adv = self.adv(h)
        return self.value(h) + adv - adv.mean(-1, keepdim=True)

    def step(
        self, obs: torch.Tensor, pos: torch.Tensor, h: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """obs [B, N, 6, S, S], pos [B, N, 2], h [B, N, hidden] (the state before this step) ->
        (Q [B, N, 5], next h [B, N, hidden], priority logit [B, N] or None, comm mask [B, N, N])."""
        B, N = obs.shape[:2]
        latent = self.encoder(obs.reshape(B * N, *obs.shape[2:]).float())
        h = self.gru(latent, h.reshape(B * N, -1)).view(B, N, -1)
        logit = self.priority_head(h).squeeze(-1) if self.priority_head is not None else None
        mask = comm_mask(pos, self.cfg.obs_radius, self.cfg.max_comm,
                         None if logit is None else logit.detach())  # fmt: skip
        h = self.communicate(h, mask)
        return self.q_values(h), h, logit, mask

    def unroll(
        self, obs: torch.Tensor, pos: torch.Tensor, h0: torch.Tensor, init: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """A stored-state sequence: obs [B, N, S, 6, r, r], pos [B, N, S, 2], h0 [B, N, hidden]
        (the state before the first step), init [B, S] bool (an episode starts at that step: its
        state restarts from zero). Returns Q [B, N, 5] and the priority logit [B, N] (or None)
        of the last step."""
        h = h0
        for s in range(obs.shape[2]):
            h = torch.where(init[:, s].view(-1, 1, 1), torch.zeros_like(h), h)
            q, h, logit, _ = self.step(obs[:, :, s], pos[:, :, s], h)
        return q, logit


def masked_argmax(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """argmax of q [..., 5] over the feasible actions mask [..., 5] (stay is always feasible)."""
    return q.masked_fill(~mask, float("-inf")).argmax(-1)


# ---------------------------------------------------------------------- checkpoints
def default_checkpoint(algo: str) -> Path:
    """The shipped checkpoint of `algo` (dhc or pico) in vorl_trl/assets/."""
    return ASSETS / f"{algo}_policy.pt"


def load_dhc_net(checkpoint: str | Path | None, algo: str, device="cpu") -> DhcNet:
    """A DhcNet from a `vorl-train-dhc` checkpoint or a shipped asset (None: the asset)."""
    path = Path(checkpoint) if checkpoint else default_checkpoint(algo)
    if not path.is_file():
        raise ConfigError(
            f"executor={algo}: no checkpoint at {path} (train one with `vorl-train-dhc algo={algo}` "
            "and pass executor.checkpoint=RUN/checkpoints/last.pt)"
        )
    ckpt = load_verified(path, map_location=device)
    if "policy" not in ckpt or not isinstance(ckpt.get("net_config"), dict):
        raise CorruptFile(f"checkpoint {path} is no vorl-train-dhc checkpoint (no 'policy'/'net_config')")
    try:
        net = DhcNet(DhcNetConfig(**ckpt["net_config"])).to(device)
    except (TypeError, ValueError) as err:
        raise CorruptFile(f"checkpoint {path}: net_config does not describe a network ({err})") from None
    check_tensors(path, "policy", ckpt["policy"], net.state_dict())
    net.load_state_dict(ckpt["policy"])
    return net


class DhcExecutor(Executor):
    """Every robot takes the masked argmax of its Q-values; branch = REACTIVE. The GRU state
    persists over the episode (zeroed at reset)."""

    algo = "dhc"  # the shipped checkpoint's name

    def __init__(self, checkpoint: str | Path | None = None, device="cpu", net: DhcNet | None = None):
        self.device = torch.device(device)
        self.net = net if net is not None else load_dhc_net(checkpoint, self.algo, self.device)
        self.net.eval()
        self.h: torch.Tensor | None = None  # [B, N, hidden]
        self.last_mask: torch.Tensor | None = None  # [B, N, N] comm mask of the last step

    def reset(self, world: World, mask: torch.Tensor | None = None) -> None:
        if self.h is None or self.h.shape[:2] != (world.B, world.N) or mask is None:
            self.h = torch.zeros(world.B, world.N, self.net.cfg.hidden, device=self.device)
        else:
            self.h[mask.to(self.device)] = 0.0

    @torch.no_grad()
    def act(self, world: World) -> ExecOutput:
        if self.h is None or self.h.shape[:2] != (world.B, world.N):
            self.reset(world)
        obs = dhc_observation(world, self.net.cfg.obs_radius).to(self.device)
        q, self.h, _, self.last_mask = self.net.step(obs, world.robot_pos.to(self.device), self.h)
        actions = masked_argmax(q, world.action_mask().to(self.device)).to(world.device)
        return ExecOutput(actions, torch.full_like(actions, REACTIVE, dtype=torch.int8))


class PicoExecutor(DhcExecutor):
    """PICO: DHC with the learned priority topology (the checkpoint's net has the head)."""

    algo = "pico"


def net_config_dict(net: DhcNet) -> dict:
    return asdict(net.cfg)
