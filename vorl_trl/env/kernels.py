"""Numba kernels of the world step and the local observation: the fast CPU backend.

They compute exactly what the tensor functions of `dynamics.py` and `observation.py` compute
(the tests check equality step by step), one world per parallel iteration, updating the state
arrays in place. The tensor path stays the reference and the device-agnostic (CUDA) backend.
"""

from __future__ import annotations

import inspect
import types
from collections import namedtuple

import numba
import numpy as np

from vorl_trl.env.threads import kernel_threads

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


# About how long numba takes to compile the world's kernels on one core (cache=True keeps them
# on disk afterwards: later processes load them in a fraction of a second).
COLD_COMPILE_S = 30
_noted = False


WORLD_KERNELS = ("vorl_trl.env.kernels", "vorl_trl.env.generation")


def cold_kernels(modules: tuple[str, ...] = WORLD_KERNELS) -> list[str]:
    """The modules of `modules` (imported ones) whose numba kernels all lack compiled code in
    numba's on-disk cache for the current source (a fresh install, or the source changed: the
    cache is per source file), none of them run in this process yet: the first calls compile
    them. Empty when numba's cache internals are not as expected."""
    import sys

    cold = []
    for name in modules:
        module = sys.modules.get(name)
        kernels = [obj for obj in vars(module or types.SimpleNamespace()).values()
                   if isinstance(obj, numba.core.registry.CPUDispatcher)]  # fmt: skip
        try:
            if kernels and not any(k.overloads or k._cache._cache_file._load_index() for k in kernels):
                cold.append(name)  # _load_index: {} when missing or stale
        except Exception:  # noqa: BLE001 - numba internals: say nothing rather than fail
            return []
    return cold


def note_cold_compile(modules: tuple[str, ...] = WORLD_KERNELS) -> None:
    """One line on stderr, once per process, before the kernels of `modules` are first compiled
    (a fresh install or a changed source): the first step then takes about COLD_COMPILE_S."""
    global _noted
    if _noted:
        return
    _noted = True
    if cold_kernels(modules):
        import sys

        print(f"vorl-trl: compiling kernels (first run, ~{COLD_COMPILE_S} s; cached afterwards)...",
              file=sys.stderr, flush=True)  # fmt: skip


def parallel_worthwhile(worlds: int, robots: int) -> bool:
    """Whether one kernel call over `worlds` worlds of `robots` robots goes parallel."""
    return worlds >= PARALLEL_MIN or worlds * robots >= PARALLEL_MIN_ROBOTS


def _dispatch(impl, robot_pos, per_robot: bool = True):
    """Parallel (prange over worlds) and serial builds of one kernel, chosen per call by
    `parallel_worthwhile` on the shape of the argument named `robot_pos` ([B, N, 2]; "s.x":
    field x of the namedtuple argument s); with per_robot=False (light work per robot) by the
    worlds alone. `robot_pos` may instead be a function of the call's arguments that says
    whether to go parallel.

    The serial build compiles a renamed copy of `impl`: numba's on-disk cache keys an entry by
    the function's qualified name, signature and bytecode, not by `parallel=`, so two builds of
    one function shared their cache entries and whichever compiled first served both: which code
    a 16-world training batch ran, and so its speed, depended on the order of first calls.
    With one worker (env.threads.kernel_threads) the serial build always runs."""
    parallel = numba.njit(cache=True, parallel=True, nogil=True)(impl)
    serial = numba.njit(cache=True, nogil=True)(_renamed(impl, "_serial"))
    if callable(robot_pos):
        go_parallel = robot_pos
    else:
        arg, _, field = robot_pos.partition(".")
        position = list(inspect.signature(impl).parameters).index(arg)

        def go_parallel(args) -> bool:
            pos = getattr(args[position], field) if field else args[position]
            return parallel_worthwhile(pos.shape[0], pos.shape[1] if per_robot else 0)

    def kernel(*args):
        return (parallel if go_parallel(args) and kernel_threads() > 1 else serial)(*args)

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


# The step kernel's arguments, packed by name (numba types a namedtuple of arrays field by field).
StepState = namedtuple(
    "StepState",
    "static known frontier frontier_count known_count robot_pos dyn_pos dyn_heading dyn_phase t "
    "episode world_id done success visited coverage collisions blocked goals",
)
StepParams = namedtuple("StepParams", "seed speed turn_prob patrol radius T")
StepOut = namedtuple("StepOut", "action moved collision blocked reached new_cells newly_done")
# Per-world workspace (no allocation inside the parallel loop): occ [B, H*W] int8, all zero
# between steps (bit 1: obstacle at t, bit 2: robot at t, bit 4: obstacle at t+1); lanes
# [B, 8, max(N, D, 1)] int64; cells [B, 2, N*(2r+1)^2] int32 (cells sensed for the first
# time, cells whose known value flipped).
StepWork = namedtuple("StepWork", "occ lanes cells")


def _step_kernel(s, actions, p, work, out):
    """One step of every unfinished world, in place: s a StepState of `World`'s arrays,
    actions [B, N] int64, p StepParams, work StepWork, out StepOut ([B, N] arrays, newly_done
    [B])."""
    B = s.static.shape[0]
    for b in numba.prange(B):
        _clear_outputs(out, b)
        if s.done[b]:
            continue
        occ, lanes = work.occ[b], work.lanes[b]
        _mark_occupancy(s, b, occ, lanes[0])
        _feasible_actions(s, actions, b, lanes[1])
        _move_obstacles(s, p, b, occ, lanes)
        n_coll, n_block = _move_robots(s, b, occ, lanes, out)
        _sense(s, p.radius, b, occ, work.cells[b], out)
        _clear_occupancy(s, b, occ, lanes[0], lanes[4])
        _bookkeeping(s, p.T, b, n_coll, n_block, out)


@numba.njit(cache=True, nogil=True)
def _clear_outputs(out, b):
    out.newly_done[b] = False
    for i in range(out.action.shape[1]):
        out.action[b, i] = 0
        out.moved[b, i] = False
        out.collision[b, i] = False
        out.blocked[b, i] = False
        out.reached[b, i] = False
        out.new_cells[b, i] = 0


@numba.njit(cache=True, nogil=True)
def _mark_occupancy(s, b, occ, old):
    """occ bit 1 at the obstacles, bit 2 at the robots (positions at t); old [D] their cells."""
    W = s.static.shape[2]
    for j in range(s.dyn_pos.shape[1]):
        old[j] = s.dyn_pos[b, j, 0] * W + s.dyn_pos[b, j, 1]
        occ[old[j]] = 1
    for i in range(s.robot_pos.shape[1]):
        occ[s.robot_pos[b, i, 0] * W + s.robot_pos[b, i, 1]] = 2


@numba.njit(cache=True, nogil=True)
def _feasible_actions(s, actions, b, act):
    """act [N]: the actions clamped to 0..4 through the feasibility filter (map at t)."""
    _, H, W = s.static.shape
    for i in range(s.robot_pos.shape[1]):
        a = actions[b, i]
        if a < 0 or a > 4:
            a = 0 if a < 0 else 4
        r = s.robot_pos[b, i, 0] + _DR[a]
        c = s.robot_pos[b, i, 1] + _DC[a]
        if r < 0 or r >= H or c < 0 or c >= W or s.known[b, r, c] == 2:
            a = 0
        act[i] = a


@numba.njit(cache=True, nogil=True)
def _move_obstacles(s, p, b, occ, lanes):
    """Dynamic obstacles of world b (dynamics.step_dynamic_obstacles); marks occ bit 4 at
    their cells at t+1. lanes: 0 old cells, 2 headings, 3 targets, 6 go, 7 won."""
    _, H, W = s.static.shape
    D = s.dyn_pos.shape[1]
    old, new_heading, tgt, go, won = lanes[0], lanes[2], lanes[3], lanes[6], lanes[7]
    moving_threshold = np.float32(1.0 - 1e-6)
    for j in range(D):
        ph = np.float32(s.dyn_phase[b, j] + np.float32(p.speed))
        moving = ph >= moving_threshold
        if moving:
            ph = np.float32(ph - np.float32(1.0))
        s.dyn_phase[b, j] = ph
        h0 = s.dyn_heading[b, j]
        new_heading[j] = h0
        go[j] = 0
        tgt[j] = old[j]
        if not moving:  # draws are keyed, not streamed: skipping them changes nothing
            continue
        feas = 0  # bit h: heading h is feasible
        n_feas = 0
        for h in range(4):
            r = s.dyn_pos[b, j, 0] + _DR[h + 1]
            c = s.dyn_pos[b, j, 1] + _DC[h + 1]
            if 0 <= r < H and 0 <= c < W and not s.static[b, r, c] and occ[r * W + c] == 0:
                feas |= 1 << h
                n_feas += 1
        if p.patrol:
            if feas >> h0 & 1:
                nh, g = h0, True
            else:
                nh, g = h0 ^ 1, (feas >> (h0 ^ 1) & 1) == 1
        else:
            nh, g = _random_heading(s, p, b, j, h0, feas, n_feas)
        new_heading[j] = nh
        go[j] = 1 if g else 0
        if g:
            tgt[j] = (s.dyn_pos[b, j, 0] + _DR[nh + 1]) * W + s.dyn_pos[b, j, 1] + _DC[nh + 1]
    for j in range(D):  # two obstacles entering one cell: the lower index wins
        won[j] = 1
        if go[j]:
            for k in range(j):
                if go[k] and tgt[k] == tgt[j]:
                    won[j] = 0
                    break
    for j in range(D):
        if go[j] and won[j]:
            s.dyn_pos[b, j, 0] = tgt[j] // W
            s.dyn_pos[b, j, 1] = tgt[j] % W
            s.dyn_heading[b, j] = new_heading[j]
        occ[s.dyn_pos[b, j, 0] * W + s.dyn_pos[b, j, 1]] |= 4


@numba.njit(cache=True, nogil=True)
def _random_heading(s, p, b, j, h0, feas, n_feas):
    """(heading, goes) of random-walk obstacle j: turn with turn_prob, else keep h0; an
    infeasible wish takes a uniform feasible heading (feas: bit h = heading h is free)."""
    key = (p.seed, s.world_id[b], s.episode[b], s.t[b], j)
    want = h0
    if keyed_uniform6(*key, 0) < np.float32(p.turn_prob):
        u_head = keyed_uniform6(*key, 1)
        want = (h0 + 1 + min(np.int64(u_head * np.float32(3)), 2)) % 4
    if feas >> want & 1:
        return want, True
    u_pick = keyed_uniform6(*key, 2)
    pick = min(np.int64(u_pick * np.float32(n_feas)), max(n_feas - 1, 0))
    rank = -1
    for h in range(4):
        if feas >> h & 1:
            rank += 1
            if rank == pick:
                return h, True
    return 0, n_feas > 0


@numba.njit(cache=True, nogil=True)
def _move_robots(s, b, occ, lanes, out):
    """Robot moves of world b: collisions with the obstacles' cells at t+1 (occ bit 4), then
    robot-robot conflicts to a fixpoint (dynamics.resolve_robot_moves). lanes: 1 actions,
    4 cells at t, 5 targets, 6 scratch. Returns (collisions, blocked moves)."""
    W = s.static.shape[2]
    N = s.robot_pos.shape[1]
    act, cur, rt, revert = lanes[1], lanes[4], lanes[5], lanes[6]
    for i in range(N):
        cur[i] = s.robot_pos[b, i, 0] * W + s.robot_pos[b, i, 1]
        a = act[i]
        rt[i] = (s.robot_pos[b, i, 0] + _DR[a]) * W + s.robot_pos[b, i, 1] + _DC[a]
        if a != 0 and occ[rt[i]] & 4:
            out.collision[b, i] = True
            rt[i] = cur[i]
        out.blocked[b, i] = rt[i] != cur[i]  # wants to move; "blocked" once held back
    if N > 1:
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
        out.blocked[b, i] = out.blocked[b, i] and rt[i] == cur[i]
        moved = rt[i] != cur[i]
        out.moved[b, i] = moved
        out.action[b, i] = act[i] if moved else 0
        s.robot_pos[b, i, 0] = rt[i] // W
        s.robot_pos[b, i, 1] = rt[i] % W
        n_coll += out.collision[b, i]
        n_block += out.blocked[b, i]
    return n_coll, n_block


@numba.njit(cache=True, nogil=True)
def _sense(s, radius, b, occ, cells, out):
    """Shared map of world b (dynamics.sense) and its frontiers, in one pass over the windows.

    A cell sensed for the first time is written with bit 4 set until every window is done,
    so that a robot counts as new the cells no window held before this step (out.new_cells);
    cells [2, K] lists the first-time cells and the cells whose value flipped. Frontiers can
    only change at those cells and at the neighbours of first-time cells."""
    _, H, W = s.static.shape
    first, flipped = cells[0], cells[1]
    known, static = s.known[b], s.static[b]
    n_first = 0
    n_flip = 0
    for i in range(s.robot_pos.shape[1]):
        r0 = s.robot_pos[b, i, 0]
        c0 = s.robot_pos[b, i, 1]
        c_lo, c_hi = max(c0 - radius, 0), min(c0 + radius + 1, W)
        cnt = 0
        for r in range(max(r0 - radius, 0), min(r0 + radius + 1, H)):
            row = r * W
            for c in range(c_lo, c_hi):
                k = known[r, c]
                v = 2 if (static[r, c] or occ[row + c] & 4) else 1
                if k == 0:
                    known[r, c] = v | 4
                    first[n_first] = row + c
                    n_first += 1
                    cnt += 1
                elif k & 4:
                    cnt += 1
                elif k != v:
                    known[r, c] = v
                    flipped[n_flip] = row + c
                    n_flip += 1
        out.new_cells[b, i] = cnt
    s.known_count[b] += n_first
    for q in range(n_first):
        s.known[b, first[q] // W, first[q] % W] &= 3
    for q in range(n_flip):
        _update_frontier(s, b, flipped[q] // W, flipped[q] % W, H, W)
    for q in range(n_first):
        r, c = first[q] // W, first[q] % W
        _update_frontier(s, b, r, c, H, W)
        if r > 0:
            _update_frontier(s, b, r - 1, c, H, W)
        if r < H - 1:
            _update_frontier(s, b, r + 1, c, H, W)
        if c > 0:
            _update_frontier(s, b, r, c - 1, H, W)
        if c < W - 1:
            _update_frontier(s, b, r, c + 1, H, W)


@numba.njit(cache=True, nogil=True, inline="always")
def _update_frontier(s, b, r, c, H, W):
    f = _is_frontier(s.known, b, r, c, H, W)
    if f != s.frontier[b, r, c]:
        s.frontier_count[b] += 1 if f else -1
        s.frontier[b, r, c] = f


@numba.njit(cache=True, nogil=True)
def _clear_occupancy(s, b, occ, old, cur):
    """Back to all zero: the obstacles' cells at t (old) and t+1, the robots' at t (cur)."""
    W = s.static.shape[2]
    for j in range(s.dyn_pos.shape[1]):
        occ[old[j]] = 0
        occ[s.dyn_pos[b, j, 0] * W + s.dyn_pos[b, j, 1]] = 0
    for i in range(s.robot_pos.shape[1]):
        occ[cur[i]] = 0


@numba.njit(cache=True, nogil=True)
def _bookkeeping(s, T, b, n_coll, n_block, out):
    """t, collision and blocked counters, coverage, done / success, visited cells, reached."""
    _, H, W = s.static.shape
    N = s.robot_pos.shape[1]
    s.t[b] += 1
    s.collisions[b] += n_coll
    s.blocked[b] += n_block
    s.coverage[b, min(s.t[b], T)] = np.float32(s.known_count[b]) / np.float32(H * W)
    explored = s.frontier_count[b] == 0
    if explored:
        s.success[b] = True
    if explored or s.t[b] >= T:
        s.done[b] = True
        out.newly_done[b] = True
    else:
        for i in range(N):
            s.visited[b, i, s.robot_pos[b, i, 0] * W + s.robot_pos[b, i, 1]] = True
    for i in range(N):
        out.reached[b, i] = (
            s.robot_pos[b, i, 0] == s.goals[b, i, 0] and s.robot_pos[b, i, 1] == s.goals[b, i, 1]
        )


def _observation_kernel(
    known, dyn_pos, robot_pos, goals, radius, visited, dyn_last, out_window, out_goal_vec,
    out_mask, chunks,
):  # fmt: skip
    """Same as observation.local_observation: out_window [B, N, 7, S, S] float32 (or
    [B, N, 5, S, S]: no extra channels; [B, N, 8, S, S]: channel 7 from dyn_last [B, D, 2] as
    well), out_goal_vec [B, N, 2] float32; visited [B, N, H*W]
    bool, or [B, N, 1] for none; out_mask [B, N, 5] bool gets dynamics.action_mask as well
    ([0, 0, 5]: not asked). The obstacles and robots are marked from their positions (a few
    per window), so a world allocates nothing; the worlds run in `chunks` blocks (the kernel's
    workers), each with one goal-distance scratch."""
    B, H, W = known.shape
    N = robot_pos.shape[1]
    D = dyn_pos.shape[1]
    S = 2 * radius + 1
    has_trail = visited.shape[2] == H * W
    extras = out_window.shape[2] > 5
    trail = out_window.shape[2] > 7
    with_mask = out_mask.shape[0] > 0
    n_chunks = max(min(chunks, B), 1)
    for chunk in numba.prange(n_chunks):
        scratch = np.empty((S, S), dtype=np.int64)
        for b in range(chunk * B // n_chunks, (chunk + 1) * B // n_chunks):
            for i in range(N):
                r0 = robot_pos[b, i, 0]
                c0 = robot_pos[b, i, 1]
                win = out_window[b, i]
                for dr in range(S):
                    r = r0 + dr - radius
                    for dc in range(S):
                        c = c0 + dc - radius
                        if 0 <= r < H and 0 <= c < W:
                            k = known[b, r, c]
                            win[0, dr, dc] = 1.0 if k >= 2 else 0.0
                            win[3, dr, dc] = 1.0 if k == 0 else 0.0
                            if extras:
                                mine = has_trail and visited[b, i, r * W + c]
                                win[6, dr, dc] = 1.0 if mine else 0.0
                        else:
                            win[0, dr, dc] = 1.0
                            win[3, dr, dc] = 0.0
                            if extras:
                                win[6, dr, dc] = 0.0
                        win[1, dr, dc] = 0.0
                        win[2, dr, dc] = 0.0
                        win[4, dr, dc] = 0.0
                for j in range(D):  # the obstacles stand on the grid
                    dr = dyn_pos[b, j, 0] - r0 + radius
                    dc = dyn_pos[b, j, 1] - c0 + radius
                    if 0 <= dr < S and 0 <= dc < S:
                        win[1, dr, dc] = 1.0
                if trail:
                    win[7] = 0.0
                    for j in range(D):
                        dr = dyn_last[b, j, 0] - r0 + radius
                        dc = dyn_last[b, j, 1] - c0 + radius
                        if 0 <= dr < S and 0 <= dc < S:
                            win[7, dr, dc] = 1.0
                for k in range(N):
                    dr = robot_pos[b, k, 0] - r0 + radius
                    dc = robot_pos[b, k, 1] - c0 + radius
                    if k != i and 0 <= dr < S and 0 <= dc < S:
                        win[2, dr, dc] = 1.0
                win[2, radius, radius] = 0.0
                gr = goals[b, i, 0]
                gc = goals[b, i, 1]
                if gr >= 0:
                    orr = min(max(gr - r0, -radius), radius) + radius
                    occ_c = min(max(gc - c0, -radius), radius) + radius
                    win[4, orr, occ_c] = 1.0
                    out_goal_vec[b, i, 0] = min(
                        max(np.float32(gr - r0) / np.float32(H), np.float32(-1)), np.float32(1)
                    )
                    out_goal_vec[b, i, 1] = min(
                        max(np.float32(gc - c0) / np.float32(W), np.float32(-1)), np.float32(1)
                    )
                else:
                    out_goal_vec[b, i, 0] = 0.0
                    out_goal_vec[b, i, 1] = 0.0
                if with_mask:
                    out_mask[b, i, 0] = True
                    for a in range(1, 5):
                        r = r0 + _DR[a]
                        c = c0 + _DC[a]
                        out_mask[b, i, a] = 0 <= r < H and 0 <= c < W and known[b, r, c] != 2
                if extras:
                    _window_field(win, S, gr - r0, gc - c0, gr >= 0, scratch)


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


def _due_kernel(goals, robot_pos, frontier, t, done, every, stale, out):
    """Same as goals.GoalProvider.due: out [B, N] bool = (no goal, standing on it, the goal
    stale or t % every == 0) and the world not done; stale [B, N] bool, or [B, 0]: the goal
    cell is not a frontier (GoalProvider.stale) of frontier [B, H, W]."""
    B, H, W = frontier.shape
    N = goals.shape[1]
    given = stale.shape[1] > 0
    for b in numba.prange(B):
        periodic = t[b] % every == 0
        for i in range(N):
            gr = goals[b, i, 0]
            gc = goals[b, i, 1]
            if given:
                old = stale[b, i]
            else:
                old = not (0 <= gr < H and 0 <= gc < W and frontier[b, gr, gc])
            on_goal = robot_pos[b, i, 0] == gr and robot_pos[b, i, 1] == gc
            out[b, i] = (gr < 0 or on_goal or old or periodic) and not done[b]


step_kernel = _dispatch(_step_kernel, "s.robot_pos")
observation_kernel = _dispatch(_observation_kernel, "robot_pos")
action_mask_kernel = _dispatch(_action_mask_kernel, "robot_pos", per_robot=False)
nearest_frontier_kernel = _dispatch(_nearest_frontier_kernel, "robot_pos", per_robot=False)
due_kernel = _dispatch(_due_kernel, "robot_pos", per_robot=False)
