"""Compiled ICBS (Boyarski et al., IJCAI 2015) over a time window: the search of `executor=icbs`.

One call solves one world's windowed MAPF instance: agents on a 4-connected grid move from their
cells to their goals, conflicts (two agents in one cell at one time, or swapping along an edge)
are forbidden for t = 1..w. The cost of an agent's windowed path is its arrival time T at the
goal when it reaches it at T <= w and stays there until w, else w + h(cell at w) with h the BFS
distance to the goal (RHCR's windowed cost; with w at least the longest solution it is the sum of
costs of classical MAPF). The search is optimal for that cost within its budgets.

High level: CBS with the three ICBS improvements
- conflict prioritisation from MDDs: cardinal, then semi-cardinal, then non-cardinal conflicts
  (a member of a meta-agent has no single-agent MDD: its side counts as non-cardinal);
- bypass: a child with the parent's cost and fewer conflicts lends the parent its path instead of
  a split (non-cardinal conflicts only);
- meta-agents with merge and restart: two groups that have conflicted more than `merge_bound`
  times are merged (up to `max_meta` agents) and the search restarts from a new root.
Low level: space-time A* (h = BFS distance, consistent) for single agents; for a meta-agent a
joint space-time A* whose members can "park" (stay on their goal for good, cost frozen).

Budgets: `max_expansions` low-level expansions and `max_nodes` constraint-tree nodes per call;
when one runs out the call returns FAILED and the executor uses the planner fallback. Every
loop is bounded and deterministic (ties broken by fixed keys), so a run is reproducible.
Optionally a wall-clock limit per call (`time_limit_ns` > 0, CLOCK_MONOTONIC read through
libc's clock_gettime from compiled code): checked before each of the root's low-level searches
and before each constraint-tree node is expanded, so a call overruns it by at most one node's
work (two low-level searches, MDDs, conflict counts); a call that hits it returns TIMEOUT. With
the limit off (0) the clock is never read and the search is the deterministic one above.

Cells are flat indices r * W + c; -1 is "none".
"""

from __future__ import annotations

import time

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.typed import Dict

from vorl_trl.env.kernels import _dispatch

BIG = 1 << 28  # "unreachable" in h fields and costs
MAX_JOINT_STATES = 20_000  # joint A* states of a meta-agent's search
_DR = np.array([0, -1, 1, 0, 0], dtype=np.int64)
_DC = np.array([0, 0, 0, -1, 1], dtype=np.int64)

# Status codes of `solve_world`: out of a budget, solved, out of its time limit.
FAILED, SOLVED, TIMEOUT = 0, 1, 2
_CLOCK_ID = int(time.CLOCK_MONOTONIC)


@intrinsic
def monotonic_ns(typingctx):  # pragma: no cover
    """CLOCK_MONOTONIC in nanoseconds (int64), for nopython code: a direct call of libc's
    clock_gettime on a stack timespec, resolved by symbol name (so, unlike a ctypes function
    pointer, it leaves the caller cacheable). Linux / POSIX timespec {int64 s, int64 ns}."""

    def codegen(context, builder, signature, args):
        i32, i64 = ir.IntType(32), ir.IntType(64)
        timespec = ir.LiteralStructType([i64, i64])
        fnty = ir.FunctionType(i32, [i32, timespec.as_pointer()])
        clock_gettime = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
        ts = cgutils.alloca_once(builder, timespec)
        builder.call(clock_gettime, [i32(_CLOCK_ID), ts])
        sec = builder.load(builder.gep(ts, [i32(0), i32(0)], inbounds=True))
        nsec = builder.load(builder.gep(ts, [i32(0), i32(1)], inbounds=True))
        return builder.add(builder.mul(sec, i64(1_000_000_000)), nsec)

    return types.int64(), codegen


@numba.njit(cache=True)
def _out_of_time(t0, limit_ns):  # pragma: no cover
    """The call that started at t0 (monotonic_ns) has used up limit_ns (never when limit_ns <= 0:
    the clock is not read)."""
    return limit_ns > 0 and monotonic_ns() - t0 >= limit_ns


@numba.njit(cache=True, inline="always")
def _nbr(v, a, H, W):
    """Cell reached from v by action a (0 stay, 1 up, 2 down, 3 left, 4 right), -1 off grid."""
    r = v // W + _DR[a]
    c = v % W + _DC[a]
    if r < 0 or r >= H or c < 0 or c >= W:
        return -1
    return r * W + c


@numba.njit(cache=True)
def bfs_field(passable, goal, H, W, out):  # pragma: no cover
    """out [H*W] int32: BFS distance to `goal` over passable [H*W] cells (BIG elsewhere)."""
    out[:] = BIG
    queue = np.empty(H * W, dtype=np.int64)
    out[goal] = 0
    queue[0] = goal
    head, tail = 0, 1
    while head < tail:
        v = queue[head]
        head += 1
        for a in range(1, 5):
            u = _nbr(v, a, H, W)
            if u >= 0 and passable[u] and out[u] == BIG:
                out[u] = out[v] + 1
                queue[tail] = u
                tail += 1


# ----------------------------------------------------------------------------- heap
@numba.njit(cache=True)
def _heap_push(hk, hs, n, key, s):  # pragma: no cover
    """Binary min-heap on (key, s) pairs held in hk, hs; n entries -> n + 1."""
    i = n
    hk[i] = key
    hs[i] = s
    while i > 0:
        p = (i - 1) // 2
        if hk[p] < hk[i] or (hk[p] == hk[i] and hs[p] <= hs[i]):
            break
        hk[p], hk[i] = hk[i], hk[p]
        hs[p], hs[i] = hs[i], hs[p]
        i = p
    return n + 1


@numba.njit(cache=True)
def _heap_pop(hk, hs, n):  # pragma: no cover
    """Remove the minimum; returns (key, s, n - 1)."""
    key, s = hk[0], hs[0]
    n -= 1
    hk[0], hs[0] = hk[n], hs[n]
    i = 0
    while True:
        lo, r, m = 2 * i + 1, 2 * i + 2, i
        if lo < n and (hk[lo] < hk[m] or (hk[lo] == hk[m] and hs[lo] < hs[m])):
            m = lo
        if r < n and (hk[r] < hk[m] or (hk[r] == hk[m] and hs[r] < hs[m])):
            m = r
        if m == i:
            break
        hk[m], hk[i] = hk[i], hk[m]
        hs[m], hs[i] = hs[i], hs[m]
        i = m
    return key, s, n


# ----------------------------------------------------------------------------- constraints
@numba.njit(cache=True)
def _allowed(a, u, v, t, c_agent, c_t, c_v, c_u, ncons):  # pragma: no cover
    """Agent a may move u -> v arriving at time t under the constraints listed (indices 0..ncons)."""
    for k in range(ncons):
        if c_agent[k] == a and c_t[k] == t and c_v[k] == v and (c_u[k] < 0 or c_u[k] == u):
            return False
    return True


@numba.njit(cache=True)
def _goal_free_after(a, g, t, c_agent, c_t, c_v, c_u, ncons):  # pragma: no cover
    """No vertex constraint keeps agent a off its goal g at any time after t."""
    for k in range(ncons):
        if c_agent[k] == a and c_u[k] < 0 and c_v[k] == g and c_t[k] > t:
            return False
    return True


# ----------------------------------------------------------------------------- low level
@numba.njit(cache=True)
def astar_single(
    a, start, goal, h, passable, H, W, w, c_agent, c_t, c_v, c_u, ncons,
    stamp, parent, hk, hs, mark, path_out,
):  # pragma: no cover
    """Space-time A* of agent a under the constraints; h [H*W] BFS distance to its goal.

    States (cell, t), t = 0..w, g = t, f = t + h. Terminal: t == w (cost w + h) or the goal
    with no later vertex constraint on it (cost t, the agent stays). stamp/parent [(w+1)*H*W]
    int32 scratch (stamp == mark: generated); hk, hs heap scratch. Writes path_out [w+1].
    Returns (cost, expansions); cost BIG when no path exists."""
    HW = H * W
    n = 0
    s0 = start
    stamp[s0] = mark
    parent[s0] = -1
    n = _heap_push(hk, hs, n, np.int64(h[start]) * 64 + (63 - 0), s0)
    expansions = 0
    while n > 0:
        key, s, n = _heap_pop(hk, hs, n)
        t = s // HW
        v = s % HW
        expansions += 1
        done = t == w or (v == goal and _goal_free_after(a, goal, t, c_agent, c_t, c_v, c_u, ncons))
        if done:
            cost = t if v == goal else w + h[v]
            k = s
            tt = t
            while k >= 0:
                path_out[tt] = k % HW
                k = parent[k]
                tt -= 1
            for t2 in range(t + 1, w + 1):
                path_out[t2] = v
            return cost, expansions
        for m in range(5):
            u = _nbr(v, m, H, W)
            if u < 0 or not passable[u] or h[u] >= BIG:
                continue
            if not _allowed(a, v, u, t + 1, c_agent, c_t, c_v, c_u, ncons):
                continue
            s2 = (t + 1) * HW + u
            if stamp[s2] == mark:
                continue
            stamp[s2] = mark
            parent[s2] = s
            n = _heap_push(hk, hs, n, np.int64(t + 1 + h[u]) * 64 + (63 - (t + 1)), s2)
    return BIG, expansions


@numba.njit(cache=True)
def mdd_singletons(
    a, start, goal, cost, h, passable, H, W, w, c_agent, c_t, c_v, c_u, ncons,
    stamp, back, mark, out,
):  # pragma: no cover
    """MDD of agent a for `cost`: out[t] = the only cell of level t, or -1 when the level holds
    several cells (t = 0..w). stamp/back [(w+1)*H*W] int32 scratch (mark and mark + 1 used)."""
    HW = H * W
    T = min(cost, w)
    layer = np.empty(HW, dtype=np.int64)
    nxt = np.empty(HW, dtype=np.int64)
    # forward: cells reachable at t on some path whose lower bound t + h stays within cost
    layer[0] = start
    nl = 1
    stamp[start] = mark
    for t in range(T):
        nn = 0
        for i in range(nl):
            v = layer[i]
            for m in range(5):
                u = _nbr(v, m, H, W)
                if u < 0 or not passable[u] or h[u] >= BIG or t + 1 + h[u] > cost:
                    continue
                s2 = (t + 1) * HW + u
                if stamp[s2] == mark:
                    continue
                if not _allowed(a, v, u, t + 1, c_agent, c_t, c_v, c_u, ncons):
                    continue
                stamp[s2] = mark
                nxt[nn] = u
                nn += 1
        for i in range(nn):
            layer[i] = nxt[i]
        nl = nn
    # backward: keep the cells that end a path of exactly `cost`
    mk = mark + 1
    for t in range(T, -1, -1):
        count = 0
        only = -1
        lo = 0 if t > 0 else start
        hi = HW if t > 0 else start + 1
        for v in range(lo, hi):
            s = t * HW + v
            if stamp[s] != mark:
                continue
            ok = False
            if t == T:
                if cost <= w:
                    ok = v == goal and _goal_free_after(a, goal, t, c_agent, c_t, c_v, c_u, ncons)
                else:
                    ok = w + h[v] == cost
            else:
                for m in range(5):
                    u = _nbr(v, m, H, W)
                    if u >= 0 and back[(t + 1) * HW + u] == mk and _allowed(
                        a, v, u, t + 1, c_agent, c_t, c_v, c_u, ncons
                    ):
                        ok = True
                        break
            if ok:
                back[s] = mk
                count += 1
                only = v
        out[t] = only if count == 1 else -1
    for t in range(T + 1, w + 1):
        out[t] = goal


@numba.njit(cache=True)
def _joint_h(members, k, park, hs_fields, cells):  # pragma: no cover
    """Sum of h over the members not parked (bit m of park) at cells [k]."""
    hsum = 0
    for m in range(k):
        if not (park >> m) & 1:
            hsum += hs_fields[members[m], cells[m]]
    return hsum


@numba.njit(cache=True)
def _joint_key(cells, k, park, t):  # pragma: no cover
    """The index key of the joint state (cells [k], park, t)."""
    key = 0
    for m in range(k):
        key = key * 8192 + cells[m]
    return (key * 8 + park) * 64 + t


@numba.njit(cache=True)
def _joint_options(
    members, k, goals, hs_fields, passable, H, W, t, park, cells, c_agent, c_t, c_v, c_u, ncons,
    opts, nopt,
):  # pragma: no cover
    """Each member's actions from the joint state (cells, park) at t into opts [3, 6], nopt [3]
    (a parked member only stays; 5 = park, allowed on the goal with no later vertex constraint
    on it). False when some member has none."""
    for m in range(k):
        a = members[m]
        v = cells[m]
        nopt[m] = 0
        if (park >> m) & 1:
            opts[m, 0] = 0
            nopt[m] = 1
            continue
        for act in range(5):
            u = _nbr(v, act, H, W)
            if u < 0 or not passable[u] or hs_fields[a, u] >= BIG:
                continue
            if not _allowed(a, v, u, t + 1, c_agent, c_t, c_v, c_u, ncons):
                continue
            opts[m, nopt[m]] = act
            nopt[m] += 1
        if v == goals[a] and _goal_free_after(a, v, t, c_agent, c_t, c_v, c_u, ncons):
            opts[m, nopt[m]] = 5
            nopt[m] += 1
    for m in range(k):
        if nopt[m] == 0:
            return False
    return True


@numba.njit(cache=True)
def _combination_move(opts, ctr, k, park, cells, H, W, newpos):  # pragma: no cover
    """Combination ctr [k] of the options: newpos [k]; returns (new park bits, steps paid,
    whether the members stay apart: no shared cell, no swap)."""
    npark = park
    paid = 0
    for m in range(k):
        act = opts[m, ctr[m]]
        if act == 5:
            npark |= 1 << m
            newpos[m] = cells[m]
        else:
            newpos[m] = _nbr(cells[m], act, H, W)
            if not (park >> m) & 1:
                paid += 1
    ok = True
    for m1 in range(k):
        for m2 in range(m1 + 1, k):
            if newpos[m1] == newpos[m2]:
                ok = False
            if newpos[m1] == cells[m2] and newpos[m2] == cells[m1]:
                ok = False
    return npark, paid, ok


@numba.njit(cache=True)
def _next_combination(ctr, nopt, k):  # pragma: no cover
    """Advance the mixed-radix counter ctr [k] (digit m below nopt[m]); False after the last."""
    m = 0
    while m < k:
        ctr[m] += 1
        if ctr[m] < nopt[m]:
            return True
        ctr[m] = 0
        m += 1
    return False


@numba.njit(cache=True)
def _joint_expand(
    s, members, k, hs_fields, H, W, opts, nopt, ctr, newpos, pos, st, index, ns, heap_k, heap_s,
    nh,
):  # pragma: no cover
    """Generate the successors of joint state s (every combination of the members' options
    whose members stay apart); a state reached more cheaply than before is (re)written and
    pushed. pos [cap, 3] cells, st [cap, 4] (t, park, g, parent) of the states; index: key ->
    state; ctr, newpos [3] scratch. Returns (states used, heap size)."""
    t = st[s, 0]
    park = st[s, 1]
    for m in range(k):
        ctr[m] = 0
    while True:
        npark, paid, ok = _combination_move(opts, ctr, k, park, pos[s], H, W, newpos)
        if ok:
            kk = _joint_key(newpos, k, npark, t + 1)
            g2 = st[s, 2] + paid
            prev = -1
            if kk in index:
                prev = index[kk]
            if prev < 0 or st[prev, 2] > g2:
                if prev < 0:
                    prev = ns
                    ns += 1
                    index[kk] = prev
                for m in range(k):
                    pos[prev, m] = newpos[m]
                st[prev, 0], st[prev, 1], st[prev, 2], st[prev, 3] = t + 1, npark, g2, s
                h2 = _joint_h(members, k, npark, hs_fields, newpos)
                if nh < heap_k.shape[0]:
                    nh = _heap_push(heap_k, heap_s, nh, np.int64(g2 + h2) * 64 + (63 - (t + 1)), prev)
        if not _next_combination(ctr, nopt, k):
            return ns, nh


@numba.njit(cache=True)
def astar_joint(
    members, k, starts, goals, hs_fields, passable, H, W, w, c_agent, c_t, c_v, c_u, ncons,
    budget, max_states, paths_out,
):  # pragma: no cover
    """Joint space-time A* of a meta-agent (k <= 3 members) under the constraints.

    A member pays 1 per step until it parks (stays on its goal for good, allowed when no later
    vertex constraint is on its goal); at t = w an unparked member adds h of its cell. The sum
    of these costs is minimised; members never collide with each other. paths_out [N, w+1] gets
    the members' rows. Returns (cost, expansions); cost BIG when none was found within budget."""
    cap = max_states
    pos = np.empty((cap, 3), dtype=np.int64)
    st = np.empty((cap, 4), dtype=np.int64)  # t, park bits, g, parent state
    heap_k = np.empty(cap * 16 + 16, dtype=np.int64)
    heap_s = np.empty(cap * 16 + 16, dtype=np.int64)
    index = Dict.empty(key_type=types.int64, value_type=types.int64)
    for m in range(k):
        pos[0, m] = starts[members[m]]
    st[0, 0], st[0, 1], st[0, 2], st[0, 3] = 0, 0, 0, -1
    ns = 1
    nh = _heap_push(heap_k, heap_s, 0, np.int64(_joint_h(members, k, 0, hs_fields, pos[0])) * 64 + 63, 0)
    index[_joint_key(pos[0], k, 0, 0)] = 0
    expansions = 0
    opts = np.empty((3, 6), dtype=np.int64)  # per member: action (5 = park)
    nopt = np.empty(3, dtype=np.int64)
    ctr = np.empty(3, dtype=np.int64)
    newpos = np.empty(3, dtype=np.int64)
    while nh > 0:
        key, s, nh = _heap_pop(heap_k, heap_s, nh)
        t = st[s, 0]
        park = st[s, 1]
        hsum = _joint_h(members, k, park, hs_fields, pos[s])
        if st[s, 2] + hsum != key // 64:
            continue  # a stale heap entry (the state was reached more cheaply later)
        expansions += 1
        if t == w or park == (1 << k) - 1:
            q = s  # walk back and write the members' rows
            while q >= 0:
                for m in range(k):
                    paths_out[members[m], st[q, 0]] = pos[q, m]
                q = st[q, 3]
            for t2 in range(t + 1, w + 1):
                for m in range(k):
                    paths_out[members[m], t2] = pos[s, m]
            return st[s, 2] + hsum, expansions
        if expansions > budget or ns + 216 > cap:
            return BIG, expansions
        if _joint_options(members, k, goals, hs_fields, passable, H, W, t, park, pos[s],
                          c_agent, c_t, c_v, c_u, ncons, opts, nopt):  # fmt: skip
            ns, nh = _joint_expand(s, members, k, hs_fields, H, W, opts, nopt, ctr, newpos, pos,
                                   st, index, ns, heap_k, heap_s, nh)  # fmt: skip
    return BIG, expansions


# ----------------------------------------------------------------------------- high level
@numba.njit(cache=True)
def _plan_group(
    g, grp, N, starts, goals, hf, passable, H, W, w, c_agent, c_t, c_v, c_u, ncons,
    stamp, parent, hk, hs, mark, budget, max_states, paths_row,
):  # pragma: no cover
    """Plan group g (its leader's index) into paths_row [N, w+1]; returns (cost, expansions)."""
    members = np.empty(3, dtype=np.int64)
    k = 0
    for a in range(N):
        if grp[a] == g:
            if k < 3:
                members[k] = a
            k += 1
    if k == 1:
        a = members[0]
        return astar_single(
            a, starts[a], goals[a], hf[a], passable, H, W, w, c_agent, c_t, c_v, c_u, ncons,
            stamp, parent, hk, hs, mark, paths_row[a],
        )
    return astar_joint(
        members, k, starts, goals, hf, passable, H, W, w, c_agent, c_t, c_v, c_u, ncons,
        budget, max_states, paths_row,
    )


@numba.njit(cache=True)
def _conflicts(paths, grp, N, w, out, cap):  # pragma: no cover
    """Conflicts between agents of different groups in paths [N, w+1], ordered by (t, a, b):
    out[i] = (a, b, t, v1, v2), v2 = -1 for a vertex conflict at v1, else a moves v1 -> v2 while
    b moves v2 -> v1. Writes at most cap rows; returns the total count."""
    n = 0
    for t in range(1, w + 1):
        for a in range(N):
            for b in range(a + 1, N):
                if grp[a] == grp[b]:
                    continue
                if paths[a, t] == paths[b, t]:
                    if n < cap:
                        out[n, 0], out[n, 1], out[n, 2] = a, b, t
                        out[n, 3], out[n, 4] = paths[a, t], -1
                    n += 1
                elif paths[a, t] == paths[b, t - 1] and paths[b, t] == paths[a, t - 1]:
                    if n < cap:
                        out[n, 0], out[n, 1], out[n, 2] = a, b, t
                        out[n, 3], out[n, 4] = paths[a, t - 1], paths[a, t]
                    n += 1
    return n


@numba.njit(cache=True)
def _goal_fields(passable, starts, goals_in, H, W):  # pragma: no cover
    """(goals, hf): the goals, a missing (-1) or unreachable one replaced by the start (the
    agent holds its cell), and hf [N, H*W] int32 the BFS distances to them."""
    N = starts.shape[0]
    goals = goals_in.copy()
    hf = np.empty((N, H * W), dtype=np.int32)
    for a in range(N):
        if goals[a] < 0:
            goals[a] = starts[a]
        bfs_field(passable, goals[a], H, W, hf[a])
        if hf[a, starts[a]] >= BIG:  # goal out of reach: the agent holds its cell
            goals[a] = starts[a]
            bfs_field(passable, goals[a], H, W, hf[a])
    return goals, hf


@numba.njit(cache=True)
def _tree_arrays(M, N, w):  # pragma: no cover
    """Storage of M constraint-tree nodes: (paths [M, N, w+1] int32, gcost [M, N] (each
    group's cost on its leader), nconf [M], parent [M], con [4, M] (agent, t, v, u of the
    constraint the node adds; u -1: a vertex constraint), mdd [M, N, w+1] int32 (singleton
    levels, `mdd_singletons`), mdd_ok [M, N] (mdd valid))."""
    return (
        np.empty((M, N, w + 1), dtype=np.int32), np.zeros((M, N), dtype=np.int64),
        np.zeros(M, dtype=np.int64), np.full(M, -1, dtype=np.int64), np.empty((4, M), dtype=np.int64),
        np.empty((M, N, w + 1), dtype=np.int32), np.zeros((M, N), dtype=np.bool_),
    )  # fmt: skip


@numba.njit(cache=True)
def _plan_root(
    grp, N, starts, goals, hf, passable, H, W, w, tree, lcon, scratch, hk, hs, mark, budget,
    cbuf, t0, time_limit_ns,
):  # pragma: no cover
    """Node 0: every group planned without constraints. Returns (SOLVED when planned, FAILED
    when a group has no path, TIMEOUT; expansions; mark)."""
    paths, gcost, nconf, parent, con, mdd, mdd_ok = tree
    expansions = 0
    for a in range(N):
        if grp[a] != a:
            gcost[0, a] = 0
            continue
        if _out_of_time(t0, time_limit_ns):
            return TIMEOUT, expansions, mark
        mark += 2
        c, e = _plan_group(
            a, grp, N, starts, goals, hf, passable, H, W, w, lcon[0], lcon[1], lcon[2], lcon[3],
            0, scratch[0], scratch[1], hk, hs, mark, budget - expansions, MAX_JOINT_STATES, paths[0],
        )  # fmt: skip
        expansions += e
        if c >= BIG:
            return FAILED, expansions, mark
        gcost[0, a] = c
    parent[0] = -1
    mdd_ok[0, :] = False
    nconf[0] = _conflicts(paths[0], grp, N, w, cbuf, 0)
    return SOLVED, expansions, mark


@numba.njit(cache=True)
def _node_constraints(n, parent, con, lcon):  # pragma: no cover
    """Copy the constraints on the path from node n up to the root into lcon [4, M]; returns
    their count."""
    ncons = 0
    q = n
    while q > 0:
        for i in range(4):
            lcon[i, ncons] = con[i, q]
        ncons += 1
        q = parent[q]
    return ncons


@numba.njit(cache=True)
def _choose_conflict(
    n, nc, cbuf, grp, N, starts, goals, hf, passable, H, W, w, tree, lcon, ncons, scratch, mark,
):  # pragma: no cover
    """The conflict of node n to split on: the first cardinal one (both sides' MDDs have a
    single cell there), else the first semi-cardinal, else the first (ICBS prioritisation; a
    meta-agent's side counts as non-cardinal). Returns (its row in cbuf, its class 0..2, mark)."""
    gcost, mdd, mdd_ok = tree[1], tree[5], tree[6]
    best = -1
    best_cls = -1
    for i in range(min(nc, 256)):
        a, b, t, v1, v2 = cbuf[i, 0], cbuf[i, 1], cbuf[i, 2], cbuf[i, 3], cbuf[i, 4]
        cls = 0
        for side in range(2):
            x = a if side == 0 else b
            if grp[x] != x:
                continue
            solo = True
            for y in range(N):
                if y != x and grp[y] == x:
                    solo = False
            if not solo:
                continue
            if not mdd_ok[n, x]:
                mark += 2
                mdd_singletons(
                    x, starts[x], goals[x], gcost[n, x], hf[x], passable, H, W, w,
                    lcon[0], lcon[1], lcon[2], lcon[3], ncons, scratch[0], scratch[2], mark, mdd[n, x],
                )  # fmt: skip
                mdd_ok[n, x] = True
            if v2 < 0:
                hit = mdd[n, x, t] == v1
            elif side == 0:
                hit = mdd[n, x, t - 1] == v1 and mdd[n, x, t] == v2
            else:
                hit = mdd[n, x, t - 1] == v2 and mdd[n, x, t] == v1
            if hit:
                cls += 1
        if cls > best_cls:
            best_cls = cls
            best = i
            if cls == 2:
                break
    return best, best_cls, mark


@numba.njit(cache=True)
def _merge(ga, gb, grp, counts, N, merge_bound, max_meta, HW):  # pragma: no cover
    """Count a conflict between groups ga and gb; merge them (MA-CBS) when they have conflicted
    more than merge_bound times and the meta-agent stays within max_meta. True when merged."""
    lo, hi = min(ga, gb), max(ga, gb)
    counts[lo, hi] += 1
    size = 0
    for y in range(N):
        if grp[y] == ga or grp[y] == gb:
            size += 1
    if counts[lo, hi] > merge_bound and size <= max_meta and HW < 8192:
        for y in range(N):
            if grp[y] == hi:
                grp[y] = lo
        return True
    return False


@numba.njit(cache=True)
def _child(
    n, c, side, x, t, v1, v2, ncons, grp, N, starts, goals, hf, passable, H, W, w, tree, lcon,
    scratch, hk, hs, mark, budget, cbuf,
):  # pragma: no cover
    """Node c: node n plus side `side`'s constraint of the conflict (a, b, t, v1, v2) on agent
    x, x's group replanned (its MDDs invalid, its conflicts counted). Returns (the group's new
    cost, BIG when it has no path; expansions; mark)."""
    paths, gcost, nconf, parent, con, mdd, mdd_ok = tree
    parent[c] = n
    con[0, c] = x
    con[1, c] = t
    if v2 < 0:
        con[2, c], con[3, c] = v1, -1
    elif side == 0:
        con[2, c], con[3, c] = v2, v1
    else:
        con[2, c], con[3, c] = v1, v2
    for i in range(4):
        lcon[i, ncons] = con[i, c]
    paths[c, :, :] = paths[n, :, :]
    gcost[c, :] = gcost[n, :]
    mdd_ok[c, :] = mdd_ok[n, :]
    mdd[c, :, :] = mdd[n, :, :]
    g = grp[x]
    mark += 2
    cost, e = _plan_group(
        g, grp, N, starts, goals, hf, passable, H, W, w, lcon[0], lcon[1], lcon[2], lcon[3],
        ncons + 1, scratch[0], scratch[1], hk, hs, mark, budget, MAX_JOINT_STATES, paths[c],
    )  # fmt: skip
    if cost < BIG:
        gcost[c, g] = cost
        for y in range(N):
            if grp[y] == g:
                mdd_ok[c, y] = False
        nconf[c] = _conflicts(paths[c], grp, N, w, cbuf, 0)
    return cost, e, mark


@numba.njit(cache=True)
def _copy_node(src, dst, tree):  # pragma: no cover
    """Node src's paths, costs, MDDs, parent, constraint and conflict count into slot dst."""
    paths, gcost, nconf, parent, con, mdd, mdd_ok = tree
    paths[dst, :, :] = paths[src, :, :]
    gcost[dst, :] = gcost[src, :]
    mdd_ok[dst, :] = mdd_ok[src, :]
    mdd[dst, :, :] = mdd[src, :, :]
    parent[dst] = parent[src]
    for i in range(4):
        con[i, dst] = con[i, src]
    nconf[dst] = nconf[src]


@numba.njit(cache=True)
def _split(
    n, nc, best, best_cls, ncons, nn, grp, N, starts, goals, hf, passable, H, W, w, tree,
    lcon, scratch, hk, hs, mark, budget, cbuf, heap_k, heap_s, nh,
):  # pragma: no cover
    """Expand node n on conflict cbuf[best] = (a, b, t, v1, v2): a child per side (slots nn,
    nn + 1), or a bypass (a child of n's cost with fewer conflicts lends n its paths, n is
    pushed again, when the conflict is not cardinal). Surviving children are compacted to nn..
    and pushed. Returns (heap size, nodes used, nodes generated, expansions, mark)."""
    paths, gcost, nconf, parent, con, mdd, mdd_ok = tree
    a, b, t, v1, v2 = cbuf[best, 0], cbuf[best, 1], cbuf[best, 2], cbuf[best, 3], cbuf[best, 4]
    nn0 = nn
    soc_n = gcost[n].sum()
    kid_ok = np.zeros(2, dtype=np.bool_)
    expansions = 0
    generated = 0
    for side in range(2):
        x = a if side == 0 else b
        c = nn0 + side
        cost, e, mark = _child(
            n, c, side, x, t, v1, v2, ncons, grp, N, starts, goals, hf, passable, H, W, w, tree,
            lcon, scratch, hk, hs, mark, budget - expansions, cbuf,
        )  # fmt: skip
        expansions += e
        if cost >= BIG:
            continue
        kid_ok[side] = True
        g = grp[x]
        if best_cls < 2 and cost == gcost[n, g] and nconf[c] < nc:
            for y in range(N):  # bypass: adopt the child's path, no split
                if grp[y] == g:
                    paths[n, y, :] = paths[c, y, :]
                    mdd_ok[n, y] = False
            nconf[n] = nconf[c]
            nh = _heap_push(heap_k, heap_s, nh, soc_n * 4096 + min(nconf[n], 4095), n)
            return nh, nn, generated, expansions, mark
    for side in range(2):
        if not kid_ok[side]:
            continue
        c = nn0 + side
        if c != nn:  # compact: the first child was pruned
            _copy_node(c, nn, tree)
            c = nn
        generated += 1
        nh = _heap_push(heap_k, heap_s, nh, gcost[c].sum() * 4096 + min(nconf[c], 4095), c)
        nn += 1
    return nh, nn, generated, expansions, mark


@numba.njit(cache=True)
def solve_world(
    passable, starts, goals_in, H, W, w, merge_bound, max_meta, max_nodes, max_expansions,
    paths_out, time_limit_ns=0,
):  # pragma: no cover
    """ICBS on one world. passable [H*W] uint8; starts, goals_in [N] int64 flat cells (goal -1:
    none, the agent stays); writes paths_out [N, w+1] int32 (only when solved); time_limit_ns
    the call's wall-clock limit (0: none). Returns (status SOLVED / FAILED / TIMEOUT, low-level
    expansions, CT nodes generated, merges)."""
    t0 = monotonic_ns() if time_limit_ns > 0 else 0
    N = starts.shape[0]
    HW = H * W
    goals, hf = _goal_fields(passable, starts, goals_in, H, W)
    L = (w + 1) * HW
    scratch = np.zeros((3, L), dtype=np.int32)  # A* stamp, A* parent, MDD marks
    hk = np.empty(L, dtype=np.int64)
    hs = np.empty(L, dtype=np.int64)
    M = max_nodes + 3
    tree = _tree_arrays(M, N, w)
    paths, gcost, nconf = tree[0], tree[1], tree[2]
    lcon = np.empty((4, M), dtype=np.int64)  # the constraints of the node being expanded
    cbuf = np.empty((256, 5), dtype=np.int64)
    heap_k = np.empty(4 * M + 8, dtype=np.int64)
    heap_s = np.empty(4 * M + 8, dtype=np.int64)
    grp = np.arange(N)
    counts = np.zeros((N, N), dtype=np.int64)
    expansions = 0
    nodes = 0
    merges = 0
    mark = 1
    while True:  # one pass per (re)start
        status, e, mark = _plan_root(
            grp, N, starts, goals, hf, passable, H, W, w, tree, lcon, scratch, hk, hs, mark,
            max_expansions - expansions, cbuf, t0, time_limit_ns,
        )  # fmt: skip
        expansions += e
        if status != SOLVED:
            return status, expansions, nodes, merges
        nn = 1
        nodes += 1
        nh = _heap_push(heap_k, heap_s, 0, gcost[0].sum() * 4096 + min(nconf[0], 4095), 0)
        restart = False
        while nh > 0:
            key, n, nh = _heap_pop(heap_k, heap_s, nh)
            nc = _conflicts(paths[n], grp, N, w, cbuf, 256)
            if nc == 0:
                paths_out[:, :] = paths[n, :, :]
                return SOLVED, expansions, nodes, merges
            if expansions >= max_expansions or nodes >= max_nodes or nn + 2 >= M:
                return FAILED, expansions, nodes, merges
            if _out_of_time(t0, time_limit_ns):
                return TIMEOUT, expansions, nodes, merges
            ncons = _node_constraints(n, tree[3], tree[4], lcon)
            best, best_cls, mark = _choose_conflict(
                n, nc, cbuf, grp, N, starts, goals, hf, passable, H, W, w, tree, lcon, ncons,
                scratch, mark,
            )  # fmt: skip
            if _merge(grp[cbuf[best, 0]], grp[cbuf[best, 1]], grp, counts, N, merge_bound, max_meta, HW):
                merges += 1
                restart = True
                break  # restart from a new root
            nh, nn, generated, e, mark = _split(
                n, nc, best, best_cls, ncons, nn, grp, N, starts, goals, hf, passable,
                H, W, w, tree, lcon, scratch, hk, hs, mark, max_expansions - expansions, cbuf,
                heap_k, heap_s, nh,
            )  # fmt: skip
            nodes += generated
            expansions += e
        if not restart:
            return FAILED, expansions, nodes, merges


def _solve_worlds(
    passable, starts, goals, H, W, w, merge_bound, max_meta, max_nodes, max_expansions,
    time_limit_ns, paths_out, stats_out,
):  # pragma: no cover
    """`solve_world` for K worlds in parallel: passable [K, H*W] uint8, starts/goals [K, N]
    int64, paths_out [K, N, w+1] int32, stats_out [K, 4] int64 (status, expansions, CT nodes,
    merges); time_limit_ns per world's call (0: none)."""
    for k in numba.prange(passable.shape[0]):
        st, e, nd, mg = solve_world(
            passable[k], starts[k], goals[k], H, W, w, merge_bound, max_meta, max_nodes,
            max_expansions, paths_out[k], time_limit_ns,
        )
        stats_out[k, 0] = st
        stats_out[k, 1] = e
        stats_out[k, 2] = nd
        stats_out[k, 3] = mg


solve_worlds = _dispatch(_solve_worlds, lambda args: args[0].shape[0] >= 2)
