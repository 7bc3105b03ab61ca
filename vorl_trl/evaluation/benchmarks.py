"""Benchmarks of the library's steps, for `vorl-bench` (which parses and prints).

`bench_allocation`: the cost of one reassignment round and one planner step, each split
between the BFS searches (the functions timed as "bfs", `vorl_trl.timing`) and the rest.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable

import torch

import vorl_trl.allocation  # noqa: F401 - registers the frontier allocators
from vorl_trl.env import EnvConfig, World
from vorl_trl.env.goals import ALLOCATORS
from vorl_trl.errors import ConfigError
from vorl_trl.execution.astar import AstarExecutor
from vorl_trl.execution.loop import run_step
from vorl_trl.timing import Stopwatch


def median_ms(fn: Callable[[], object], repeats: int, sync: Callable[[], None]) -> tuple[float, float]:
    """(total, BFS) wall ms of the call of `fn` with the median total over `repeats` calls
    (one call before, not counted: caches and compilation)."""
    fn()
    runs = []
    for _ in range(repeats):
        with Stopwatch() as watch:
            sync()
            tic = time.perf_counter()
            fn()
            sync()
            runs.append((time.perf_counter() - tic, watch.seconds["bfs"]))
    total, bfs = sorted(runs)[len(runs) // 2]
    return round(1000 * total, 3), round(1000 * bfs, 3)


def bench_allocation(size: int, robots: int, dynamic: int, batch: int, allocator: str,
                     warmup: int, repeats: int, device: str, seed: int = 0) -> dict:  # fmt: skip
    """Median wall ms of one reassignment round (every robot due) of `allocator` and of one
    A* planner step, on the maps reached after `warmup` steps of allocator + planner, each split
    into the BFS searches and the rest."""
    if allocator not in ALLOCATORS or allocator == "nearest":
        frontier = [n for n in ALLOCATORS.names() if n != "nearest"]
        raise ConfigError(f"--allocator {allocator!r} is not one of {frontier}")
    cfg = EnvConfig(size=size, robots=robots, dynamic_obstacles=dynamic)
    world = World(cfg, batch, seed=seed, device=device)
    provider = ALLOCATORS.cls(allocator)(reassign_every=cfg.reassign_every)
    executor = AstarExecutor()
    due = []
    for _ in range(warmup):  # also compiles the kernels
        run_step(world, provider, executor)
        due.append(provider.due(world).float().mean().item())
    provider.update(world)  # the goals of the state the round is timed on
    sync = torch.cuda.synchronize if world.device.type == "cuda" else (lambda: None)
    need = ~world.done.unsqueeze(1).expand(world.B, world.N)
    fidelity = torch.ones(world.B, world.N, device=world.device)
    round_ms, round_bfs = median_ms(lambda: provider.assign(world, need, fidelity), repeats, sync)
    plan_ms, plan_bfs = median_ms(lambda: executor.act(world), repeats, sync)
    return {
        "mode": "allocation",
        "allocator": allocator,
        "size": size,
        "robots": robots,
        "dynamic": dynamic,
        "batch": batch,
        "device": str(world.device),
        "warmup_steps": warmup,
        "frontiers_per_world": round(world.frontier.flatten(1).sum(1).float().mean().item(), 1),
        "due_fraction": round(sum(due) / max(len(due), 1), 3),  # robots due per step, warm-up mean
        "round_ms": round_ms,
        "round_bfs_ms": round_bfs,
        "round_rest_ms": round(round_ms - round_bfs, 3),
        "plan_ms": plan_ms,
        "plan_bfs_ms": plan_bfs,
        "plan_rest_ms": round(plan_ms - plan_bfs, 3),
        "torch_threads": torch.get_num_threads(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", ""),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
    }
