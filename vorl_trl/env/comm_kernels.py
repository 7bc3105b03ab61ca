"""The numba backend of the communication channel (`comm.py`): one world per parallel iteration.

It computes what `comm.channel_step_torch` computes (the tests check equality step by step), but
its work follows the cells that move: the robots' windows, the outbox queue and the message
lists, instead of dense [B, N, H*W] passes. The outbox is a FIFO per robot (a ring of cell
indices): a step appends its own-sensing cells in flat order, then its received ones sorted by
cell, which is the order of the tensor backend's ranks (3t sensed, 3t + 1 resync, 3t + 2
received, then the cell).
"""

from __future__ import annotations

import numba
import numpy as np
import torch

from vorl_trl.env.kernels import _dispatch, _fmix32, _mix, parallel_worthwhile

LOSS_PURPOSE = 0x434F4D4D  # "COMM": the loss draws' last key word (comm.py's torch path too)


def _by_worlds(args) -> bool:
    """The comm kernels go parallel by the worlds alone (args[0]: maps [B, N, HW] or [B, N, H, W])."""
    return parallel_worthwhile(args[0].shape[0], 0)


@numba.njit(cache=True)
def keyed_uniform7(k0, k1, k2, k3, k4, k5, k6):
    """Same value as rng.keyed_uniform(k0, ..., k6) for non-negative keys."""
    h = _fmix32(np.uint64(k0) + np.uint64(0x9E3779B9))
    for k in (np.int64(k1), np.int64(k2), np.int64(k3), np.int64(k4), np.int64(k5), np.int64(k6)):
        h = _mix(h, k)
    return np.float32(h >> np.uint64(8)) / np.float32(16777216.0)


@numba.njit(cache=True, inline="always")
def _push(queue, qhead, qlen, b, i, cell, HW):
    queue[b, i, (qhead[b, i] + qlen[b, i]) % HW] = cell
    qlen[b, i] += 1


def _channel_kernel(
    maps, stamp, rank, team_seen, known, robot_pos, goals, fidelity, stepped, t, world_id,
    episode, seed, purpose, radius, rng, delay, loss, relay, bandwidth, resync, mate_pos, mate_goal,
    mate_fid, mate_time, counts, slot_time, slot_deliver, slot_pos, slot_goal, slot_fid,
    slot_val, slot_stamp, slot_cell, slot_len, queue, qhead, qlen, best, touched, fresh, near,
    ok, stack,
):  # fmt: skip
    """One channel step of every world b with stepped[b]. Shapes as in CommState (numba
    lists); known [B, H, W] the world's map; rng < 0: unlimited range; bandwidth < 0: all;
    scratch: best [B, HW] int32 all -1 (left so: a received cell's value before the step), touched / fresh [B, HW] int32, near / ok
    [B, N, N] bool, stack [B, N] int64."""
    B, N, HW = maps.shape
    H, W = known.shape[1], known.shape[2]
    S = slot_time.shape[0]
    for b in numba.prange(B):
        if not stepped[b]:
            continue
        tb = t[b]
        # 1. own sensing (window cells in flat order: the queue stays sorted)
        for i in range(N):
            r0 = robot_pos[b, i, 0]
            c0 = robot_pos[b, i, 1]
            for r in range(max(r0 - radius, 0), min(r0 + radius + 1, H)):
                for c in range(max(c0 - radius, 0), min(c0 + radius + 1, W)):
                    cell = r * W + c
                    v = known[b, r, c]
                    m = maps[b, i, cell]
                    if m == 0:
                        counts[b, 4] += 1
                        if team_seen[b, cell]:
                            counts[b, 3] += 1
                    if m != v:
                        maps[b, i, cell] = v
                        if rank[b, i, cell] < 0:
                            rank[b, i, cell] = 3 * tb
                            _push(queue, qhead, qlen, b, i, cell, HW)
                    stamp[b, i, cell] = tb
            if resync > 0 and tb % resync == 0:  # the whole map again, in flat order
                for cell in range(HW):
                    if maps[b, i, cell] != 0 and rank[b, i, cell] < 0:
                        rank[b, i, cell] = 3 * tb + 1
                        _push(queue, qhead, qlen, b, i, cell, HW)
        for i in range(N):
            r0 = robot_pos[b, i, 0]
            c0 = robot_pos[b, i, 1]
            for r in range(max(r0 - radius, 0), min(r0 + radius + 1, H)):
                for c in range(max(c0 - radius, 0), min(c0 + radius + 1, W)):
                    team_seen[b, r * W + c] = True

        # 2. send: the oldest queued cells (all, or `bandwidth` of them)
        s = tb % S
        for i in range(N):
            n = qlen[b, i] if bandwidth < 0 else min(bandwidth, qlen[b, i])
            for e in range(n):
                cell = queue[b, i, qhead[b, i]]
                qhead[b, i] = (qhead[b, i] + 1) % HW
                slot_cell[s, b, i, e] = cell
                slot_val[s, b, i, e] = maps[b, i, cell]
                slot_stamp[s, b, i, e] = stamp[b, i, cell]
                rank[b, i, cell] = -1
            qlen[b, i] -= n
            slot_len[s, b, i] = n
            counts[b, 2] += n
            slot_pos[s, b, i, 0] = robot_pos[b, i, 0]
            slot_pos[s, b, i, 1] = robot_pos[b, i, 1]
            slot_goal[s, b, i, 0] = goals[b, i, 0]
            slot_goal[s, b, i, 1] = goals[b, i, 1]
            slot_fid[s, b, i] = fidelity[b, i]
        slot_time[s, b] = tb

        # 3. links: range, keyed loss, relay closure
        for i in range(N):
            for j in range(N):
                inr = i != j
                if inr and rng >= 0:
                    dr = abs(robot_pos[b, i, 0] - robot_pos[b, j, 0])
                    dc = abs(robot_pos[b, i, 1] - robot_pos[b, j, 1])
                    inr = max(dr, dc) <= rng
                near[b, i, j] = inr
                ok[b, i, j] = inr and (
                    keyed_uniform7(seed, world_id[b], episode[b], tb, i, j, purpose)
                    >= np.float32(loss)
                )
        for i in range(N):
            for j in range(N):
                slot_deliver[s, b, i, j] = ok[b, i, j]
        if relay:
            for g in range(2):  # g = 0: over the in-range links, g = 1: over the kept ones
                adj = near if g == 0 else ok
                for i in range(N):
                    seen = stack[b]  # reuse: 0 unseen, 1 seen
                    for j in range(N):
                        seen[j] = 0
                    # iterative DFS from i's neighbours
                    frontier = fresh[b]
                    top = 0
                    for j in range(N):
                        if adj[b, i, j] and seen[j] == 0:
                            seen[j] = 1
                            frontier[top] = j
                            top += 1
                    while top > 0:
                        top -= 1
                        k = frontier[top]
                        for j in range(N):
                            if adj[b, k, j] and seen[j] == 0:
                                seen[j] = 1
                                frontier[top] = j
                                top += 1
                    for j in range(N):
                        hit = seen[j] == 1 and j != i
                        if g == 0:
                            if hit:
                                counts[b, 0] += 1
                                counts[b, 1] += 1  # lost unless delivered: undone at g = 1
                        else:
                            slot_deliver[s, b, i, j] = hit
                            if hit:
                                counts[b, 1] -= 1
        else:
            for i in range(N):
                for j in range(N):
                    if near[b, i, j]:
                        counts[b, 0] += 1
                        if not ok[b, i, j]:
                            counts[b, 1] += 1

        # 4. arrivals: the messages sent at t - delay
        g = (tb - delay) % S
        send = slot_time[g, b]
        if tb < delay or send != tb - delay:
            continue
        for j in range(N):
            # newest stamp wins, in any order (equal stamps carry equal values); a cell's value
            # before this phase is kept at its first change, to tell which cells changed
            nt = 0
            for i in range(N):
                if not slot_deliver[g, b, i, j]:
                    continue
                for e in range(slot_len[g, b, i]):
                    cell = slot_cell[g, b, i, e]
                    st_ = slot_stamp[g, b, i, e]
                    if st_ > stamp[b, j, cell]:
                        if best[b, cell] < 0:
                            best[b, cell] = maps[b, j, cell]  # the value before
                            touched[b, nt] = cell
                            nt += 1
                        maps[b, j, cell] = slot_val[g, b, i, e]
                        stamp[b, j, cell] = st_
                if send > mate_time[b, j, i]:
                    mate_pos[b, j, i, 0] = slot_pos[g, b, i, 0]
                    mate_pos[b, j, i, 1] = slot_pos[g, b, i, 1]
                    mate_goal[b, j, i, 0] = slot_goal[g, b, i, 0]
                    mate_goal[b, j, i, 1] = slot_goal[g, b, i, 1]
                    mate_fid[b, j, i] = slot_fid[g, b, i]
                    mate_time[b, j, i] = send
            nq = 0
            for k in range(nt):
                cell = touched[b, k]
                if maps[b, j, cell] != best[b, cell] and rank[b, j, cell] < 0:
                    rank[b, j, cell] = 3 * tb + 2
                    fresh[b, nq] = cell
                    nq += 1
                best[b, cell] = -1
            if nq > 0:
                order = fresh[b, :nq]
                order.sort()  # in place: no allocation inside the parallel loop
                for k in range(nq):
                    _push(queue, qhead, qlen, b, j, order[k], HW)


channel_kernel = _dispatch(_channel_kernel, _by_worlds)


def channel_step(st, world, stepped: torch.Tensor, cfg, radius: int, keys, scratch: dict) -> None:
    """Run `_channel_kernel` on the state tensors (CPU) in place."""
    B, N, HW = st.maps.shape
    if not scratch or scratch["best"].shape != (B, HW):
        scratch.update(
            best=np.full((B, HW), -1, dtype=np.int32),
            touched=np.empty((B, HW), dtype=np.int32),
            fresh=np.empty((B, max(HW, N)), dtype=np.int32),
            near=np.zeros((B, N, N), dtype=np.bool_),
            ok=np.zeros((B, N, N), dtype=np.bool_),
            stack=np.zeros((B, N), dtype=np.int64),
        )
    seed, world_id, episode, t = keys
    n = lambda x: x.numpy()  # noqa: E731
    channel_kernel(
        n(st.maps), n(st.stamp), n(st.rank), n(st.team_seen), n(world.known),
        n(world.robot_pos.contiguous()), n(world.goals.contiguous()),
        n(st.fidelity.contiguous()), n(stepped.contiguous()), n(t), n(world_id), n(episode),
        int(seed), LOSS_PURPOSE, int(radius), -1 if cfg.range is None else int(cfg.range),
        int(cfg.delay), float(cfg.loss), bool(cfg.relay),
        -1 if cfg.bandwidth is None else int(cfg.bandwidth), int(cfg.resync),
        n(st.mate_pos), n(st.mate_goal), n(st.mate_fid), n(st.mate_time), n(st.counts),
        n(st.slot_time), n(st.slot_deliver), n(st.slot_pos), n(st.slot_goal), n(st.slot_fid),
        n(st.slot_val), n(st.slot_stamp), n(st.slot_cell), n(st.slot_len), n(st.queue),
        n(st.qhead), n(st.qlen), scratch["best"], scratch["touched"], scratch["fresh"],
        scratch["near"], scratch["ok"], scratch["stack"],
    )  # fmt: skip


def _planes_kernel(maps, stamp, static, t, passable, free, now, frontier):
    """Per robot map [B, N, H, W]: free (routable: known-free, or a dynamic-obstacle mark with no
    observation at t when `passable`), now (a dynamic-obstacle mark observed at t) and frontier
    (known-free with an unknown 4-neighbour), as `CommChannel.robot_planes` computes them."""
    B, N, H, W = maps.shape
    for b in numba.prange(B):
        tb = t[b]
        for i in range(N):
            for r in range(H):
                for c in range(W):
                    m = maps[b, i, r, c]
                    mark = m == 2 and not static[b, r, c]
                    fresh = stamp[b, i, r, c] >= tb
                    free[b, i, r, c] = m == 1 or (passable and mark and not fresh)
                    now[b, i, r, c] = mark and fresh
                    f = False
                    if m == 1:
                        f = (
                            (r > 0 and maps[b, i, r - 1, c] == 0)
                            or (r < H - 1 and maps[b, i, r + 1, c] == 0)
                            or (c > 0 and maps[b, i, r, c - 1] == 0)
                            or (c < W - 1 and maps[b, i, r, c + 1] == 0)
                        )
                    frontier[b, i, r, c] = f


planes_kernel = _dispatch(_planes_kernel, _by_worlds)
