"""Numba kernels of the world step and the local observation: the fast CPU backend.

They compute exactly what the tensor functions of `dynamics.py` and `observation.py` compute
(the tests check equality step by step), one world per parallel iteration, updating the state
arrays in place. The tensor path stays the reference and the device-agnostic (CUDA) backend.
"""

from __future__ import annotations

import types

import numba
import numpy as np

_M32 = np.uint64(0xFFFFFFFF)
# 0 stay, 1 up, 2 down, 3 left, 4 right; headings are actions 1..4 minus one.
_DR = np.array([0, -1, 1, 0, 0], dtype=np.int64)
_DC = np.array([0, 0, 0, -1, 1], dtype=np.int64)


# Below PARALLEL_MIN worlds the serial build runs: a parallel region's thread barrier costs more
# than the work of a few worlds (and much more when the cores are busy with other processes).
PARALLEL_MIN = 64
# The step's and the observation's work grows with the robots (a sensing window, an observation
# window and its goal-distance search each), so they also go parallel from PARALLEL_MIN_ROBOTS
# robots: the training batch, 16 worlds x 64 robots, ran about 2x faster (observation, and the
# whole World.step) on 2 cores than with the serial builds (an evaluation batch of 16 x 4 stays
# serial).
PARALLEL_MIN_ROBOTS = 512


def _worlds(args) -> bool:
    return args[0].shape[0] >= PARALLEL_MIN


def _worlds_or_robots(pos: int):
    """Parallel from PARALLEL_MIN worlds or PARALLEL_MIN_ROBOTS robots (args[pos]: robot_pos)."""

    def go_parallel(args) -> bool:
        B, N = args[pos].shape[:2]
        return B >= PARALLEL_MIN or B * N >= PARALLEL_MIN_ROBOTS

    return go_parallel


def _dispatch(impl, go_parallel=_worlds):
    """Parallel (prange over worlds) and serial builds of one kernel, chosen by
    `go_parallel(args)` (default: at least PARALLEL_MIN worlds).

    The serial build compiles a renamed copy of `impl`: numba's on-disk cache keys an entry by
    the function's qualified name, signature and bytecode, not by `parallel=`, so two builds of
    one function shared their cache entries and whichever compiled first served both: which code
    a 16-world training batch ran, and so its speed, depended on the order of first calls."""
    parallel = numba.njit(cache=True, parallel=True, nogil=True)(impl)
    serial = numba.njit(cache=True, nogil=True)(_renamed(impl, "_serial"))

    def kernel(*args):
        return (parallel if go_parallel(args) else serial)(*args)

    kernel.__doc__ = impl.__doc__
    kernel.__name__ = impl.__name__.lstrip("_")
    kernel.parallel, kernel.serial = parallel, serial
    return kernel


def _renamed(impl, suffix: str):
    """A copy of the function `impl` whose name and qualified name end with `suffix`."""
    copy = types.FunctionType(
        impl.__code__, impl.__globals__, impl.__name__ + suffix, impl.__defaults__,
        impl.__closure__,
    )  # fmt: skip
    copy.__qualname__ = impl.__qualname__ + suffix
    copy.__doc__, copy.__module__ = impl.__doc__, impl.__module__
    return copy


@numba.njit(cache=True, inline="always")
def _fmix32(h):
    h = h & _M32
    h = h ^ (h >> np.uint64(16))
    h = (h * np.uint64(0x85EBCA6B)) & _M32
    h = h ^ (h >> np.uint64(13))
    h = (h * np.uint64(0xC2B2AE35)) & _M32
    return h ^ (h >> np.uint64(16))


@numba.njit(cache=True)
def _mix(h, k):
    k = np.uint64(k)
    return _fmix32((h * np.uint64(0x01000193)) ^ (k & _M32) ^ ((k >> np.uint64(32)) & _M32))


@numba.njit(cache=True)
def keyed_uniform6(k0, k1, k2, k3, k4, k5):
    """Same value as rng.keyed_uniform(k0, ..., k5) for non-negative keys."""
    h = _fmix32(np.uint64(k0) + np.uint64(0x9E3779B9))
    h = _mix(h, k1)
    h = _mix(h, k2)
    h = _mix(h, k3)
    h = _mix(h, k4)
    h = _mix(h, k5)
    return np.float32(h >> np.uint64(8)) / np.float32(16777216.0)


@numba.njit(cache=True)
def _is_frontier(known, b, r, c, H, W):
    if known[b, r, c] != 1:
        return False
    if r > 0 and known[b, r - 1, c] == 0:
        return True
    if r < H - 1 and known[b, r + 1, c] == 0:
        return True
    if c > 0 and known[b, r, c - 1] == 0:
        return True
    return c < W - 1 and known[b, r, c + 1] == 0


def _step_kernel(
    static,
    known,
    frontier,
    frontier_count,
    known_count,
    robot_pos,
    dyn_pos,
    heading,
    phase,
    t,
    episode,
    world_id,
    done,
    success,
    visited,
    coverage,
    collisions,
    blocked_total,
    actions,
    seed,
    speed,
    turn_prob,
    patrol,
    radius,
    T,
    scratch,
    work,
    out_action,
    out_moved,
    out_collision,
    out_blocked,
    out_reached,
    out_new,
    out_newly_done,
    goals,
):
    """One step of every unfinished world, in place. Shapes as in `World`; out_* are [B, N]
    (out_newly_done [B]); scratch [B, H*W] int8 is all zero and left so (bit 1: obstacle at t,
    bit 2: robot at t, bit 4: obstacle at t+1); work [B, 8, max(N, D, 1)] int64 is per-world
    workspace (no allocation inside the parallel loop)."""
    B, H, W = static.shape
    N = robot_pos.shape[1]
    D = dyn_pos.shape[1]
    moving_threshold = np.float32(1.0 - 1e-6)
    for b in numba.prange(B):
        out_newly_done[b] = False
        for i in range(N):
            out_action[b, i] = 0
            out_moved[b, i] = False
            out_collision[b, i] = False
            out_blocked[b, i] = False
            out_reached[b, i] = False
            out_new[b, i] = 0
        if done[b]:
            continue
        occ = scratch[b]
        old, act, new_heading, tgt = work[b, 0], work[b, 1], work[b, 2], work[b, 3]
        cur, rt, go, won = work[b, 4], work[b, 5], work[b, 6], work[b, 7]
        for j in range(D):
            old[j] = dyn_pos[b, j, 0] * W + dyn_pos[b, j, 1]
            occ[old[j]] = 1
        for i in range(N):
            occ[robot_pos[b, i, 0] * W + robot_pos[b, i, 1]] = 2

        # Robot intentions through the feasibility filter (shared map at t).
        for i in range(N):
            a = actions[b, i]
            if a < 0 or a > 4:
                a = 0 if a < 0 else 4
            r = robot_pos[b, i, 0] + _DR[a]
            c = robot_pos[b, i, 1] + _DC[a]
            if r < 0 or r >= H or c < 0 or c >= W or known[b, r, c] == 2:
                a = 0
            act[i] = a

        # Dynamic obstacles.
        for j in range(D):
            ph = np.float32(phase[b, j] + np.float32(speed))
            moving = ph >= moving_threshold
            if moving:
                ph = np.float32(ph - np.float32(1.0))
            phase[b, j] = ph
            h0 = heading[b, j]
            new_heading[j] = h0
            go[j] = 0
            tgt[j] = old[j]
            if not moving:  # draws are keyed, not streamed: skipping them changes nothing
                continue
            feas = 0  # bit h: heading h is feasible
            n_feas = 0
            for h in range(4):
                r = dyn_pos[b, j, 0] + _DR[h + 1]
                c = dyn_pos[b, j, 1] + _DC[h + 1]
                if 0 <= r < H and 0 <= c < W and not static[b, r, c] and occ[r * W + c] == 0:
                    feas |= 1 << h
                    n_feas += 1
            if patrol:
                if feas >> h0 & 1:
                    nh, g = h0, True
                else:
                    nh, g = h0 ^ 1, (feas >> (h0 ^ 1) & 1) == 1
            else:
                want = h0
                if keyed_uniform6(seed, world_id[b], episode[b], t[b], j, 0) < np.float32(turn_prob):
                    u_head = keyed_uniform6(seed, world_id[b], episode[b], t[b], j, 1)
                    want = (h0 + 1 + min(np.int64(u_head * np.float32(3)), 2)) % 4
                if feas >> want & 1:
                    nh, g = want, True
                else:
                    u_pick = keyed_uniform6(seed, world_id[b], episode[b], t[b], j, 2)
                    pick = min(np.int64(u_pick * np.float32(n_feas)), max(n_feas - 1, 0))
                    nh, rank = 0, -1
                    for h in range(4):
                        if feas >> h & 1:
                            rank += 1
                            if rank == pick:
                                nh = h
                                break
                    g = n_feas > 0
            new_heading[j] = nh
            go[j] = 1 if g else 0
            if g:
                tgt[j] = (dyn_pos[b, j, 0] + _DR[nh + 1]) * W + dyn_pos[b, j, 1] + _DC[nh + 1]
        for j in range(D):
            won[j] = 1
            if go[j]:
                for k in range(j):
                    if go[k] and tgt[k] == tgt[j]:
                        won[j] = 0
                        break
        for j in range(D):
            if go[j] and won[j]:
                dyn_pos[b, j, 0] = tgt[j] // W
                dyn_pos[b, j, 1] = tgt[j] % W
                heading[b, j] = new_heading[j]
            occ[dyn_pos[b, j, 0] * W + dyn_pos[b, j, 1]] |= 4

        # Robot moves: collisions with obstacles, then robot-robot conflicts to a fixpoint.
        for i in range(N):
            cur[i] = robot_pos[b, i, 0] * W + robot_pos[b, i, 1]
            a = act[i]
            rt[i] = (robot_pos[b, i, 0] + _DR[a]) * W + robot_pos[b, i, 1] + _DC[a]
            if a != 0 and occ[rt[i]] & 4:
                out_collision[b, i] = True
                rt[i] = cur[i]
            out_blocked[b, i] = rt[i] != cur[i]  # wants to move; "blocked" once held back
        if N > 1:
            revert = go  # the obstacles' flags are no longer needed
            for _ in range(N + 1):
                any_revert = False
                for i in range(N):
                    revert[i] = 0
                    if rt[i] == cur[i]:
                        continue
                    for k in range(N):
                        if k != i and (rt[k] == rt[i] or (rt[i] == cur[k] and cur[i] == rt[k])):
                            revert[i] = 1
                            any_revert = True
                            break
                if not any_revert:
                    break
                for i in range(N):
                    if revert[i]:
                        rt[i] = cur[i]
        n_coll = 0
        n_block = 0
        for i in range(N):
            out_blocked[b, i] = out_blocked[b, i] and rt[i] == cur[i]
            moved = rt[i] != cur[i]
            out_moved[b, i] = moved
            out_action[b, i] = act[i] if moved else 0
            robot_pos[b, i, 0] = rt[i] // W
            robot_pos[b, i, 1] = rt[i] % W
            n_coll += out_collision[b, i]
            n_block += out_blocked[b, i]

        # Sensing: new cells per robot against the map before this step's sensing, then write.
        for i in range(N):
            r0 = robot_pos[b, i, 0]
            c0 = robot_pos[b, i, 1]
            cnt = 0
            for r in range(max(r0 - radius, 0), min(r0 + radius + 1, H)):
                for c in range(max(c0 - radius, 0), min(c0 + radius + 1, W)):
                    if known[b, r, c] == 0:
                        cnt += 1
            out_new[b, i] = cnt
        for i in range(N):
            r0 = robot_pos[b, i, 0]
            c0 = robot_pos[b, i, 1]
            for r in range(max(r0 - radius, 0), min(r0 + radius + 1, H)):
                for c in range(max(c0 - radius, 0), min(c0 + radius + 1, W)):
                    v = 2 if (static[b, r, c] or occ[r * W + c] & 4) else 1
                    if known[b, r, c] == 0:
                        known_count[b] += 1
                    known[b, r, c] = v
        for j in range(D):
            occ[old[j]] = 0
            occ[dyn_pos[b, j, 0] * W + dyn_pos[b, j, 1]] = 0
        for i in range(N):
            occ[cur[i]] = 0
        # Frontiers can only change within one cell of a sensed window.
        for i in range(N):
            r0 = robot_pos[b, i, 0]
            c0 = robot_pos[b, i, 1]
            for r in range(max(r0 - radius - 1, 0), min(r0 + radius + 2, H)):
                for c in range(max(c0 - radius - 1, 0), min(c0 + radius + 2, W)):
                    f = _is_frontier(known, b, r, c, H, W)
                    if f != frontier[b, r, c]:
                        frontier_count[b] += 1 if f else -1
                        frontier[b, r, c] = f

        # Bookkeeping and metrics.
        t[b] += 1
        collisions[b] += n_coll
        blocked_total[b] += n_block
        coverage[b, min(t[b], T)] = np.float32(known_count[b]) / np.float32(H * W)
        explored = frontier_count[b] == 0
        nd = explored or t[b] >= T
        if explored:
            success[b] = True
        if nd:
            done[b] = True
            out_newly_done[b] = True
        else:
            for i in range(N):
                visited[b, i, robot_pos[b, i, 0] * W + robot_pos[b, i, 1]] = True
        for i in range(N):
            out_reached[b, i] = (
                robot_pos[b, i, 0] == goals[b, i, 0] and robot_pos[b, i, 1] == goals[b, i, 1]
            )


def _observation_kernel(
    known, dyn_pos, robot_pos, goals, radius, visited, out_window, out_goal_vec
):
    """Same as observation.local_observation: out_window [B, N, 7, S, S] float32 (or
    [B, N, 5, S, S]: no extra channels), out_goal_vec [B, N, 2] float32; visited [B, N, H*W]
    bool, or [B, N, 1] for none."""
    B, H, W = known.shape
    N = robot_pos.shape[1]
    D = dyn_pos.shape[1]
    S = 2 * radius + 1
    for b in numba.prange(B):
        scratch = np.empty((S, S), dtype=np.int64)
        occ = np.zeros(H * W, dtype=np.int8)
        for j in range(D):
            occ[dyn_pos[b, j, 0] * W + dyn_pos[b, j, 1]] |= 1
        for i in range(N):
            occ[robot_pos[b, i, 0] * W + robot_pos[b, i, 1]] |= 2
        has_trail = visited.shape[2] == H * W
        extras = out_window.shape[2] > 5
        for i in range(N):
            r0 = robot_pos[b, i, 0]
            c0 = robot_pos[b, i, 1]
            for dr in range(S):
                for dc in range(S):
                    r = r0 + dr - radius
                    c = c0 + dc - radius
                    if 0 <= r < H and 0 <= c < W:
                        k = known[b, r, c]
                        o = occ[r * W + c]
                        out_window[b, i, 0, dr, dc] = 1.0 if k >= 2 else 0.0
                        out_window[b, i, 1, dr, dc] = 1.0 if (o & 1) else 0.0
                        out_window[b, i, 2, dr, dc] = 1.0 if (o & 2) else 0.0
                        out_window[b, i, 3, dr, dc] = 1.0 if k == 0 else 0.0
                        if extras:
                            mine = has_trail and visited[b, i, r * W + c]
                            out_window[b, i, 6, dr, dc] = 1.0 if mine else 0.0
                    else:
                        if extras:
                            out_window[b, i, 6, dr, dc] = 0.0
                        out_window[b, i, 0, dr, dc] = 1.0
                        out_window[b, i, 1, dr, dc] = 0.0
                        out_window[b, i, 2, dr, dc] = 0.0
                        out_window[b, i, 3, dr, dc] = 0.0
                    out_window[b, i, 4, dr, dc] = 0.0
            out_window[b, i, 2, radius, radius] = 0.0
            gr = goals[b, i, 0]
            gc = goals[b, i, 1]
            if gr >= 0:
                orr = min(max(gr - r0, -radius), radius) + radius
                occ_c = min(max(gc - c0, -radius), radius) + radius
                out_window[b, i, 4, orr, occ_c] = 1.0
                out_goal_vec[b, i, 0] = min(
                    max(np.float32(gr - r0) / np.float32(H), np.float32(-1)), np.float32(1)
                )
                out_goal_vec[b, i, 1] = min(
                    max(np.float32(gc - c0) / np.float32(W), np.float32(-1)), np.float32(1)
                )
            else:
                out_goal_vec[b, i, 0] = 0.0
                out_goal_vec[b, i, 1] = 0.0
            if extras:
                _window_field(out_window[b, i], S, gr - r0, gc - c0, gr >= 0, scratch)


@numba.njit(cache=True, nogil=True)
def _window_field(win, S, gr, gc, has_goal, dist):  # pragma: no cover
    """Channel 5 of one robot's window win [6+, S, S] (observation.window_goal_distance):
    gr, gc the goal offset in cells; dist [S, S] int64 scratch. Sources: the goal cell when it
    is in the window; the border (at their Manhattan distance to the goal) when it is not or
    when the centre cannot reach it inside the window."""
    R = S // 2
    big = 1 << 20
    inside = abs(gr) <= R and abs(gc) <= R
    for stage in range(2):
        if stage == 0 and not inside:
            continue
        for r in range(S):
            for c in range(S):
                h = abs(gr - (r - R)) + abs(gc - (c - R))
                passable = win[0, r, c] <= 0.5 or h == 0
                on_edge = r == 0 or r == S - 1 or c == 0 or c == S - 1
                source = h == 0 if stage == 0 else (on_edge and passable)
                dist[r, c] = h if (has_goal and source) else big
        _relax_window(win, S, gr, gc, dist)
        if dist[R, R] < big:
            break
    centre = dist[R, R]
    for r in range(S):
        for c in range(S):
            if dist[r, c] < big and centre < big:
                v = np.float32(dist[r, c] - centre) / np.float32(2 * S) + np.float32(0.5)
                win[5, r, c] = min(max(v, np.float32(0.0)), np.float32(1.0))
            else:
                win[5, r, c] = 1.0


@numba.njit(cache=True, nogil=True)
def _relax_window(win, S, gr, gc, dist):  # pragma: no cover
    """The window BFS (numba backend of `observation.relax_window`): shortest unit-step paths
    inside the window into its passable cells (no obstacle, or the goal cell) from the cells
    whose dist [S, S] is below 1 << 20 (their initial values), in place. A BFS queue merged with
    the sources sorted by initial value expands every cell in order of distance, once (the
    fixed point that relaxing until no cell improves reaches)."""
    R = S // 2
    n = S * S
    flat = dist.reshape(n)
    buf = np.empty(2 * n, dtype=np.int64)
    src, queue = buf[:n], buf[n:]  # the sources by initial value; the BFS queue
    m = 0
    for k in range(n):  # insertion sort: a window has few sources
        v = flat[k]
        if v < (1 << 20):
            p = m
            while p > 0 and flat[src[p - 1]] > v:
                src[p] = src[p - 1]
                p -= 1
            src[p] = k
            m += 1
    # a source's initial value is still flat[k] when it is reached in this order, unless a
    # nearer source got there first (then flat[k] is smaller and it is skipped as stale)
    start = np.empty(m, dtype=np.int64)
    for p in range(m):
        start[p] = flat[src[p]]
    head = tail = s = 0
    while s < m or head < tail:
        if head < tail and (s == m or flat[queue[head]] <= start[s]):
            k = queue[head]
            head += 1
        else:
            k = src[s]
            s += 1
            if start[s - 1] > flat[k]:
                continue
        d = flat[k] + 1
        r, c = k // S, k % S
        for a in range(1, 5):
            rr, cc = r + _DR[a], c + _DC[a]
            if 0 <= rr < S and 0 <= cc < S and d < dist[rr, cc]:
                if win[0, rr, cc] <= 0.5 or abs(gr - (rr - R)) + abs(gc - (cc - R)) == 0:
                    dist[rr, cc] = d
                    queue[tail] = rr * S + cc
                    tail += 1


def _action_mask_kernel(known, robot_pos, out_mask):
    """Same as dynamics.action_mask: out_mask [B, N, 5] bool."""
    B, H, W = known.shape
    N = robot_pos.shape[1]
    for b in numba.prange(B):
        for i in range(N):
            out_mask[b, i, 0] = True
            for a in range(1, 5):
                r = robot_pos[b, i, 0] + _DR[a]
                c = robot_pos[b, i, 1] + _DC[a]
                out_mask[b, i, a] = 0 <= r < H and 0 <= c < W and known[b, r, c] != 2


def _nearest_frontier_kernel(frontier, robot_pos, need, out_goals):
    """Manhattan-nearest frontier cell (ties: lowest flat index) for robots with need [B, N];
    out_goals [B, N, 2] is written only for them ((-1, -1) when there is no frontier)."""
    B, H, W = frontier.shape
    N = robot_pos.shape[1]
    for b in numba.prange(B):
        for i in range(N):
            if not need[b, i]:
                continue
            r0 = robot_pos[b, i, 0]
            c0 = robot_pos[b, i, 1]
            best = -1
            for d in range(H + W - 1):
                # cells at Manhattan distance d, scanned in row-major order
                for r in range(max(r0 - d, 0), min(r0 + d, H - 1) + 1):
                    rest = d - abs(r - r0)
                    c = c0 - rest
                    if 0 <= c < W and frontier[b, r, c]:
                        best = r * W + c
                        break
                    c = c0 + rest
                    if rest > 0 and 0 <= c < W and frontier[b, r, c]:
                        best = r * W + c
                        break
                if best >= 0:
                    break
            if best >= 0:
                out_goals[b, i, 0] = best // W
                out_goals[b, i, 1] = best % W
            else:
                out_goals[b, i, 0] = -1
                out_goals[b, i, 1] = -1


step_kernel = _dispatch(_step_kernel, _worlds_or_robots(5))
observation_kernel = _dispatch(_observation_kernel, _worlds_or_robots(2))
action_mask_kernel = _dispatch(_action_mask_kernel)
nearest_frontier_kernel = _dispatch(_nearest_frontier_kernel)
