"""Evaluate one setting end to end and write its files into an output directory.

Files: `results.csv` (one row per setting), `metrics.json` (per-episode metrics and aggregates,
per setting), `version.txt`, and `episodes/<setting>/episode_<k>.npz` for the first `record`
episodes (SPEC section 7).
"""

from __future__ import annotations

import re
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from vorl_trl import __version__
from vorl_trl.env.config import resolve_device
from vorl_trl.env.world import World
from vorl_trl.evaluation.aggregate import (
    CI_METHOD,
    Setting,
    aggregate,
    episode_metrics,
    results_row,
    write_json,
    write_results_csv,
)
from vorl_trl.evaluation.components import build_allocator, build_executor
from vorl_trl.evaluation.config import EvalConfig
from vorl_trl.evaluation.record import episode_path, write_episode
from vorl_trl.evaluation.rollout import RolloutResult, rollout


def gate_name(cfg: EvalConfig) -> str:
    """The run's gate option ("none" when the executor has no gate; resolved by validate)."""
    return cfg.gate.name if cfg.gate.name != "auto" else "none"


def setting_of(cfg: EvalConfig, world: World) -> Setting:
    """Name and identity of the setting, e.g. `s40_n4_d8_nearest_random` (`factory_n4_d2_...` for
    a fixed map, `s40x60_...` for a non-square random one, `..._<gate>` when there is a gate)."""
    H, W = world.H, world.W
    if cfg.env.map is not None:
        tag = re.sub(r"[^A-Za-z0-9]+", "-", Path(cfg.env.map).stem).strip("-") or "map"
    else:
        tag = f"s{H}" if H == W else f"s{H}x{W}"
    gate = gate_name(cfg)
    name = f"{tag}_n{world.N}_d{world.D}_{cfg.allocator.name}_{cfg.executor.name}"
    if gate != "none":
        name += f"_{gate}"
    return Setting(
        setting=name,
        map_size=str(H) if H == W else f"{H}x{W}",
        robots=world.N,
        dynamic_obstacles=world.D,
        allocator=cfg.allocator.name,
        executor=cfg.executor.name,
        gate=gate,
        runs=world.B,
        device=str(world.device),
    )


def prepare(cfg: EvalConfig) -> tuple[World, Any, Any]:
    """Validate everything and build (world, allocator, executor); ConfigError on bad input."""
    cfg.validate()
    device: torch.device = resolve_device(cfg.device)
    context = {"seed": cfg.seed, "device": device, "env": cfg.env, "gate": cfg.gate}
    executor = build_executor(cfg.executor, context)
    allocator = build_allocator(
        cfg.allocator, {**context, "reassign_every": cfg.env.reassign_every}
    )
    world = World(cfg.env, batch_size=cfg.runs, seed=cfg.seed, device=device)
    return world, allocator, executor


def write_outputs(
    out_dir: Path, setting: Setting, result: RolloutResult, cfg: EvalConfig
) -> dict[str, Any]:
    """Write records, metrics.json, results.csv and version.txt; returns the results.csv row."""
    episodes = episode_metrics(result)
    agg = aggregate(episodes)
    row = results_row(setting, agg, result)
    for k, arrays in enumerate(result.records):
        write_episode(episode_path(out_dir, setting.setting, k), arrays, episodes[k])
    write_json(out_dir / "metrics.json", {
        "version": __version__,
        "ci_method": CI_METHOD,
        "settings": {setting.setting: {
            "setting": asdict(setting),
            "seed": cfg.seed,
            "t_max": int(cfg.env.t_max),
            "aggregate": agg,
            "planner_share_pooled": row["planner_share"],
            "wall_s": result.wall_s,
            "step_wall_s": result.step_wall.tolist(),
            "episodes": episodes,
        }},
    })  # fmt: skip
    write_results_csv(out_dir / "results.csv", [row])
    (out_dir / "version.txt").write_text(f"vorl-trl {__version__}\ntorch {torch.__version__}\n")
    return row


def evaluate(cfg: EvalConfig, out_dir: str | Path) -> dict[str, Any]:
    """Validate, roll out the `cfg.runs` worlds as one batch, write the files; the results row."""
    world, allocator, executor = prepare(cfg)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = rollout(world, allocator, executor, record=cfg.record, progress=cfg.progress)
    return write_outputs(out_dir, setting_of(cfg, world), result, cfg)
