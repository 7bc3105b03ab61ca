"""Typed configuration of one evaluation run (the `vorl-eval` command).

These dataclasses are the schemas of the Hydra config (registered in `vorl_trl.cli.config`), but
nothing here imports Hydra: the CLI turns its DictConfig into an `EvalConfig` with
`OmegaConf.to_object` and the evaluation code only ever sees these objects.

An option of the `executor` or `allocator` group is any dataclass with a `name` field whose
default is its registry key (`EXECUTORS` of `vorl_trl.planning.executor`, `ALLOCATORS` of
`vorl_trl.allocation`); its other fields are passed to the class's constructor as keyword
arguments (see `vorl_trl.evaluation.components`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vorl_trl.env.config import ConfigError, EnvConfig, resolve_device

# SPEC section 6: evaluation seeds start at 10 000, disjoint from training and gate fitting.
EVAL_SEED = 10_000


@dataclass
class RandomExecutorConfig:
    """`executor=random`: uniform over the feasible actions S_{i,t}."""

    name: str = "random"


@dataclass
class NearestAllocatorConfig:
    """`allocator=nearest`: `vorl_trl.env.NearestFrontierGoals` (Manhattan-nearest frontier)."""

    name: str = "nearest"


@dataclass
class EvalConfig:
    """One setting: `runs` worlds of `env` rolled out as one batch with `allocator` + `executor`.

    World k of the setting is world k of `World(env, batch_size=runs, seed=seed)`, so two methods
    evaluated with the same `seed` see the same worlds, starts and obstacle draws (SPEC 6).
    `record` episodes (the first ones) are saved as SPEC 7 records.
    """

    runs: int = 100
    seed: int = EVAL_SEED
    record: int = 0
    device: str = "cpu"
    progress: bool = True
    env: EnvConfig = field(default_factory=EnvConfig)
    executor: Any = field(default_factory=RandomExecutorConfig)
    allocator: Any = field(default_factory=NearestAllocatorConfig)

    def validate(self) -> EvalConfig:
        """Raise ConfigError (one line: what and why) on the first invalid field; returns self."""
        if self.runs < 1:
            raise ConfigError(f"runs must be at least 1, got {self.runs}")
        if self.record < 0:
            raise ConfigError(f"record must be >= 0, got {self.record}")
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0, got {self.seed}")
        self.env.validate()
        resolve_device(self.device)
        for group in ("executor", "allocator"):
            option = getattr(self, group)
            if not isinstance(getattr(option, "name", None), str) or not option.name:
                raise ConfigError(f"{group} config {option!r} has no `name` (its registry key)")
        return self
