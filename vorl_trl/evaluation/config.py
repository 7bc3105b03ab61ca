"""Typed configuration of one evaluation run (the `vorl-eval` command).

These dataclasses are the schemas of the Hydra config (registered in `vorl_trl.cli.config`), but
nothing here imports Hydra: the CLI turns its DictConfig into an `EvalConfig` with
`OmegaConf.to_object` and the evaluation code only ever sees these objects.

An option of the `executor` or `allocator` group is a config dataclass registered in
`EXECUTORS` (`vorl_trl.execution.config`) or `ALLOCATORS` (`vorl_trl.env.config`): its `name`
is the registry key and its `associated_class()` the class built from it (`vorl_trl.registry`).
Nothing here imports torch: the commands validate a config before they load the heavy parts.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field, fields
from typing import Any

from vorl_trl.allocation.config import CoupledAllocatorConfig  # and every allocator's config
from vorl_trl.env.config import (
    CommConfig,
    EnvConfig,
    check_device,
    check_finite,
    check_range,
    check_seed,
)
from vorl_trl.errors import ConfigError
from vorl_trl.execution.config import (  # and every executor's config
    EXECUTORS,
    GATES,
    GateConfig,
    HybridExecutorConfig,
    check_gate_config,
    gate_presets,
)
from vorl_trl.loggers import check_backend
from vorl_trl.seeds import EVAL_SEED

# Ranges of the executor / allocator options' numeric fields, by field name (every float field
# is also checked to be finite, whatever its name): name -> (lo, hi, lo_open).
OPTION_RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "sigma_x": (0.0, None, True), "sigma_g": (0.0, None, True), "beta": (0.0, None, False),
    "lambda0": (0.0, None, False), "lambda1": (0.0, None, False), "rho0": (0.0, None, False),
    "rho1": (0.0, None, False), "utility_weight": (0.0, None, False),
    "potential_scale": (0.0, None, False), "gain_scale": (0.0, None, False),
    "repulsion_radius": (0, None, False), "min_frontier_size": (1, None, False),
    "recovery_steps": (1, None, False), "oscillation_switches": (1, None, False),
}  # fmt: skip


@dataclass
class LevelConfig:
    """One level of an experiment axis: a label, the Hydra overrides that select it, an optional
    numeric value (the x of a curve plot) and the columns that pick the paper's row in the
    experiment's reference CSV (e.g. {method: VORL-A*})."""

    label: str = ""
    overrides: list[str] = field(default_factory=list)
    value: float | None = None
    paper: dict[str, str] = field(default_factory=dict)


@dataclass
class AxisConfig:
    """An experiment axis: a name (a table column, a plot's x/series/facet) and its levels."""

    name: str = ""
    levels: list[LevelConfig] = field(default_factory=list)


@dataclass
class PlotConfig:
    """One PNG of an experiment (see `vorl_trl.evaluation.plots`).

    kind `bars`: one bar per level of `series` (± std), a panel per metric; `curves`: metric
    against the `value` of axis `x`, one line per level of `series`, a 95 % CI band (`band: std`
    for ± std), one row of panels per level of `facet`; `coverage`: normalised new coverage over
    time, one curve per setting (mean and 95 % CI over the runs).
    """

    name: str = "plot"
    kind: str = "bars"
    metrics: list[str] = field(default_factory=lambda: ["sr", "el", "overlap"])
    x: str | None = None
    series: str | None = None
    facet: str | None = None
    band: str = "ci95"


@dataclass
class ExperimentConfig:
    """A preset of several settings (`vorl-eval +experiment=NAME`, conf/experiment/).

    The settings are the product of the `axes` (in order, the last varying fastest); a setting's
    overrides are its levels' overrides in axis order, followed by the command line's (so
    `runs=2` or `env.max_steps=30` apply to every setting). `scale` shrinks (or grows) every
    setting's world for quick runs: map sides x scale (at least 8), dynamic obstacles x scale^2
    rounded up (the same density); robots unchanged. `metrics` are the table's columns, beside
    the paper's figures from `reference` (a CSV of vorl_trl/evaluation/reference/). `params` are
    free values that the overrides may interpolate (`executor=${experiment.params.baseline}`).
    `select` keeps only some levels: each entry is a level label (or `axis=label`); on every
    axis that has a selected level, only the selected levels are kept
    (`experiment.select=[VORL-EXPLORE]`). `name` null: no experiment, one setting.
    """

    name: str | None = None
    title: str = ""
    axes: list[AxisConfig] = field(default_factory=list)
    metrics: list[str] = field(default_factory=lambda: ["sr", "el", "overlap"])
    reference: str | None = None
    plots: list[PlotConfig] = field(default_factory=list)
    scale: float = 1.0
    params: dict[str, Any] = field(default_factory=dict)
    select: list[str] = field(default_factory=list)
    note: str = ""
    spread: str = "std"  # the table's ± : std over the runs, or ci95 (Student-t half-width)


@dataclass
class EvalConfig:
    """One setting: `runs` worlds of `env` rolled out as one batch with `allocator` + `executor`.

    World k of the setting is world `world_offset` + k of `World(env, batch_size=runs, seed=seed)`,
    so two methods evaluated with the same `seed` see the same worlds, starts and obstacle draws
    (docs/spec.md section 6), and a setting's runs can be split into parts (`runs=60
    world_offset=40` gives worlds 40..99 of `runs=100`, episode for episode). `record` episodes (the
    first ones) are saved as docs/spec.md section 7 records, `animate` of them also as GIFs (animate
    implies record >= animate); `tensorboard` adds eval/ scalars and each setting's HParams to the
    run dir (TensorBoard's files; `logger=csv|wandb|mlflow` another backend, `vorl_trl.loggers`);
    `experiment` expands the run into several settings (see ExperimentConfig).
    """

    runs: int = 100
    seed: int = EVAL_SEED
    world_offset: int = 0  # the first world's index in the seed's stream
    record: int = 0
    animate: int = 0
    tensorboard: bool = False
    # the metric logger of those logs (tensorboard | csv | wandb | mlflow); giving one logs
    logger: str | None = None
    device: str = "cpu"
    progress: bool = True
    # a run dir to continue (`vorl-eval ... resume=DIR`): settings already done there are kept
    resume: str | None = None
    overwrite: bool = False  # allow a run dir that holds results (they are replaced)
    # with resume=: fields that may differ from the earlier run's config.yaml although they change
    # its results (e.g. [env.max_steps]); recorded in the run dir's history.jsonl
    resume_allow: list[str] = field(default_factory=list)
    env: EnvConfig = field(default_factory=EnvConfig)
    # None in the schema (an untyped node, so that Hydra can merge any option's dataclass into
    # it; a dataclass default would pin the node to that class), the defaults when built in Python.
    executor: Any = None
    allocator: Any = None
    gate: GateConfig = field(default_factory=lambda: GateConfig(name="auto"))  # typed by the base: any preset merges
    # the robots' communication (comm=ideal: the shared map of docs/spec.md section 1; comm=limited:
    # per-robot maps and a channel, vorl_trl.env.comm)
    comm: CommConfig = field(default_factory=CommConfig)
    # comm=limited: also record each robot's map (`robot_known` [T+1, N, H, W] int8) in the
    # docs/spec.md section 7 records (large)
    record_robot_maps: bool = False
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)

    def __post_init__(self) -> None:
        if self.executor is None:  # the paper's method, as conf/eval.yaml composes it
            self.executor = HybridExecutorConfig()
        if self.allocator is None:
            self.allocator = CoupledAllocatorConfig()

    def validate(self) -> EvalConfig:
        """Raise ConfigError (one line: what and why) on the first invalid field; returns self."""
        check_finite(self)
        if self.runs < 1:
            raise ConfigError(f"runs must be at least 1, got {self.runs}")
        if self.world_offset < 0:
            raise ConfigError(f"world_offset must be >= 0, got {self.world_offset}")
        if self.record < 0:
            raise ConfigError(f"record must be >= 0, got {self.record}")
        if self.animate < 0:
            raise ConfigError(f"animate must be >= 0, got {self.animate}")
        self.record = max(self.record, min(self.animate, self.runs))
        check_seed(self.seed)
        if self.logger is not None:
            check_backend(self.logger, "logger")
        self.env.validate()
        check_device(self.device)
        for group in ("executor", "allocator"):
            option = getattr(self, group)
            if not isinstance(getattr(option, "name", None), str) or not option.name:
                raise ConfigError(f"{group} config {option!r} has no `name` (its registry key)")
            for name, (lo, hi, lo_open) in OPTION_RANGES.items():
                value = getattr(option, name, None)
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    check_range(f"{group}.{name}", value, lo, hi, lo_open=lo_open)
        check_gate_config(self.gate)
        self.comm.validate()
        if self.record_robot_maps and not self.comm.limited:
            raise ConfigError(
                "record_robot_maps=true needs comm=limited (with comm=ideal every robot's map is "
                "the recorded `known`)"
            )
        self._resolve_gate()  # and env.stale_marks=auto
        return self

    def notes(self) -> list[str]:
        """Lines worth saying about a valid config that does not do all it asks for."""
        out = []
        if self.record > self.runs:
            out.append(f"record={self.record} but runs={self.runs}: {self.runs} episodes recorded")
        if (
            self.gate.name not in ("none", "auto")
            and self.gate.init == "cold"
            and self.gate.checkpoint
        ):
            out.append(
                f"gate.checkpoint={self.gate.checkpoint} is ignored: gate={self.gate.name} starts "
                "cold (w = 0, b = 0); a warm gate (warm_static, warm_adapt) loads it"
            )
        return out

    def _resolve_gate(self) -> None:
        """`auto` -> warm_static (the frozen gate of every main comparison, docs/spec.md section 6)
        for a gated executor, none otherwise; a gate on an executor without one is an invalid
        combination."""
        # the executor's class attributes, as its config states them (no class is imported)
        cls = EXECUTORS.config(self.executor.name) if self.executor.name in EXECUTORS else None
        if self.env.stale_marks == "auto" and cls is not None:  # the executor's own reading
            reading = getattr(cls, "stale_marks", "passable")
            if reading == "policy":  # as the executor's reactive policy reads them
                from vorl_trl.execution.policy import policy_stale_marks

                try:
                    reading = policy_stale_marks(getattr(self.executor, "checkpoint", None))
                except (OSError, EOFError, ValueError, KeyError, RuntimeError, pickle.UnpicklingError):
                    reading = "blocked"  # a broken checkpoint: building the executor says what is wrong
            self.env.stale_marks = reading
        gated = bool(getattr(cls, "gated", False))
        name = self.gate.name
        if name == "auto":
            name = "warm_static" if gated else "none"
        if name == "none":
            if gated:
                raise ConfigError(
                    f"executor={self.executor.name} needs a gate: gate={'|'.join(gate_presets())}"
                )
        elif not gated:
            raise ConfigError(
                f"gate={name} needs a gated executor (executor=hybrid); executor={self.executor.name} has no gate"
            )
        elif name not in gate_presets():
            raise ConfigError(f"unknown gate {name!r}: use {', '.join(gate_presets())} or none")
        elif self.gate.name == "auto":
            # every field the preset sets (init, online, features, prior), except the ones the
            # command line gave (those differ from the base default)
            preset, base = GATES.config(name)(), GateConfig()
            for f in fields(GateConfig):
                mine, theirs = getattr(self.gate, f.name), getattr(preset, f.name)
                if f.name != "name" and mine == getattr(base, f.name) and theirs != mine:
                    setattr(self.gate, f.name, theirs)
        self.gate.name = name
