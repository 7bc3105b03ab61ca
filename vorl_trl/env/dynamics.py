"""Pure tensor functions of the world's dynamics (docs/spec.md section 1). Batch first, no loops
over worlds, robots or obstacles."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vorl_trl.env.rng import keyed_uniform

# Action / heading deltas: 0 stay, 1 up (row-1), 2 down (row+1), 3 left (col-1), 4 right (col+1).
ACTION_DELTAS = torch.tensor([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=torch.long)
# Headings of dynamic obstacles are actions 1..4 minus one; reversing a heading is `h ^ 1`.
HEADING_DELTAS = ACTION_DELTAS[1:]

UNKNOWN, FREE, OCCUPIED = 0, 1, 2


def flat_index(pos: torch.Tensor, W: int) -> torch.Tensor:
    """[..., 2] (row, col) -> [...] flat cell index."""
    return pos[..., 0] * W + pos[..., 1]


def in_bounds(pos: torch.Tensor, H: int, W: int) -> torch.Tensor:
    return (pos[..., 0] >= 0) & (pos[..., 0] < H) & (pos[..., 1] >= 0) & (pos[..., 1] < W)


def gather_cells(
    grid: torch.Tensor, pos: torch.Tensor, fill: int | float | bool = 0
) -> torch.Tensor:
    """grid [B, H, W] at pos [B, K, 2] -> [B, K]; `fill` where pos is off the grid."""
    B, H, W = grid.shape
    ok = in_bounds(pos, H, W)
    idx = flat_index(pos.clamp_min(0), W).clamp_max(H * W - 1)
    out = grid.reshape(B, H * W).gather(1, idx.reshape(B, -1)).view(idx.shape)
    return torch.where(ok, out, torch.as_tensor(fill, dtype=grid.dtype, device=grid.device))


def action_mask(known: torch.Tensor, robot_pos: torch.Tensor) -> torch.Tensor:
    """Feasibility filter S_{i,t}: [B, N, 5] bool; a move off the grid or into a cell the shared map
    marks occupied is infeasible, stay always is."""
    deltas = ACTION_DELTAS.to(robot_pos.device)
    targets = robot_pos.unsqueeze(2) + deltas  # [B, N, 5, 2]
    B, N = robot_pos.shape[:2]
    cell = gather_cells(known, targets.view(B, N * 5, 2), fill=OCCUPIED).view(B, N, 5)
    mask = cell != OCCUPIED
    mask[..., 0] = True
    return mask


def member(query: torch.Tensor, keys: torch.Tensor, cells: int) -> torch.Tensor:
    """query [B, Q] flat cells (any value, off-grid ones must be < 0 or >= cells), keys [B, K]
    flat cells -> [B, Q] bool: the query cell is one of the keys. Pairwise when Q*K is small,
    through a [B, cells] grid otherwise."""
    B, Q = query.shape
    K = keys.shape[1]
    if K == 0:
        return torch.zeros(B, Q, dtype=torch.bool, device=query.device)
    if Q * K <= 2 * cells:
        return (query.unsqueeze(2) == keys.unsqueeze(1)).any(2)
    grid = torch.zeros(B, cells + 1, dtype=torch.bool, device=query.device)
    grid.scatter_(1, keys, True)
    q = torch.where((query >= 0) & (query < cells), query, cells)
    return grid.gather(1, q) & (q < cells)


def first_claim(target: torch.Tensor, claim: torch.Tensor, cells: int) -> torch.Tensor:
    """target [B, K] flat cells, claim [B, K] bool -> [B, K] bool: no lower-index claimant aims
    at the same cell (the lowest index wins a contested cell)."""
    B, K = target.shape
    idx = torch.arange(K, device=target.device)
    if K * K <= 2 * cells:
        same = (target.unsqueeze(2) == target.unsqueeze(1)) & claim.unsqueeze(1)  # [B, i, j]
        lower = idx.view(1, -1) < idx.view(-1, 1)  # j < i
        return ~(same & lower).any(2)
    winner = torch.full((B, cells), K, dtype=torch.int32, device=target.device)
    src = torch.where(claim, idx.to(torch.int32), K)
    winner.scatter_reduce_(1, target, src.expand(B, K).contiguous(), reduce="amin")
    return (winner.gather(1, target) == idx.to(torch.int32)) | ~claim


def step_dynamic_obstacles(
    static: torch.Tensor,
    dyn_pos: torch.Tensor,
    heading: torch.Tensor,
    phase: torch.Tensor,
    robot_pos: torch.Tensor,
    active: torch.Tensor,
    keys: tuple[int, torch.Tensor, torch.Tensor, torch.Tensor],
    speed: float,
    turn_prob: float,
    patrol: bool,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move the dynamic obstacles one step.

    static [B, H, W] bool; dyn_pos [B, D, 2]; heading [B, D] (0..3); phase [B, D] float;
    robot_pos [B, N, 2]; active [B] bool (finished worlds freeze).
    keys = (seed, world [B], episode [B], t [B]): the random draws are keyed by these and the
    obstacle index alone. Returns (dyn_pos, heading, phase).
    """
    B, D = heading.shape
    if D == 0:
        return dyn_pos, heading, phase
    H, W = static.shape[1:]
    dev = dyn_pos.device
    phase = phase + speed * active.unsqueeze(1)
    moving = phase >= 1.0 - 1e-6  # [B, D]
    phase = torch.where(moving, phase - 1.0, phase)

    # Cells blocked at this moment: static, other obstacles, robots.
    cand = (dyn_pos.unsqueeze(2) + HEADING_DELTAS.to(dev)).view(B, D * 4, 2)  # [B, 4D, 2]
    cflat = torch.where(in_bounds(cand, H, W), flat_index(cand, W), -1)
    taken = member(cflat, torch.cat((flat_index(dyn_pos, W), flat_index(robot_pos, W)), 1), H * W)
    feas = (~gather_cells(static, cand, fill=True) & ~taken).view(B, D, 4)

    seed, world, episode, t = keys
    j = torch.arange(D, device=dev)
    key = (seed, world[:, None], episode[:, None], t[:, None], j)
    if patrol:
        want = heading
        fwd_ok = feas.gather(2, want.unsqueeze(2)).squeeze(2)
        back = heading ^ 1
        back_ok = feas.gather(2, back.unsqueeze(2)).squeeze(2)
        new_heading = torch.where(fwd_ok, want, back)
        go = fwd_ok | back_ok
    else:
        u_turn, u_head, u_pick = (keyed_uniform(*key, purpose) for purpose in (0, 1, 2))
        turn = u_turn < turn_prob
        other = (heading + 1 + (u_head * 3).long().clamp_max(2)) % 4
        want = torch.where(turn, other, heading)
        want_ok = feas.gather(2, want.unsqueeze(2)).squeeze(2)
        n_feas = feas.sum(2)  # [B, D]
        pick = (u_pick * n_feas).long().clamp_max((n_feas - 1).clamp_min(0))
        rank = feas.long().cumsum(2) - 1  # rank of each feasible heading
        rand_heading = ((rank == pick.unsqueeze(2)) & feas).long().argmax(2)
        new_heading = torch.where(want_ok, want, rand_heading)
        go = want_ok | (n_feas > 0)
    go = go & moving
    target = dyn_pos + HEADING_DELTAS.to(dev)[new_heading] * go.unsqueeze(2)

    # Two obstacles aiming at one free cell: the lower index moves, the others stay.
    go = go & first_claim(flat_index(target, W), go, H * W)
    new_pos = torch.where(go.unsqueeze(2), target, dyn_pos)
    heading = torch.where(go, new_heading, heading)
    return new_pos, heading, phase


def resolve_robot_moves(
    robot_pos: torch.Tensor, target: torch.Tensor, H: int, W: int, max_iters: int | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Robot-robot conflicts to a fixpoint: two robots to one cell, swaps, and moves into a robot
    that stays leave the robots involved in place.

    robot_pos, target [B, N, 2]. Returns (final positions [B, N, 2], blocked [B, N] bool: a robot
    that wanted to move and was held back).
    """
    B, N = robot_pos.shape[:2]
    cur = flat_index(robot_pos, W)  # [B, N]
    tgt = flat_index(target, W)
    wants = tgt != cur
    if N == 1:
        return target, torch.zeros_like(wants)
    eye = torch.eye(N, dtype=torch.bool, device=robot_pos.device)
    for _ in range(max_iters or N + 1):
        same = (tgt.unsqueeze(2) == tgt.unsqueeze(1)) & ~eye  # [B, i, j]: one target cell
        # swap: i goes to j's cell while j goes to i's cell
        swap = (
            (tgt.unsqueeze(2) == cur.unsqueeze(1)) & (cur.unsqueeze(2) == tgt.unsqueeze(1)) & ~eye
        )
        revert = (same | swap).any(2) & (tgt != cur)
        # on the CPU stop at the fixpoint; elsewhere run every round (a round at the fixpoint
        # changes nothing) rather than ask the host each time
        if tgt.device.type == "cpu" and not bool(revert.any()):
            break
        tgt = torch.where(revert, cur, tgt)
    final = torch.stack((tgt // W, tgt % W), dim=-1)
    return final, wants & (tgt == cur)


def window_cells(
    pos: torch.Tensor, radius: int, H: int, W: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat indices of the Chebyshev-`radius` windows around pos [B, N, 2].

    Returns (idx [B, N*K] long, clamped onto the grid; inside [B, N*K] bool, False where the
    window cell lies off the grid), K = (2r+1)^2, row-major offsets.
    """
    r = torch.arange(-radius, radius + 1, device=pos.device)
    rows = pos[..., 0:1, None] + r.view(1, 1, -1, 1)  # [B, N, S, 1]
    cols = pos[..., 1:2, None] + r.view(1, 1, 1, -1)  # [B, N, 1, S]
    inside = ((rows >= 0) & (rows < H)) & ((cols >= 0) & (cols < W))  # [B, N, S, S]
    idx = rows.clamp(0, H - 1) * W + cols.clamp(0, W - 1)
    B = pos.shape[0]
    return idx.reshape(B, -1), inside.reshape(B, -1)


def sense(
    known: torch.Tensor,
    static: torch.Tensor,
    dyn_pos: torch.Tensor,
    robot_pos: torch.Tensor,
    radius: int,
    active: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Shared map update: every cell within Chebyshev `radius` of a robot takes its true value
    (occupied for static and dynamic obstacles there now, free otherwise).

    dyn_pos [B, D, 2]. known [B, H, W] int8 is updated in place (only worlds with active [B] True) and returned with
    new_cells [B, N] int: cells of each robot's window that were unknown before.
    Window cells off the grid are clamped onto the edge cell, which lies in the window too.
    """
    B, H, W = known.shape
    N = robot_pos.shape[1]
    idx, inside = window_cells(robot_pos, radius, H, W)
    flat = known.view(B, H * W)
    before = flat.gather(1, idx)
    obstacle = static.view(B, -1).gather(1, idx) | member(idx, flat_index(dyn_pos, W), H * W)
    truth = torch.where(obstacle, OCCUPIED, FREE).to(torch.int8)
    if active is not None:
        truth = torch.where(active.unsqueeze(1), truth, before)
    flat.scatter_(1, idx, truth)
    new = ((before == UNKNOWN) & inside & (truth != UNKNOWN)).view(B, N, -1).sum(2)
    return known, new


def frontiers(known: torch.Tensor) -> torch.Tensor:
    """F_t: known-free cells with at least one unknown 4-neighbour. [B, H, W] bool."""
    unk = F.pad((known == UNKNOWN).unsqueeze(1), (1, 1, 1, 1), value=False).squeeze(1)
    nbr = unk[:, :-2, 1:-1] | unk[:, 2:, 1:-1] | unk[:, 1:-1, :-2] | unk[:, 1:-1, 2:]
    return (known == FREE) & nbr
