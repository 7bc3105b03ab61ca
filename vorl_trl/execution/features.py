"""The 8 gate features of SPEC section 4, batched [B, N, 8], each in [0, 1]."""

from __future__ import annotations

import torch

from vorl_trl.env.dynamics import UNKNOWN, flat_index, window_cells
from vorl_trl.env.world import World
from vorl_trl.planning.distance import UNREACHABLE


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
    [B, N, 2] (features 5 and 6). [B, N]"""
    B, H, W = known.shape
    N = centre.shape[1]
    idx, inside = window_cells(centre.clamp_min(0), radius, H, W)
    unk = (known.view(B, -1).gather(1, idx) == UNKNOWN) & inside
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
    unknown_goal = torch.where(has_goal, unknown_ratio(world.known, world.goals, r), 1.0)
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
