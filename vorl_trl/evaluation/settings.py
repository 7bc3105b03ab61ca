"""The settings of an experiment preset (`+experiment=NAME`): the product of its axes, the
selection, the checks of its fields, the world scale, and the run dir's file names. Torch-free:
`vorl-eval` checks a preset before it imports the evaluation code (`experiment.py` runs them)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.config import EvalConfig, ExperimentConfig

PLOT_KINDS = ("bars", "curves", "coverage")
EXPERIMENT_FILE = "experiment.json"
PARTIAL_RESULTS = "results.partial.csv"
SETTINGS_DIR = "settings"


@dataclass
class SettingSpec:
    """One setting of an experiment: a level of every axis."""

    labels: dict[str, str] = field(default_factory=dict)  # axis -> level label
    values: dict[str, float | None] = field(default_factory=dict)  # axis -> level value
    paper: dict[str, str] = field(default_factory=dict)  # reference CSV column -> value
    overrides: list[str] = field(default_factory=list)  # Hydra overrides, axis order
    assets: list[dict[str, Any]] = field(default_factory=list)  # files loaded (preflight)

    def describe(self) -> str:
        return ", ".join(f"{axis}={label}" for axis, label in self.labels.items())

    def where(self, err: BaseException) -> str:
        """`err`'s message prefixed with the setting (when there are axes)."""
        return f"{self.describe()}: {err}" if self.labels else str(err)


def expand(exp: ExperimentConfig) -> list[SettingSpec]:
    """The product of the axes, in axis order (the last axis varies fastest), restricted to
    `exp.select`; one empty spec when there are no axes."""
    axes = [(axis.name, axis.levels) for axis in exp.axes]
    specs = []
    for combo in itertools.product(*(levels for _, levels in axes)):
        spec = SettingSpec()
        for (axis, _), level in zip(axes, combo, strict=True):
            spec.labels[axis] = level.label
            spec.values[axis] = level.value
            spec.paper.update({str(k): str(v) for k, v in level.paper.items()})
            spec.overrides.extend(level.overrides)
        specs.append(spec)
    keep = selection(exp)
    return [s for s in specs if all(s.labels[a] in labels for a, labels in keep.items())]


def selection(exp: ExperimentConfig) -> dict[str, set[str]]:
    """axis -> the levels `exp.select` keeps on it (axes without a selected level are absent);
    ConfigError for an entry that names no level."""
    keep: dict[str, set[str]] = {}
    for entry in exp.select:
        axis_name, _, label = entry.partition("=")
        found = False
        for axis in exp.axes:
            labels = [lv.label for lv in axis.levels]
            if (label and axis.name == axis_name and label in labels) or entry in labels:
                keep.setdefault(axis.name, set()).add(
                    label if label and axis.name == axis_name else entry
                )
                found = True
        if not found:
            every = "; ".join(
                f"{a.name}: {', '.join(lv.label for lv in a.levels)}" for a in exp.axes
            )
            raise ConfigError(f"experiment.select: {entry!r} is no level of an axis ({every})")
    return keep


def check_experiment(exp: ExperimentConfig) -> None:
    """ConfigError (one line) on a field of the experiment that cannot work."""
    from vorl_trl.evaluation.tables import METRICS, load_reference

    if not exp.scale > 0:
        raise ConfigError(f"experiment.scale must be > 0, got {exp.scale}")
    axes = {axis.name: axis.levels for axis in exp.axes}
    if len(axes) != len(exp.axes):
        raise ConfigError(f"experiment axes repeat a name: {[a.name for a in exp.axes]}")
    for axis, levels in axes.items():
        if not levels:
            raise ConfigError(f"experiment axis {axis!r} has no levels")
        labels = [lv.label for lv in levels]
        if len(set(labels)) != len(labels):
            raise ConfigError(f"experiment axis {axis!r} repeats a label: {labels}")
    selection(exp)
    if exp.spread not in ("std", "ci95"):
        raise ConfigError(f"experiment.spread must be std or ci95, got {exp.spread!r}")
    unknown = [m for m in exp.metrics if m not in METRICS]
    for plot in exp.plots:
        unknown += [m for m in plot.metrics if m not in METRICS]
        if plot.kind not in PLOT_KINDS:
            raise ConfigError(
                f"plot {plot.name!r}: kind must be one of {PLOT_KINDS}, got {plot.kind!r}"
            )
        if plot.band not in ("ci95", "std"):
            raise ConfigError(f"plot {plot.name!r}: band must be ci95 or std, got {plot.band!r}")
        for role in ("x", "series", "facet"):
            axis = getattr(plot, role)
            if axis is not None and axis not in axes:
                raise ConfigError(
                    f"plot {plot.name!r}: {role}={axis!r} is not an axis; axes: {', '.join(axes)}"
                )
        if plot.kind == "curves":
            if plot.x is None:
                raise ConfigError(
                    f"plot {plot.name!r}: a curves plot needs x (an axis with values)"
                )
            if any(lv.value is None for lv in axes[plot.x]):
                raise ConfigError(
                    f"plot {plot.name!r}: every level of axis {plot.x!r} needs a value"
                )
    if unknown:
        raise ConfigError(f"unknown metric {unknown[0]!r}; metrics: {', '.join(METRICS)}")
    if exp.reference is not None:
        reference = load_reference(exp.reference)  # ConfigError when missing
        columns = set(reference[0]) if reference else set()
        for spec in expand(exp):
            missing = sorted(set(spec.paper) - columns)
            if missing:
                raise ConfigError(
                    f"{spec.describe()}: paper key {missing[0]!r} is not a column of {exp.reference}"
                )


def apply_scale(cfg: EvalConfig, scale: float) -> EvalConfig:
    """Shrink (or grow) the world of `cfg` in place: map sides x scale (at least 8), dynamic
    obstacles x scale^2 rounded up (the same density per cell); robots and T_max rule unchanged
    (T_max follows the new size unless env.max_steps is set)."""
    if scale == 1.0:
        return cfg
    env = cfg.env
    for name in ("size", "height", "width"):
        value = getattr(env, name)
        if value is not None:
            setattr(env, name, max(8, round(value * scale)))
    if env.dynamic_obstacles > 0:
        env.dynamic_obstacles = max(1, math.ceil(env.dynamic_obstacles * scale * scale - 1e-9))
    return cfg

