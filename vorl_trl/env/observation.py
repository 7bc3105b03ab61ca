"""Egocentric local observation of docs/spec.md section 5, batched over worlds and robots."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vorl_trl.env.config import CHANNELS, EXTRA_CHANNELS, SPEC_CHANNELS  # noqa: F401 - re-exported
from vorl_trl.env.dynamics import OCCUPIED, UNKNOWN, action_mask, flat_index, member, window_cells
from vorl_trl.env.kernels import observation_kernel
from vorl_trl.env.threads import kernel_threads


def local_observation(
    known: torch.Tensor,
    dyn_pos: torch.Tensor,
    robot_pos: torch.Tensor,
    goals: torch.Tensor,
    radius: int,
    visited: torch.Tensor | None = None,
    backend: str = "auto",
    extras: bool = True,
    mask_out: torch.Tensor | None = None,
    dyn_last: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Channels of CHANNELS over a (2r+1)^2 window, and the goal offset.

    known [B, H, W] int8; dyn_pos [B, D, 2]; robot_pos, goals [B, N, 2] (goal -1 = none).
    visited [B, N, H*W] bool: the cells each robot has stood on this episode (its own memory,
    `World.visited`; None: none). Returns window [B, N, 7, 2r+1, 2r+1] float32 ([B, N, 5, ...],
    the SPEC's channels alone, with `extras=False`) (cells off the grid are obstacles, neither
    unknown nor holding anyone) and goal_vec [B, N, 2] in [-1, 1] (offset / (H, W), zero without
    a goal). The goal cell is projected onto the window border when it lies outside.
    Channel 5 is computed from the obstacle channel and the goal offset (`window_goal_distance`);
    channel 6 marks the window cells the robot itself has stood on. dyn_last [B, D, 2] (with
    `extras`; `World.dyn_last`) adds channel 7, the cell each dynamic obstacle stood on before
    its last move (its own cell until it first moves): with channel 1, the obstacle's heading,
    what two frames of a tracker would show ([B, N, 8, ...]).
    backend: "torch", "numba" (CPU kernel, same values) or "auto" (numba on the CPU).
    mask_out [B, N, 5] bool, when given, is filled with the action mask (`dynamics.action_mask`;
    the numba kernel computes it in the same pass).
    """
    if backend == "numba" or (backend == "auto" and known.device.type == "cpu"):
        return _local_observation_numba(
            known, dyn_pos, robot_pos, goals, radius, visited, extras, mask_out, dyn_last
        )
    if mask_out is not None:
        mask_out.copy_(action_mask(known, robot_pos))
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
    scale = torch.tensor([H, W], device=known.device, dtype=torch.float32)
    goal_vec = ((goals - robot_pos).float() / scale).clamp(-1, 1) * has_goal.unsqueeze(-1)
    if not extras:
        return window, goal_vec
    field = window_goal_distance(
        window[:, :, 0].reshape(B * N, side, side) > 0.5,
        (goals - robot_pos).view(B * N, 2),
        has_goal.view(B * N),
    )
    if visited is None:
        mine = torch.zeros(B, N, side * side, device=known.device)
    else:
        mine = (visited.gather(2, idx.view(B, N, -1)) & inside.view(B, N, -1)).float()
    window = torch.cat((window, field.view(B, N, 1, side, side), mine.view(B, N, 1, side, side)), 2)
    if dyn_last is not None:
        trail = member(idx, flat_index(dyn_last, W), H * W) & inside
        window = torch.cat((window, trail.view(B, N, 1, side, side).float()), 2)
    return window, goal_vec


def window_goal_distance(
    obstacle: torch.Tensor, offset: torch.Tensor, has_goal: torch.Tensor
) -> torch.Tensor:
    """The goal-distance channel: a local path estimate to the goal, from o_{i,t} alone.

    obstacle [M, S, S] bool (the window's obstacle channel), offset [M, 2] long (goal - robot,
    in cells), has_goal [M] bool -> [M, S, S] float32. d(c) is the shortest 4-connected path
    inside the window over cells that are not obstacles (unknown cells and robots count as
    free, the goal cell always does) to the goal cell when it lies in the window and the robot
    can reach it there; otherwise (outside, or cut off inside the window) to any border cell b
    plus the Manhattan distance from b to the goal (beyond the window, free space is assumed,
    as D* Lite does for unknown space). The channel is (d(c) - d(centre)) / (2S) + 1/2 clamped to
    [0, 1]: 1/2 at the robot, below it for cells closer to the goal, 1 where no path or no
    goal. It hands the network the detour around a wall in view, which a small CNN trained by
    PPO otherwise learns slowly; it adds nothing beyond the window and the goal offset.
    """
    M, S, _ = obstacle.shape
    R = S // 2
    dev = obstacle.device
    rel = torch.arange(S, device=dev) - R  # [S] cell offsets in the window
    dr = offset[:, 0].view(M, 1, 1) - rel.view(1, S, 1)
    dc = offset[:, 1].view(M, 1, 1) - rel.view(1, 1, S)
    h = dr.abs() + dc.abs()  # [M, S, S] Manhattan from each cell to the goal
    border = torch.zeros(S, S, dtype=torch.bool, device=dev)
    border[0], border[-1], border[:, 0], border[:, -1] = True, True, True, True
    goal = h == 0
    passable = ~obstacle | goal
    has = has_goal.view(M, 1, 1)
    d = relax_window(torch.where(goal & has, h, _BIG), passable)  # in-window paths to the goal
    # Goal outside the window, or cut off from the robot inside it: leave by the border.
    exits = d[:, R, R] >= _BIG
    if dev.type != "cpu" or bool(exits.any()):  # no host sync off the CPU
        out = relax_window(torch.where(border & passable & has, h, _BIG), passable)
        d = torch.where(exits.view(M, 1, 1), out, d)
    centre = d[:, R, R].view(M, 1, 1)
    out = ((d - centre).float() / (2 * S) + 0.5).clamp(0.0, 1.0)
    return torch.where((d < _BIG) & (centre < _BIG), out, 1.0)


_BIG = 1 << 20  # "no path" in window_goal_distance


def relax_window(
    init: torch.Tensor, passable: torch.Tensor, big: int = _BIG, steps: int | None = None
) -> torch.Tensor:
    """The window BFS (torch backend; the numba one is `kernels._relax_window`): shortest
    4-connected unit-step paths inside the window over `passable` [M, S, S] bool from sources
    with initial distances `init` [M, S, S] long (`big` elsewhere). At most `steps` rounds of
    relaxation (None: until none improves; a path inside the window has fewer than S^2 cells),
    so that with one source at 0 every cell within `steps` holds its exact distance and every
    other cell `big`."""
    M, S, _ = init.shape
    d = torch.where(passable, init, big)
    pad = torch.full((M, S + 2, S + 2), big, dtype=d.dtype, device=d.device)
    for _ in range(S * S if steps is None else steps):
        pad[:, 1:-1, 1:-1] = d
        up, down = pad[:, :-2, 1:-1], pad[:, 2:, 1:-1]
        left, right = pad[:, 1:-1, :-2], pad[:, 1:-1, 2:]
        near = torch.minimum(torch.minimum(up, down), torch.minimum(left, right)) + 1
        new = torch.where(passable, torch.minimum(d, near.clamp(max=big)), big)
        if steps is None and torch.equal(new, d):
            break
        d = new
    return d


_NO_MASK = torch.empty(0, 0, 5, dtype=torch.bool)  # the kernel's "no action mask asked"


def _local_observation_numba(
    known, dyn_pos, robot_pos, goals, radius, visited, extras, mask_out, dyn_last
):
    B, N = robot_pos.shape[:2]
    if visited is None:
        visited = torch.zeros(B, N, 1, dtype=torch.bool)  # no cell: the kernel reads none
    side = 2 * radius + 1
    channels = (EXTRA_CHANNELS + (dyn_last is not None)) if extras else SPEC_CHANNELS
    if dyn_last is None:
        dyn_last = dyn_pos  # not read: the window has no channel 7
    window = torch.empty(B, N, channels, side, side, dtype=torch.float32)
    goal_vec = torch.empty(B, N, 2, dtype=torch.float32)
    observation_kernel(
        known.contiguous().numpy(),
        dyn_pos.contiguous().numpy(),
        robot_pos.contiguous().numpy(),
        goals.contiguous().numpy(),
        radius,
        visited.contiguous().numpy(),
        dyn_last.contiguous().numpy(),
        window.numpy(),
        goal_vec.numpy(),
        (_NO_MASK if mask_out is None else mask_out).numpy(),
        kernel_threads(),
    )
    return window, goal_vec
