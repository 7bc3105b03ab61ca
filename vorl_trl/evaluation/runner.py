"""Evaluate one setting end to end and write its files into an output directory.

Files: `results.csv` (one row per setting), `metrics.json` (per-episode metrics and aggregates,
per setting), `version.txt`, and `episodes/<setting>/episode_<k>.npz` for the first `record`
episodes (docs/spec.md section 7). `run_setting` evaluates one setting (its records written at
once), `write_run` writes the files of one or several settings (an experiment, `experiment.py`).
"""

from __future__ import annotations

import pickle
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from vorl_trl import __version__
from vorl_trl.env.config import resolve_device
from vorl_trl.env.world import World
from vorl_trl.errors import ConfigError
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
from vorl_trl.integrity import CorruptFile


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
    if cfg.comm.limited:
        name += f"_{cfg.comm.tag()}"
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


_LOAD_ERRORS = (OSError, EOFError, KeyError, ValueError, RuntimeError, pickle.UnpicklingError)


_UNREADABLE = "not a readable torch checkpoint (corrupt, or another kind of file)"


def _loaded_file(err: BaseException) -> str | None:
    """The file being read when `err` was raised, as the error names it (an OSError's
    `filename`; the loaders' CorruptFile and ValueError messages name their file themselves)."""
    name = getattr(err, "filename", None)
    return str(name) if name else None


def _what(err: BaseException) -> str:
    """One line saying what is wrong with the file."""
    if isinstance(err, FileNotFoundError) and getattr(err, "filename", None):
        return "no such file"
    if isinstance(err, KeyError):
        return f"has no entry {err.args[0]!r}" if err.args else "lacks an entry"
    lines = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()] or [
        type(err).__name__
    ]
    what = lines[0]
    if what.endswith(":") and len(lines) > 1:  # e.g. "Error(s) in loading state_dict for X:"
        what = f"{what} {lines[1][:200]}"
    what = re.sub(
        r"(Weights only load failed|PytorchStreamReader failed|invalid load key).*",
        _UNREADABLE,
        what,
    )
    if isinstance(err, pickle.UnpicklingError) and _UNREADABLE not in what:
        what = _UNREADABLE
    return what


def _build(group: str, build_fn, option: Any, context: dict[str, Any]) -> Any:
    """build_fn(option, context), with a loading failure (missing or corrupt checkpoint, ...)
    turned into a one-line ConfigError that names the file and what is wrong."""
    try:
        return build_fn(option, context)
    except ConfigError:
        raise
    except _LOAD_ERRORS as err:
        what, path = _what(err), _loaded_file(err)
        where = f"checkpoint {path}: " if path and path not in what else ""
        kind = "" if isinstance(err, CorruptFile) else f" ({type(err).__name__})"  # said already
        raise ConfigError(f"{group}={option.name}: cannot build it: {where}{what}{kind}") from err


def prepare(cfg: EvalConfig, built: tuple[Any, Any] | None = None) -> tuple[World, Any, Any]:
    """Validate everything and build (world, allocator, executor); ConfigError on bad input
    (a missing or corrupt checkpoint included). `built`: (executor, allocator) from `check`."""
    executor, allocator = built if built is not None else check(cfg)
    world = World(cfg.env, batch_size=cfg.runs, seed=cfg.seed, device=resolve_device(cfg.device),
                  world_offset=cfg.world_offset)
    if bool(world.done.all()):  # not a perfect score: nothing was left to explore
        raise ConfigError(
            f"every one of the {cfg.runs} worlds has no frontier at reset (the robots see all "
            f"there is to see from their starts at env.sense_radius={cfg.env.sense_radius}): "
            "nothing to explore; use a larger map, fewer robots or a smaller sense radius"
        )
    return world, allocator, executor


# Bytes a rollout holds per robot and cell of a world ([B, N, H*W] tensors: the visited sets,
# the allocators' and the planner's distance fields and their temporaries) and per cell ([B, H,
# W] maps). A generous estimate from the tensors' dtypes, to refuse what cannot fit, not a bound.
BYTES_PER_ROBOT_CELL = 24
BYTES_PER_CELL = 32


def memory_estimate(cfg: EvalConfig) -> int:
    """Bytes the rollout of `cfg` needs, about (see BYTES_PER_ROBOT_CELL)."""
    from vorl_trl.env.maps import fixed_map

    grid = fixed_map(cfg.env) if cfg.env.map is not None else None
    H, W = grid.shape if grid is not None else (cfg.env.H, cfg.env.W)
    cells = cfg.runs * H * W
    steps = cfg.runs * (cfg.env.t_max_for(H, W) + 1) * 8 * 4  # per-step per-world series
    need = cells * (cfg.env.robots * BYTES_PER_ROBOT_CELL + BYTES_PER_CELL) + steps
    if cfg.comm.limited:
        need += cells * cfg.env.robots * comm_bytes_per_robot_cell(cfg.comm.delay)
    return need


def comm_bytes_per_robot_cell(delay: int) -> int:
    """comm=limited's bytes per robot and cell: the map, stamp and outbox rank (5), delay + 1
    message slots (value, stamp and the numba lists' cell index: 7 each), the robot views of
    the allocator (frontiers, routable cells and their temporaries: 8)."""
    return 5 + 7 * (delay + 1) + 8


def available_memory(device: torch.device) -> int | None:
    """Bytes free for a new allocation on `device` (None when unknown)."""
    if device.type == "cuda":
        return int(torch.cuda.mem_get_info(device)[0])
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(cfg: EvalConfig, device: torch.device) -> None:
    """ConfigError, with the figures, when the rollout cannot fit the device's free memory."""
    need, free = memory_estimate(cfg), available_memory(device)
    if free is not None and need > free:
        raise ConfigError(
            f"runs={cfg.runs} of a {cfg.env.H}x{cfg.env.W} world with {cfg.env.robots} robots "
            f"need about {need / 2**30:.1f} GiB of memory, {device} has {free / 2**30:.1f} GiB "
            "available: use fewer runs (or a smaller world)"
        )


def check(cfg: EvalConfig) -> tuple[Any, Any]:
    """Validate `cfg` and build its (executor, allocator): everything that can fail on bad input
    before a world is made. ConfigError (one line) on the first problem."""
    cfg.validate()
    device: torch.device = resolve_device(cfg.device)
    check_memory(cfg, device)
    context = {"seed": cfg.seed, "device": device, "env": cfg.env, "gate": cfg.gate}
    executor = _build("executor", build_executor, cfg.executor, context)
    allocator = _build(
        "allocator",
        build_allocator,
        cfg.allocator,
        {**context, "reassign_every": cfg.env.reassign_every},
    )
    return executor, allocator


@dataclass
class SettingOutput:
    """What one evaluated setting contributes to its run directory."""

    setting: Setting
    row: dict[str, Any]  # its results.csv row
    entry: dict[str, Any]  # its metrics.json entry (aggregates, per-episode metrics)
    records: list[Path] = field(default_factory=list)  # its docs/spec.md section 7 episode files


def run_setting(
    cfg: EvalConfig,
    out_dir: str | Path,
    progress: bool | None = None,
    built: tuple[Any, Any] | None = None,
) -> SettingOutput:
    """Validate, roll out the `cfg.runs` worlds as one batch and write the setting's episode
    records; the rest (metrics.json, results.csv) is written by `write_run`. `built`: the
    (executor, allocator) `check(cfg)` returned, to skip building them again."""
    world, allocator, executor = prepare(cfg, built)
    show = cfg.progress if progress is None else progress
    channel = None
    if cfg.comm.limited:  # comm=ideal takes the shared map's path untouched
        from vorl_trl.evaluation.comm import wrap

        keep = min(cfg.record, cfg.runs) if cfg.record_robot_maps else 0
        allocator, executor, channel = wrap(cfg.comm, world, cfg.seed, allocator, executor, keep)
    result = rollout(world, allocator, executor, record=cfg.record, progress=show)
    if channel is not None:
        attach_comm(result, channel)
    counts = getattr(executor, "episode_metrics", None)  # executor=icbs: its calls and timeouts
    if counts is not None:
        result.extra.update(counts())
    out = summarize_setting(cfg, setting_of(cfg, world), result, Path(out_dir))
    if cfg.env.map is not None:  # the map the worlds were given, as it was used
        out.entry["map"] = {"map": cfg.env.map, "height": world.H, "width": world.W,
                            "closed_free_cells": int(world.closed_cells)}  # fmt: skip
    return out


def attach_comm(result: RolloutResult, channel: Any) -> None:
    """The channel's per-episode counts into `result.extra`, and each robot's map (when the
    channel kept them: record_robot_maps) into the records as `robot_known` [T+1, N, H, W]."""
    result.extra.update({k: v.cpu().numpy() for k, v in channel.episode_metrics().items()})
    if channel.history and result.records:
        maps = torch.stack(channel.history, 1).cpu().numpy()  # [k, S+1, N, H, W]
        for b, rec in enumerate(result.records):
            rec["robot_known"] = maps[b, : rec["robot_pos"].shape[0]].astype("int8")


def summarize_setting(
    cfg: EvalConfig, setting: Setting, result: RolloutResult, out_dir: Path
) -> SettingOutput:
    """Aggregate a rollout and write its episode records."""
    episodes = episode_metrics(result, first=cfg.world_offset)  # episode k: world offset + k
    agg = aggregate(episodes)
    row = results_row(setting, agg, result)
    records = [
        write_episode(episode_path(out_dir, setting.setting, k), arrays, episodes[k])
        for k, arrays in enumerate(result.records)
    ]
    entry = {
        "setting": asdict(setting),
        "seed": cfg.seed,
        "world_offset": cfg.world_offset,
        "t_max": int(cfg.env.t_max),
        "aggregate": agg,
        "planner_share_pooled": row["planner_share"],
        "wall_s": result.wall_s,
        "step_wall_s": result.step_wall.tolist(),
        "episodes": episodes,
    }
    if cfg.comm.limited:
        entry["comm"] = asdict(cfg.comm)
    return SettingOutput(setting, row, entry, records)


def write_run(out_dir: str | Path, outputs: list[SettingOutput]) -> Path:
    """metrics.json, then results.csv (one row per setting, written once and atomically, so a
    run killed half-way leaves none) and version.txt. Returns the results.csv path."""
    out_dir = Path(out_dir)
    write_json(out_dir / "metrics.json", {
        "version": __version__,
        "ci_method": CI_METHOD,
        "settings": {o.setting.setting: o.entry for o in outputs},
    })  # fmt: skip
    path = write_results_csv(out_dir / "results.csv", [o.row for o in outputs])
    write_version(out_dir)
    return path


def write_version(out_dir: str | Path) -> None:
    (Path(out_dir) / "version.txt").write_text(
        f"vorl-trl {__version__}\ntorch {torch.__version__}\n"
    )
