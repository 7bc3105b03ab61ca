"""The coupled frontier score of the paper (section IV-B, eq. 3-6), one function per equation.

Shapes: B worlds, N robots, F listed frontier candidates (see `frontiers.Frontiers`). Distances
are int32 BFS distances with UNREACHABLE for no path.
"""

from __future__ import annotations

import torch

from vorl_trl.env.dynamics import UNKNOWN
from vorl_trl.planning.bfs import UNREACHABLE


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


def repulsion_at(
    k_pos: torch.Tensor,
    k_goal: torch.Tensor,
    pos: torch.Tensor,
    goals: torch.Tensor,
    fr_cells: torch.Tensor,
    fr_flat: torch.Tensor,
    fr_valid: torch.Tensor,
    pairs: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    beta: float,
    shape: tuple[int, int],
) -> torch.Tensor:
    """Eq. 5 at the (world, robot i, frontier index) `pairs` [P] only, through per-world sums:
    r_i[f] = (sum_j k_j[f] - k_i[f]) / (N - 1), the values of `repulsion`.

    k_pos, k_goal [B, N, S, S]: `repulsion_kernel` of the windowed BFS distances around x_j and
    g_j (`distances.window_distances`; zero for g_j = none); pos, goals [B, N, 2]; fr_cells
    [B, F, 2], fr_flat, fr_valid [B, F]: the frontier list; shape (H, W). Returns [P] float.
    """
    B, N, S, _ = k_pos.shape
    H, W = shape
    F = fr_flat.shape[1]
    pb, pi, pf = pairs
    dev = k_pos.device
    if N == 1:
        return torch.zeros(pb.shape, device=dev)
    # slot[b, cell]: list index of the frontier there, F for none (last column: off the grid)
    slot = torch.full((B, H * W + 1), F, dtype=torch.long, device=dev)
    listed = torch.where(fr_valid, torch.arange(F, device=dev).expand(B, F), F)
    slot.scatter_(1, torch.where(fr_valid, fr_flat, H * W), listed)
    slot[:, H * W] = F
    total = torch.zeros(B, F + 1, device=dev)  # sum_j k_j at each listed frontier
    own = torch.zeros(pb.shape, device=dev)  # k_i at the pair's frontier
    off = torch.arange(S, device=dev) - S // 2
    cell = fr_cells[pb, pf]  # [P, 2]
    for centre, k, w in ((pos, k_pos, 1.0), (goals, k_goal, beta)):
        r = centre[..., 0, None, None] + off.view(S, 1)  # [B, N, S, 1]
        c = centre[..., 1, None, None] + off.view(1, S)  # [B, N, 1, S]
        inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        at = slot.gather(1, torch.where(inside, r * W + c, H * W).reshape(B, N * S * S))
        total.scatter_add_(1, at, (w * k).reshape(B, -1))
        rel = cell - centre[pb, pi] + S // 2  # [P, 2]: the pair's cell in robot i's window
        hit = ((rel >= 0) & (rel < S)).all(-1)
        flat = (pb * N + pi) * (S * S) + rel[:, 0].clamp(0, S - 1) * S + rel[:, 1].clamp(0, S - 1)
        own = own + w * torch.where(hit, k.reshape(-1)[flat], 0.0)
    return (total[pb, pf] - own) / (N - 1)


def minmax_normalize(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Min-max normalisation of x [..., F] over each robot's candidate set mask [..., F]
    (section IV-B, after eq. 4). A constant vector normalizes to 0; 0 outside the set."""
    x = x.float()
    lo = torch.where(mask, x, torch.inf).amin(-1, keepdim=True)
    hi = torch.where(mask, x, -torch.inf).amax(-1, keepdim=True)
    span = hi - lo
    out = torch.where(span > 0, (x - lo) / torch.where(span > 0, span, 1.0), 0.0)
    return torch.where(mask, out, 0.0)


def segment_minmax_normalize(x: torch.Tensor, seg: torch.Tensor, n: int) -> torch.Tensor:
    """`minmax_normalize` on a flat list of candidates: x [P] with robot row seg [P] in 0..n-1
    (each row's candidate set is its entries). Same values as the dense version."""
    x = x.float()
    lo = torch.full((n,), torch.inf, device=x.device).scatter_reduce(0, seg, x, "amin")[seg]
    hi = torch.full((n,), -torch.inf, device=x.device).scatter_reduce(0, seg, x, "amax")[seg]
    span = hi - lo
    return torch.where(span > 0, (x - lo) / torch.where(span > 0, span, 1.0), 0.0)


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

    u, d, r (normalized), lam, rho: broadcastable tensors, e.g. [M, F] and [M, 1], or one
    entry per candidate. Returns their broadcast shape.
    """
    return u - lam * d - rho * r


def best_candidate(score: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """argmax of score [..., F] over mask [..., F] -> index [...] (-1 when the mask is empty);
    ties go to the lower index (the lower flat cell)."""
    masked = torch.where(mask, score, -torch.inf)
    best = masked.amax(-1, keepdim=True)
    first = (mask & (masked == best)).to(torch.uint8).argmax(-1)
    return torch.where(mask.any(-1), first, -1)


def segment_best(
    score: torch.Tensor, seg: torch.Tensor, item: torch.Tensor, n: int
) -> torch.Tensor:
    """`best_candidate` on a flat list: for each row in 0..n-1, the item [P] (a list index) of
    its highest score [P], ties to the lower item; -1 for a row without candidates."""
    best = torch.full((n,), -torch.inf, device=score.device).scatter_reduce(0, seg, score, "amax")
    big = torch.iinfo(torch.int64).max
    key = torch.where(score == best[seg], item, big)
    out = torch.full((n,), big, dtype=torch.long, device=score.device)
    out.scatter_reduce_(0, seg, key, "amin")
    return torch.where(out == big, -1, out)
