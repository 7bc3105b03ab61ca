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
from vorl_trl.execution.gate import GateConfig

GATE_PRESETS = {  # gate option -> (init, online)
    "cold_static": ("cold", False),
    "warm_static": ("warm", False),
    "cold_adapt": ("cold", True),
    "warm_adapt": ("warm", True),
}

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
    gate: GateConfig = field(default_factory=lambda: GateConfig(name="auto"))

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
        self._resolve_gate()
        return self

    def _resolve_gate(self) -> None:
        """`auto` -> warm_adapt for a gated executor, none otherwise; a gate on an executor
        without one is an invalid combination."""
        from vorl_trl.evaluation.components import executor_registry

        cls = executor_registry().get(self.executor.name)
        gated = bool(getattr(cls, "gated", False))
        name = self.gate.name
        if name == "auto":
            name = "warm_adapt" if gated else "none"
        if name == "none":
            if gated:
                raise ConfigError(f"executor={self.executor.name} needs a gate: gate={'|'.join(GATE_PRESETS)}")
        elif not gated:
            raise ConfigError(
                f"gate={name} needs a gated executor (executor=hybrid); executor={self.executor.name} has no gate"
            )
        elif name not in GATE_PRESETS:
            raise ConfigError(f"unknown gate {name!r}: use {', '.join(GATE_PRESETS)} or none")
        else:
            init, online = GATE_PRESETS[name]
            if self.gate.name == "auto":
                self.gate.init, self.gate.online = init, online
        self.gate.name = name
