"""Egocentric local observation of SPEC section 5, batched over worlds and robots."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vorl_trl.env.dynamics import OCCUPIED, UNKNOWN, flat_index, member, window_cells
from vorl_trl.env.kernels import observation_kernel

CHANNELS = ("obstacle", "dynamic", "robots", "unknown", "goal")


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
    Returns window [B, N, 5, 2r+1, 2r+1] float32 (cells off the grid are obstacles, neither
    unknown nor holding anyone) and goal_vec [B, N, 2] in [-1, 1] (offset / (H, W), zero without
    a goal). The goal cell is projected onto the window border when it lies outside.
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
    )
    scale = torch.tensor([H, W], device=known.device, dtype=torch.float32)
    goal_vec = ((goals - robot_pos).float() / scale).clamp(-1, 1) * has_goal.unsqueeze(-1)
    return window.view(B, N, len(CHANNELS), side, side).float(), goal_vec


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
