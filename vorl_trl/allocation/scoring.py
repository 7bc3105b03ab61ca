"""The coupled frontier score of the paper (section IV-B, eq. 3-6), one function per equation.

Shapes: B worlds, N robots, F listed frontier candidates (see `frontiers.Frontiers`). Distances
are int32 BFS distances with UNREACHABLE for no path.
"""

from __future__ import annotations

import torch

from vorl_trl.allocation.distances import read_window
from vorl_trl.env.dynamics import UNKNOWN
from vorl_trl.planning.distance import UNREACHABLE


def utility(known: torch.Tensor, cells: torch.Tensor, radius: int) -> torch.Tensor:
    """Eq. 3: u_t[f] = number of unknown cells of M_t in the Chebyshev-`radius` window around f.

    known [B, H, W] int8; cells [B, F, 2] long. Returns [B, F] float. Cells off the grid are not
    cells of the map, so they do not count. A box filter through an integral image, read at the
    candidates only.
    """
    B, H, W = known.shape
    unk = (known == UNKNOWN).to(torch.int32)
    integral = torch.zeros(B, H + 1, W + 1, dtype=torch.int32, device=known.device)
    integral[:, 1:, 1:] = unk.cumsum(1).cumsum(2)
    r, c = cells[..., 0], cells[..., 1]
    r0, r1 = (r - radius).clamp(0, H), (r + radius + 1).clamp(0, H)
    c0, c1 = (c - radius).clamp(0, W), (c + radius + 1).clamp(0, W)
    flat = integral.view(B, -1)
    at = lambda rr, cc: flat.gather(1, rr * (W + 1) + cc)
    return (at(r1, c1) - at(r0, c1) - at(r1, c0) + at(r0, c0)).float()


def repulsion_kernel(d: torch.Tensor, radius: int, sigma: float) -> torch.Tensor:
    """The summand of eq. 5: 1{d <= R_u} exp(-d / sigma) (float, 0 for UNREACHABLE)."""
    return torch.where(d <= radius, torch.exp(-d.clamp_max(radius + 1).float() / sigma), 0.0)


def repulsion(
    d_pos: torch.Tensor,
    d_goal: torch.Tensor,
    radius: int,
    sigma_x: float,
    sigma_g: float,
    beta: float,
) -> torch.Tensor:
    """Eq. 5: r_i[f] = 1/(N-1) sum_{j!=i} 1{d(f,x_j) <= R_u} exp(-d(f,x_j)/sigma_x)
    + beta/(N-1) sum_{j!=i} 1{d(f,g_j) <= R_u} exp(-d(f,g_j)/sigma_g).

    d_pos [B, N, F]: d(f, x_j) of robot j; d_goal [B, N, F]: d(f, g_{j,t-1}), UNREACHABLE when
    g_j is none (the target term is then zero). Returns [B, N, F] float for robot i; zero when
    N = 1.
    """
    N = d_pos.shape[1]
    if N == 1:
        return torch.zeros(d_pos.shape, dtype=torch.float32, device=d_pos.device)
    k = repulsion_kernel(d_pos, radius, sigma_x) + beta * repulsion_kernel(d_goal, radius, sigma_g)
    return (k.sum(1, keepdim=True) - k) / (N - 1)  # k [B, N(j), F]: robot j's contribution


def repulsion_rows(
    k_pos: torch.Tensor,
    k_goal: torch.Tensor,
    pos: torch.Tensor,
    goals: torch.Tensor,
    fr_cells: torch.Tensor,
    fr_flat: torch.Tensor,
    rows: tuple[torch.Tensor, torch.Tensor],
    beta: float,
    H: int,
    W: int,
) -> torch.Tensor:
    """Eq. 5 for the robots `rows` = (world [M], robot [M]) only, through per-world sums:
    r_i[f] = (sum_j k_j[f] - k_i[f]) / (N - 1), same values as `repulsion`.

    k_pos, k_goal [B, N, S, S]: `repulsion_kernel` of the windowed distances around x_j and
    g_j (`distances.window_distances`, zero for g_j = none); pos, goals [B, N, 2]; fr_cells
    [B, F, 2], fr_flat [B, F]. Returns [M, F] float.
    """
    B, N, S, _ = k_pos.shape
    bi, ii = rows
    if N == 1:
        return torch.zeros(bi.shape[0], fr_flat.shape[1], device=k_pos.device)
    total = torch.zeros(B, H * W + 1, device=k_pos.device)  # last column: off-grid sink
    for centre, k, w in ((pos, k_pos, 1.0), (goals, k_goal, beta)):
        off = torch.arange(S, device=k.device) - S // 2
        r = centre[..., 0, None, None] + off.view(S, 1)  # [B, N, S, 1]
        c = centre[..., 1, None, None] + off.view(1, S)  # [B, N, 1, S]
        inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        idx = torch.where(inside, r * W + c, H * W).reshape(B, -1)
        total.scatter_add_(1, idx, (w * k).reshape(B, -1))
    cells = fr_cells[bi]  # [M, F, 2]
    own = read_window(k_pos[bi, ii], pos[bi, ii], cells, 0.0)
    own = own + beta * read_window(k_goal[bi, ii], goals[bi, ii], cells, 0.0)
    return (total.gather(1, fr_flat)[bi] - own) / (N - 1)


def minmax_normalize(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Min-max normalisation of x [..., F] over each robot's candidate set mask [..., F]
    (section IV-B, after eq. 4). A constant vector normalizes to 0; 0 outside the set."""
    x = x.float()
    lo = torch.where(mask, x, torch.inf).amin(-1, keepdim=True)
    hi = torch.where(mask, x, -torch.inf).amax(-1, keepdim=True)
    span = hi - lo
    out = torch.where(span > 0, (x - lo) / torch.where(span > 0, span, 1.0), 0.0)
    return torch.where(mask, out, 0.0)


def voronoi_partition(d: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Frontier f belongs to the robot with the smallest d(x_i, f); ties go to the lower index.

    d [B, N, F] int; valid [B, F]. Returns owner [B, F] long, -1 when no robot reaches f.
    """
    N = d.shape[1]
    key = d.long() * N + torch.arange(N, device=d.device).view(1, N, 1)  # unique: no ties left
    best = key.amin(1)  # [B, F]
    owner = best % N
    reached = (best // N < UNREACHABLE) & valid
    return torch.where(reached, owner, -1)


def candidate_sets(
    d: torch.Tensor, owner: torch.Tensor, robot: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """Robot i's candidates: the reachable frontiers of its Voronoi cell; a robot whose cell is
    empty picks from all reachable frontiers of F_t.

    d [..., F]: d(x_i, f) of robot i; owner [..., F] from `voronoi_partition`; robot [...]: i;
    valid [..., F]. All broadcast, e.g. d [B, N, F], owner [B, 1, F], robot [1, N], valid
    [B, 1, F], or one row per robot. Returns [..., F] bool.
    """
    reach = (d < UNREACHABLE) & valid
    own = (owner == robot.unsqueeze(-1)) & reach
    return torch.where(own.any(-1, keepdim=True), own, reach)


def fidelity_weights(
    p: torch.Tensor, lambda0: float, lambda1: float, rho0: float, rho1: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 6: lambda(p) = lambda0 + lambda1 (1 - p), rho(p) = rho0 + rho1 (1 - p). p [...]."""
    q = 1.0 - p.float()
    return lambda0 + lambda1 * q, rho0 + rho1 * q


def coupled_score(
    u: torch.Tensor, d: torch.Tensor, r: torch.Tensor, lam: torch.Tensor, rho: torch.Tensor
) -> torch.Tensor:
    """Eq. 4: Phi_i[f] = u[f] - lambda(p_i) d_i[f] - rho(p_i) r_i[f].

    u, d, r [..., F] (normalized); lam, rho [...]. Returns [..., F].
    """
    return u - lam.unsqueeze(-1) * d - rho.unsqueeze(-1) * r


def best_candidate(score: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """argmax of score [..., F] over mask [..., F] -> index [...] (-1 when the mask is empty);
    ties go to the lower index (the lower flat cell)."""
    masked = torch.where(mask, score, -torch.inf)
    best = masked.amax(-1, keepdim=True)
    first = (mask & (masked == best)).to(torch.uint8).argmax(-1)
    return torch.where(mask.any(-1), first, -1)
