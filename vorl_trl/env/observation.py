"""Egocentric local observation of SPEC section 5, batched over worlds and robots."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vorl_trl.env.dynamics import OCCUPIED, UNKNOWN, flat_index, member, window_cells
from vorl_trl.env.kernels import observation_kernel

CHANNELS = ("obstacle", "dynamic", "robots", "unknown", "goal", "goal_distance")


def local_observation(
    known: torch.Tensor,
    dyn_pos: torch.Tensor,
    robot_pos: torch.Tensor,
    goals: torch.Tensor,
    radius: int,
    backend: str = "auto",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Channels of CHANNELS over a (2r+1)^2 window, and the goal offset.

    known [B, H, W] int8; dyn_pos [B, D, 2]; robot_pos, goals [B, N, 2] (goal -1 = none).
    Returns window [B, N, 6, 2r+1, 2r+1] float32 (cells off the grid are obstacles, neither
    unknown nor holding anyone) and goal_vec [B, N, 2] in [-1, 1] (offset / (H, W), zero without
    a goal). The goal cell is projected onto the window border when it lies outside.
    Channel 5 is computed from the other channels of the window alone (`window_goal_distance`).
    backend: "torch", "numba" (CPU kernel, same values) or "auto" (numba on the CPU).
    """
    if backend == "numba" or (backend == "auto" and known.device.type == "cpu"):
        return _local_observation_numba(known, dyn_pos, robot_pos, goals, radius)
    B, H, W = known.shape
    N = robot_pos.shape[1]
    side = 2 * radius + 1
    idx, inside = window_cells(robot_pos, radius, H, W)  # [B, N*K]
    k = known.view(B, -1).gather(1, idx)
    obstacle = (k >= OCCUPIED) | ~inside
    unknown = (k == UNKNOWN) & inside
    dynamic = member(idx, flat_index(dyn_pos, W), H * W) & inside
    robots = (member(idx, flat_index(robot_pos, W), H * W) & inside).view(B, N, -1)
    robots[..., (side * side) // 2] = False  # the robot itself
    has_goal = goals[..., 0] >= 0  # [B, N]
    off = (goals - robot_pos).clamp(-radius, radius) + radius
    goal = F.one_hot(off[..., 0] * side + off[..., 1], side * side).bool() & has_goal.unsqueeze(-1)
    window = torch.stack(
        (obstacle.view(B, N, -1), dynamic.view(B, N, -1), robots, unknown.view(B, N, -1), goal),
        dim=2,
    ).view(B, N, 5, side, side).float()
    window = torch.cat((window, window_goal_distance(window).unsqueeze(2)), 2)
    scale = torch.tensor([H, W], device=known.device, dtype=torch.float32)
    goal_vec = ((goals - robot_pos).float() / scale).clamp(-1, 1) * has_goal.unsqueeze(-1)
    return window, goal_vec


def window_goal_distance(window: torch.Tensor) -> torch.Tensor:
    """The goal-distance channel: [*, >=5, S, S] window -> [*, S, S] float32.

    BFS distance d from the goal cell of the window (channel 4: the goal or its projection on
    the border) over the cells that are not obstacles (channel 0; unknown cells and cells
    holding robots count as passable, the goal cell always does), 4-connected and inside the
    window only, as d / S^2; 1 where no path inside the window or no goal. It reads nothing but
    the window, so it adds no information beyond o_{i,t}: it hands the network the local detour
    around a wall, which a small CNN trained by PPO otherwise learns slowly.
    """
    lead, S = window.shape[:-3], window.shape[-1]
    obstacle = window[..., 0, :, :].reshape(-1, S, S) > 0.5
    goal = window[..., 4, :, :].reshape(-1, S, S) > 0.5
    big = float(S * S)
    passable = ~obstacle | goal
    d = torch.where(goal, 0.0, big)
    pad = torch.full((d.shape[0], S + 2, S + 2), big, device=window.device)
    for _ in range(S * S):  # a path inside the window has fewer than S^2 cells
        pad[:, 1:-1, 1:-1] = d
        up, down = pad[:, :-2, 1:-1], pad[:, 2:, 1:-1]
        left, right = pad[:, 1:-1, :-2], pad[:, 1:-1, 2:]
        near = torch.minimum(torch.minimum(up, down), torch.minimum(left, right)) + 1
        new = torch.where(passable, torch.minimum(d, near), big)
        if torch.equal(new, d):
            break
        d = new
    return (d.clamp(max=big) / big).view(*lead, S, S)


def _local_observation_numba(known, dyn_pos, robot_pos, goals, radius):
    B, N = robot_pos.shape[:2]
    side = 2 * radius + 1
    window = torch.empty(B, N, len(CHANNELS), side, side, dtype=torch.float32)
    goal_vec = torch.empty(B, N, 2, dtype=torch.float32)
    observation_kernel(
        known.contiguous().numpy(),
        dyn_pos.contiguous().numpy(),
        robot_pos.contiguous().numpy(),
        goals.contiguous().numpy(),
        radius,
        window.numpy(),
        goal_vec.numpy(),
    )
    return window, goal_vec
