"""The batched evaluation rollout: every world of a World object runs one episode to its end.

Branch statistics (per world, summed over its robots, counted only on steps where the world was
still running before the step):

- `robot_steps`: active robot-steps (N per step the world ran, so N * T_b);
- `planner_steps`: robot-steps whose executed branch was PLANNER;
- `recoveries`: recovery activations, i.e. transitions into RECOVERY (a robot whose branch is
  RECOVERY on a step where it was not RECOVERY on its previous step; a RECOVERY on the very
  first step counts as one activation);
- `switches`: branch changes, i.e. steps on which a robot's branch differs from its branch on
  the previous step (any change among REACTIVE / PLANNER / RECOVERY; the first step has no
  previous step and is never a switch).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from vorl_trl.env.goals import GoalProvider
from vorl_trl.env.world import World
from vorl_trl.execution.base import PLANNER, RECOVERY, Executor
from vorl_trl.execution.loop import advance, decide

# Per-step arrays of an episode record and their dtypes (docs/spec.md section 7).
_STATE_KEYS = {"robot_pos": np.int16, "dynamic_pos": np.int16, "known": np.int8, "goals": np.int16}
_STEP_KEYS = {"actions": np.int8, "branch": np.int8, "collisions": np.bool_}


@dataclass
class RolloutResult:
    """What one batched rollout produced. Arrays are numpy, one entry per world [B]."""

    metrics: dict[str, np.ndarray]  # World.episode_metrics() at the end, each [B]
    steps: np.ndarray  # [B] int: T_b, the steps world b ran
    coverage: list[np.ndarray]  # B arrays [T_b + 1] float: known fraction at t = 0..T_b
    robot_steps: np.ndarray  # [B] int, see the module docstring
    planner_steps: np.ndarray  # [B] int
    recoveries: np.ndarray  # [B] int
    switches: np.ndarray  # [B] int
    step_wall: np.ndarray  # [S] float: seconds of each batched step (S = max_b T_b)
    episode_wall: np.ndarray  # [B] float: seconds of the batched steps world b was running for
    wall_s: float  # seconds of the whole rollout, start-up of the loop included
    device: str
    robots: int  # N
    # docs/spec.md section 7 arrays of the first K episodes
    records: list[dict[str, np.ndarray]] = field(default_factory=list)
    # further per-episode metrics [B] (comm=limited: the channel's counts; executor=icbs: its calls)
    extra: dict[str, np.ndarray] = field(default_factory=dict)


def _snapshot(world: World, k: int) -> dict[str, torch.Tensor]:
    """Copies of the first k worlds' recorded state at the current t (kept on the device)."""
    return {
        "robot_pos": world.robot_pos[:k].clone(),  # [k, N, 2]
        "dynamic_pos": world.dyn_pos[:k].clone(),  # [k, D, 2]
        "known": world.known[:k].clone(),  # [k, H, W]
        "goals": world.goals[:k].clone(),  # [k, N, 2]
    }


def rollout(
    world: World,
    goal_provider: GoalProvider,
    executor: Executor,
    record: int = 0,
    progress: bool = True,
) -> RolloutResult:
    """Run every world of a freshly reset `world` until it is done (at most world.T steps).

    Per step `vorl_trl.execution.loop` (paper Algorithm 1): executor.fidelity ->
    goal_provider.update(p) -> executor.act -> world.step -> executor.observe, all batched; the
    first `record` worlds' state is kept for their episode records (goals[t] is the goal
    assigned at t).
    """
    start = time.perf_counter()
    B, N, dev = world.B, world.N, world.device
    k = min(int(record), B)
    executor.reset(world)

    robot_steps = torch.zeros(B, dtype=torch.long, device=dev)
    planner_steps = torch.zeros(B, dtype=torch.long, device=dev)
    recoveries = torch.zeros(B, dtype=torch.long, device=dev)
    switches = torch.zeros(B, dtype=torch.long, device=dev)
    prev_branch = torch.full((B, N), -1, dtype=torch.int8, device=dev)  # -1: no step yet
    states = [_snapshot(world, k)] if k else []
    step_logs: list[dict[str, torch.Tensor]] = []
    step_wall: list[float] = []

    bar = tqdm(
        total=world.T,
        unit="step",
        desc="rollout",
        file=sys.stderr,
        leave=False,
        disable=not (progress and sys.stderr.isatty()),
    )
    active = ~world.done  # [B]
    running = bool(active.any())
    while running and len(step_wall) < world.T:
        tic = time.perf_counter()
        out = decide(world, goal_provider, executor)
        if k:
            states[-1]["goals"] = world.goals[:k].clone()  # [k, N, 2]
        info = advance(world, executor, out)

        live = active.unsqueeze(1)  # [B, 1]
        branch = out.branch.to(torch.int8)  # [B, N]
        robot_steps += active.long() * N
        planner_steps += ((branch == PLANNER) & live).sum(1)
        recoveries += ((branch == RECOVERY) & (prev_branch != RECOVERY) & live).sum(1)
        switches += ((prev_branch >= 0) & (branch != prev_branch) & live).sum(1)
        prev_branch = torch.where(live, branch, prev_branch)
        if k:
            step_logs.append(
                {
                    "actions": info.action[:k].clone(),  # [k, N]
                    "branch": branch[:k].clone(),  # [k, N]
                    "collisions": info.collision[:k].clone(),  # [k, N]
                }
            )
            states.append(_snapshot(world, k))

        active = ~world.done
        running = bool(active.any())  # host sync: the step's work is finished here
        step_wall.append(time.perf_counter() - tic)
        if not bar.disable:
            bar.set_postfix(active=int(active.sum()), refresh=False)
            bar.update(1)
    bar.close()

    steps = world.t.cpu().numpy().astype(np.int64)  # [B]
    walls = np.asarray(step_wall, dtype=np.float64)
    cum = np.concatenate(([0.0], np.cumsum(walls)))
    coverage = world.coverage.cpu().numpy()
    metrics = {key: v.cpu().numpy() for key, v in world.episode_metrics().items()}
    result = RolloutResult(
        metrics=metrics,
        steps=steps,
        coverage=[coverage[b, : steps[b] + 1].astype(np.float64) for b in range(B)],
        robot_steps=robot_steps.cpu().numpy(),
        planner_steps=planner_steps.cpu().numpy(),
        recoveries=recoveries.cpu().numpy(),
        switches=switches.cpu().numpy(),
        step_wall=walls,
        episode_wall=cum[steps],  # world b ran steps 0..T_b-1
        wall_s=time.perf_counter() - start,
        device=str(dev),
        robots=N,
    )
    if k:
        result.records = _records(world, states, step_logs, steps[:k])
    return result


def _records(
    world: World, states: list[dict], step_logs: list[dict], steps: np.ndarray
) -> list[dict[str, np.ndarray]]:
    """docs/spec.md section 7 arrays (all but `metrics`) of the first k worlds, each cut at its own
    T_b."""
    stacked = {key: torch.stack([s[key] for s in states], 1).cpu().numpy() for key in _STATE_KEYS}
    if step_logs:
        logged = {
            key: torch.stack([s[key] for s in step_logs], 1).cpu().numpy() for key in _STEP_KEYS
        }
    else:  # every recorded world was done at reset
        logged = {
            key: np.zeros((len(steps), 0, world.N), dtype=dt) for key, dt in _STEP_KEYS.items()
        }
    static = world.static[: len(steps)].cpu().numpy()
    records = []
    for b, T in enumerate(steps.tolist()):
        rec = {"static_obstacles": static[b].astype(np.bool_)}
        rec.update({key: stacked[key][b, : T + 1].astype(dt) for key, dt in _STATE_KEYS.items()})
        rec.update({key: logged[key][b, :T].astype(dt) for key, dt in _STEP_KEYS.items()})
        records.append(rec)
    return records
