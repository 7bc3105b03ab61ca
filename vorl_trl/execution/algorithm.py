"""The hybrid executor's loop (paper Algorithm 1, docs/spec.md section 4) as a state and pure
functions.

`HybridState` holds everything the loop remembers per robot; every function below is one step
of the loop, takes tensors and returns new ones (the executor in `hybrid.py` wires them):

    observe_outcome  -> the step's outcome into the W-step history (eq:score inputs)
    gate_features / gate_probability (features.py, gate.py, eq:gate)
    adapt            -> eq:score, eq:label, eq:update: the online SGD step (Delta_up)
    hysteresis       -> eq:hyst: counters and the gate state s
    executed_branch  -> which branch acts this step (no-path rule, exploration)
    recovery_trigger -> when the recovery override fires
    escape_moves     -> the symmetry-breaking manoeuvre
"""

from __future__ import annotations

import torch
from tensordict import tensorclass

from vorl_trl.env.dynamics import ACTION_DELTAS
from vorl_trl.env.rng import keyed_uniform
from vorl_trl.env.world import StepInfo, World
from vorl_trl.execution.gate import (
    GateConfig,
    comparative_label,
    hysteresis_counters,
    online_update,
    pseudo_label,
    surrogate_score,
    switch_state,
)
from vorl_trl.planning.bfs import UNREACHABLE

# Columns of HybridState.hist, one per quantity kept over the last W steps.
HIST = ("cov", "dist", "risk", "stall", "plan", "flip", "branch_flip", "dens")
_H = {name: k for k, name in enumerate(HIST)}


@tensorclass
class HybridState:
    """Per-robot memory of the hybrid executor; batch size [B, N]."""

    w: torch.Tensor  # [B, N, F] gate weights w_i
    b: torch.Tensor  # [B, N] gate bias b_i
    c_high: torch.Tensor  # [B, N] long, eq:hyst counter of p >= tau_H
    c_low: torch.Tensor  # [B, N] long, eq:hyst counter of p <= tau_L
    s: torch.Tensor  # [B, N] bool, gate state (True = planner), starts at 1
    executed: torch.Tensor  # [B, N] bool, branch executed on the last step (True = planner)
    since_dist: torch.Tensor  # [B, N] long, steps without BFS progress to the goal
    since_any: torch.Tensor  # [B, N] long, steps without BFS progress nor new cells
    since_path: torch.Tensor  # [B, N] long, steps since the planner last had a path
    recovery_left: torch.Tensor  # [B, N] long, manoeuvre steps still to run
    recoveries: torch.Tensor  # [B, N] long, recovery activations so far
    explore_left: torch.Tensor  # [B, N] long, steps left on the branch opposite to s
    prev_dist: torch.Tensor  # [B, N] int32, BFS distance to the goal before the last step
    prev_goal: torch.Tensor  # [B, N, 2] long, the goal held before the last step
    hist: torch.Tensor  # [B, N, W, len(HIST)] float, ring of the last W steps
    baseline: torch.Tensor  # [B, N, 2] float, running window score Q of (reactive, planner)
    baseline_n: torch.Tensor  # [B, N, 2] float, windows averaged into `baseline`


def initial_state(B: int, N: int, w0: torch.Tensor, b0: torch.Tensor, window: int,
                  device: torch.device) -> HybridState:  # fmt: skip
    """A fresh state: the initial gate (w0 [F], b0 []) on every robot, s = 1 (planner)."""
    z = lambda dtype=torch.long: torch.zeros(B, N, dtype=dtype, device=device)  # noqa: E731
    return HybridState(
        w=w0.to(device).expand(B, N, -1).clone(),
        b=b0.to(device).expand(B, N).clone(),
        c_high=z(), c_low=z(),
        s=torch.ones(B, N, dtype=torch.bool, device=device),
        executed=torch.ones(B, N, dtype=torch.bool, device=device),
        since_dist=z(), since_any=z(), since_path=z(), recovery_left=z(), recoveries=z(),
        explore_left=z(),
        prev_dist=torch.full((B, N), UNREACHABLE, dtype=torch.int32, device=device),
        prev_goal=torch.full((B, N, 2), -1, dtype=torch.long, device=device),
        hist=torch.zeros(B, N, window, len(HIST), device=device),
        baseline=torch.zeros(B, N, 2, device=device),
        baseline_n=torch.zeros(B, N, 2, device=device),
        batch_size=[B, N],
    )  # fmt: skip


def reset_rows(state: HybridState, fresh: HybridState, mask: torch.Tensor) -> HybridState:
    """`state` with the worlds of mask [B] (bool) replaced by `fresh`'s rows."""
    state[mask] = fresh[mask]
    return state


def push(hist: torch.Tensor, t: torch.Tensor, column: str, value: torch.Tensor) -> None:
    """Write value [B, N] into the ring hist [B, N, W, K] at slot t % W [B] of `column`."""
    slot = (t % hist.shape[2]).view(-1, 1, 1).expand(-1, hist.shape[1], 1)
    hist[..., _H[column]].scatter_(2, slot, value.to(hist.dtype).unsqueeze(-1))


def clear(hist: torch.Tensor, mask: torch.Tensor, columns: tuple[str, ...]) -> None:
    """Zero the history of `columns` for the robots of mask [B, N]."""
    for column in columns:
        hist[..., _H[column]].masked_fill_(mask.unsqueeze(-1), 0)


def window_sum(hist: torch.Tensor, column: str) -> torch.Tensor:
    """[B, N]: the column summed over the last W steps."""
    return hist[..., _H[column]].sum(-1)


def observe_outcome(
    state: HybridState, world: World, info: StepInfo, dist: torch.Tensor, ok: torch.Tensor,
    density: torch.Tensor,
) -> HybridState:  # fmt: skip
    """The outcome of the step just taken (world is now at t) into the history: new cells, BFS
    progress to an unchanged goal, risk (collisions + blocked moves), stall; the no-progress
    counters and the time since the planner last had a path. dist [B, N] int32 and ok [B, N]
    bool are the planner's distance and feasibility now, density [B, N] the dynamic density."""
    same_goal = (world.goals == state.prev_goal).all(-1)
    both = same_goal & (dist < UNREACHABLE) & (state.prev_dist < UNREACHABLE)
    progress = torch.where(both, state.prev_dist - dist, 0).float()
    closer = progress > 0
    new_cov = info.new_cells > 0
    t = world.t - 1
    push(state.hist, t, "cov", info.new_cells)
    push(state.hist, t, "dist", progress)
    push(state.hist, t, "risk", info.collision.float() + info.blocked.float())
    push(state.hist, t, "stall", ~(closer | new_cov))
    push(state.hist, t, "dens", density)
    state.since_dist = torch.where(closer | ~same_goal, 0, state.since_dist + 1)
    state.since_any = torch.where(closer | new_cov, 0, state.since_any + 1)
    state.since_path = torch.where(ok, 0, state.since_path + 1)
    return state


def adapt(
    state: HybridState, z: torch.Tensor, p: torch.Tensor, due: torch.Tensor, g: GateConfig
) -> tuple[HybridState, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Online adaptation at the robots of due [B, N] (eq:score, eq:label, eq:update).

    Q over the last W steps; the label by `g.labelling`: `paper` 1{Q >= 0}, `branch_aware`
    (inverted for a reactive window), `comparative` (is the branch that ran better than the other
    branch's running score in this robot's world; see gate.comparative_label). Returns
    (state, q [B, N], y [B, N], labelled [B, N] bool: a pair the update learnt from)."""
    h = state.hist
    q = surrogate_score(window_sum(h, "cov"), window_sum(h, "dist"), window_sum(h, "risk"),
                        window_sum(h, "stall"), g)  # fmt: skip
    share = window_sum(h, "plan") / h.shape[2]
    if g.labelling == "comparative":
        ran = (share >= 0.5).long()  # 1: the window ran on the planner
        y, labelled = comparative_label(q, ran, state.baseline, state.baseline_n, g.margin)
        labelled = labelled & due
        # the world's running score of each branch: every robot's due window joins its branch
        sample = torch.nn.functional.one_hot(ran, 2).float() * due.unsqueeze(-1).float()  # [B, N, 2]
        n_new = state.baseline_n.sum(1, keepdim=True) + sample.sum(1, keepdim=True)  # [B, 1, 2]
        total = (state.baseline * state.baseline_n).sum(1, keepdim=True)
        total = total + (sample * q.unsqueeze(-1)).sum(1, keepdim=True)
        mean = torch.where(n_new > 0, total / n_new.clamp_min(1), 0.0)
        N = q.shape[1]
        state.baseline = mean.expand(-1, N, -1).clone()
        state.baseline_n = (n_new / N).expand(-1, N, -1).clone()
    else:
        y = pseudo_label(q, share, branch_aware=g.labelling == "branch_aware")
        labelled = due & (q.abs() >= g.margin)
    if g.online:
        w, b = online_update(state.w, state.b, z, p, y, q, g.lr, g.l2, g.margin, on=labelled)
        state.w = torch.where(due.unsqueeze(-1), w, state.w)
        state.b = torch.where(due, b, state.b)
    return state, q, y, labelled


def hysteresis(state: HybridState, p: torch.Tensor, t: torch.Tensor, g: GateConfig) -> HybridState:
    """eq:hyst: consecutive-step counters and the dwell-K switch of s; the gate's flips go into
    the history (oscillation is counted from them)."""
    state.c_high, state.c_low = hysteresis_counters(p, state.c_high, state.c_low, g.tau_high, g.tau_low)
    s = switch_state(state.s, state.c_high, state.c_low, g.dwell)
    push(state.hist, t, "flip", s != state.s)
    state.s = s
    return state


def executed_branch(s: torch.Tensor, ok: torch.Tensor, exploring: torch.Tensor, no_path: str,
                    switch: str) -> torch.Tensor:  # fmt: skip
    """[B, N] bool, True = the planner acts this step.

    switch `rule`: the planner whenever it has a path (the ablation's Base). switch `gate`: the
    gate state s, flipped for robots `exploring` the other branch (comparative labels); with
    no_path `reactive` (Algorithm 1) a robot without a planner path goes reactive for the step,
    with `stay` the planner keeps the step and waits (a safe no-op, goal kept)."""
    if switch == "rule":
        return ok
    s = s ^ exploring
    return s & ok if no_path == "reactive" else s


def recovery_trigger(state: HybridState, ok: torch.Tensor, has_goal: torch.Tensor,
                     running: torch.Tensor, triggers: tuple[str, ...], window: int, dwell: int,
                     switches: int, oscillation_from: str) -> torch.Tensor:  # fmt: skip
    """[B, N] bool: robots whose recovery override fires now (docs/spec.md section 4 triggers by
    name): `infeasible` (no planner path for K = dwell steps), `stall` (neither BFS progress nor new
    cells over W steps), `oscillation` (>= `switches` flips of the gate state, or with
    oscillation_from `branch` of the executed branch, within W steps)."""
    fire = torch.zeros_like(ok)
    if "infeasible" in triggers:
        fire |= has_goal & (state.since_path >= dwell)
    if "stall" in triggers:
        fire |= state.since_any >= window
    if "oscillation" in triggers:
        column = "flip" if oscillation_from == "gate" else "branch_flip"
        fire |= window_sum(state.hist, column) >= switches
    return fire & (state.recovery_left == 0) & running


def escape_moves(world: World, on: torch.Tensor, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Symmetry breaking: a feasible move away from the nearest teammate within R_s, else from
    the nearest dynamic obstacle in view, else a keyed random feasible move. Of two robots in
    recovery next to each other the lower index keeps priority (it does not yield).

    Returns (actions [B, N], yields [B, N] bool: the robot runs the manoeuvre)."""
    B, N, R = world.B, world.N, world.cfg.sense_radius
    pos = world.robot_pos
    eye = torch.eye(N, dtype=torch.bool, device=world.device)
    cheb = (pos.unsqueeze(2) - pos.unsqueeze(1)).abs().amax(-1)  # [B, N, N]
    manh = (pos.unsqueeze(2) - pos.unsqueeze(1)).abs().sum(-1)
    near = (cheb <= R) & ~eye
    big = 10 * (world.H + world.W)
    mate = torch.where(near, manh, big).argmin(-1)  # [B, N]
    has_mate = near.any(-1)
    rep = pos.gather(1, mate.unsqueeze(-1).expand(B, N, 2))
    if world.D > 0:
        dp = world.dyn_pos
        dcheb = (pos.unsqueeze(2) - dp.unsqueeze(1)).abs().amax(-1)  # [B, N, D]
        dman = (pos.unsqueeze(2) - dp.unsqueeze(1)).abs().sum(-1)
        seen = dcheb <= R
        obst = torch.where(seen, dman, big).argmin(-1)
        orep = dp.gather(1, obst.unsqueeze(-1).expand(B, N, 2))
        rep = torch.where(has_mate.unsqueeze(-1), rep, orep)
        has_rep = has_mate | seen.any(-1)
    else:
        has_rep = has_mate
    mask = world.action_mask()
    cand = pos.unsqueeze(2) + ACTION_DELTAS.to(world.device)[1:]  # [B, N, 4, 2]
    score = (cand - rep.unsqueeze(2)).abs().sum(-1).float()  # [B, N, 4]
    key = keyed_uniform(seed, world.world_id.view(B, 1, 1), world.t.view(B, 1, 1),
                        torch.arange(N, device=world.device).view(1, N, 1),
                        torch.arange(4, device=world.device).view(1, 1, 4), 7)  # fmt: skip
    score = torch.where(has_rep.unsqueeze(-1), score + 0.01 * key, key)
    score = torch.where(mask[..., 1:], score, -1.0)
    best = score.argmax(-1) + 1
    actions = torch.where(mask[..., 1:].any(-1), best, 0)
    both = near & on.unsqueeze(1) & on.unsqueeze(2)
    higher = torch.arange(N, device=world.device).view(1, 1, N) > torch.arange(N, device=world.device).view(1, N, 1)
    keeps = (both & higher).any(-1) & ~(both & ~higher & ~eye).any(-1)
    return actions, ~keeps
