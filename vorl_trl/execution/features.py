"""Gate features, batched [B, N, F]: the 8 of docs/spec.md section 4 (`paper`, each in [0, 1]) and
the extra ones designed with the branch probe (`vorl_trl.training.probe`), chosen by `gate.features`
(a name of FEATURE_SETS)."""

from __future__ import annotations

import torch

from vorl_trl.env.dynamics import ACTION_DELTAS, UNKNOWN, flat_index, window_cells
from vorl_trl.env.world import World
from vorl_trl.execution.config import (  # noqa: F401 - re-exported
    EXTRA_FEATURES,
    FEATURE_SETS,
    NEEDS_POLICY,
    PAPER_FEATURES,
)
from vorl_trl.planning.bfs import UNREACHABLE


def crowding(robot_pos: torch.Tensor, radius: int) -> torch.Tensor:
    """Feature 1: teammates within Manhattan `radius`, divided by N - 1 (0 when N = 1). [B, N]"""
    N = robot_pos.shape[1]
    if N == 1:
        return torch.zeros(robot_pos.shape[:2], device=robot_pos.device)
    d = (robot_pos.unsqueeze(2) - robot_pos.unsqueeze(1)).abs().sum(-1)  # [B, N, N]
    near = (d <= radius) & ~torch.eye(N, dtype=torch.bool, device=robot_pos.device)
    return near.sum(-1).float() / (N - 1)


def unknown_ratio(known: torch.Tensor, centre: torch.Tensor, radius: int) -> torch.Tensor:
    """Share of unknown cells among the on-grid cells of the Chebyshev window around centre
    [B, N, 2] (features 5 and 6), on known [B, H, W] or on robot i's own map [B, N, H, W]. [B, N]"""
    B, H, W = known.shape[0], known.shape[-2], known.shape[-1]
    N = centre.shape[1]
    idx, inside = window_cells(centre.clamp_min(0), radius, H, W)
    if known.dim() == 4:
        cells = known.reshape(B, N, H * W).gather(2, idx.view(B, N, -1)).view(B, -1)
    else:
        cells = known.view(B, -1).gather(1, idx)
    unk = (cells == UNKNOWN) & inside
    return unk.view(B, N, -1).sum(-1).float() / inside.view(B, N, -1).sum(-1).clamp_min(1).float()


def blockage(world: World) -> torch.Tensor:
    """Feature 7: share of the 4 neighbours that are not free (static or dynamic obstacle on the
    map, teammate, or off the grid). [B, N]"""
    mask = world.action_mask()[..., 1:]  # off grid or occupied on the map -> False
    B, N = world.B, world.N
    W = world.W
    nbr = world.robot_pos.unsqueeze(2) + torch.tensor(
        [[-1, 0], [1, 0], [0, -1], [0, 1]], device=world.device
    )  # [B, N, 4, 2]
    nflat = flat_index(nbr, W).view(B, N * 4)
    robots = flat_index(world.robot_pos, W)  # [B, N]
    teammate = (nflat.unsqueeze(2) == robots.unsqueeze(1)).any(2).view(B, N, 4)
    return 1.0 - (mask & ~teammate).float().mean(-1)


def gate_features(
    world: World,
    dist_to_goal: torch.Tensor,
    planner_ok: torch.Tensor,
    stuck: torch.Tensor,
    interaction_radius: int = 3,
    unknown_radius: int | None = None,
) -> torch.Tensor:
    """z [B, N, 8] in the order of gate.GATE_FEATURES.

    dist_to_goal [B, N] BFS distance (UNREACHABLE when none), planner_ok [B, N] bool, stuck
    [B, N] bool (no BFS progress to the goal over the last W steps, kept by the executor).
    """
    r = world.cfg.sense_radius if unknown_radius is None else unknown_radius
    has_goal = world.goals[..., 0] >= 0
    reachable = has_goal & (dist_to_goal < UNREACHABLE)
    dist = torch.where(reachable, dist_to_goal.float() / (world.H + world.W), 1.0).clamp(0, 1)
    # the goal's window on the robot's own map (comm=limited: `robot_known` [B, N, H, W]);
    # the robot's window is the same on every map that holds what it sees now
    own_map = getattr(world, "robot_known", world.known)
    unknown_goal = torch.where(has_goal, unknown_ratio(own_map, world.goals, r), 1.0)
    return torch.stack(
        (
            crowding(world.robot_pos, interaction_radius),
            stuck.float(),
            dist,
            world.action_mask().float().sum(-1) / 5.0,
            unknown_ratio(world.known, world.robot_pos, r),
            unknown_goal,
            blockage(world),
            planner_ok.float(),
        ),
        dim=-1,
    )


def dynamic_density(world: World, radius: int | None = None) -> torch.Tensor:
    """Dynamic obstacles within Chebyshev `radius` (default R_s) of each robot, divided by the
    window's (2r + 1)^2 cells. [B, N]"""
    r = world.cfg.sense_radius if radius is None else radius
    if world.D == 0:
        return torch.zeros(world.B, world.N, device=world.device)
    cheb = (world.robot_pos.unsqueeze(2) - world.dyn_pos.unsqueeze(1)).abs().amax(-1)  # [B, N, D]
    return (cheb <= r).sum(-1).float() / float((2 * r + 1) ** 2)


def mate_proximity(robot_pos: torch.Tensor, radius: int) -> torch.Tensor:
    """1 - (Chebyshev distance to the nearest teammate) / (radius + 1), 0 beyond radius. [B, N]"""
    N = robot_pos.shape[1]
    if N == 1:
        return torch.zeros(robot_pos.shape[:2], device=robot_pos.device)
    cheb = (robot_pos.unsqueeze(2) - robot_pos.unsqueeze(1)).abs().amax(-1).float()  # [B, N, N]
    cheb = cheb + torch.eye(N, device=robot_pos.device) * 1e6
    near = cheb.amin(-1).clamp_max(radius + 1)
    return 1.0 - near / (radius + 1)


def plan_conflict(world: World, a_plan: torch.Tensor) -> torch.Tensor:
    """1 where a dynamic obstacle stands within Manhattan 1 of the cell the planner's move
    a_plan [B, N] leads to (a robot that waits counts its own cell). [B, N] float"""
    if world.D == 0:
        return torch.zeros(world.B, world.N, device=world.device)
    nxt = world.robot_pos + ACTION_DELTAS.to(world.device)[a_plan]  # [B, N, 2]
    man = (nxt.unsqueeze(2) - world.dyn_pos.unsqueeze(1)).abs().sum(-1)  # [B, N, D]
    return (man <= 1).any(-1).float()


def feature_matrix(
    names: tuple[str, ...],
    paper: torch.Tensor,
    extra: dict[str, torch.Tensor],
) -> torch.Tensor:
    """z [B, N, F] in the order of `names`, from the paper's 8 [B, N, 8] and the extra
    features [B, N] by name."""
    cols = []
    for name in names:
        if name in PAPER_FEATURES:
            cols.append(paper[..., PAPER_FEATURES.index(name)])
        else:
            cols.append(extra[name])
    return torch.stack(cols, -1)
