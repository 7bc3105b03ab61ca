"""Build the allocator (a GoalProvider) and the executor of a run from their typed configs.

An option config is a dataclass whose `name` is the registry key; the class is looked up in the
registry and built as `cls.from_config(option, **context)` when the class defines that classmethod,
else as `cls(**fields_of_option_except_name, **context_it_accepts)`. The context a constructor may
ask for by parameter name: `seed` (int, the run's seed), `device` (torch.device), `env` (the
EnvConfig) and, for allocators, `reassign_every` (EnvConfig.reassign_every, Delta_as).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
from dataclasses import fields, is_dataclass
from typing import Any

from vorl_trl.env.config import ConfigError
from vorl_trl.env.goals import GoalProvider, NearestFrontierGoals
from vorl_trl.execution.base import EXECUTORS, Executor


def _optional_module(name: str) -> Any:
    """Import a package of the project that may not exist yet (None when it does not)."""
    return importlib.import_module(name) if importlib.util.find_spec(name) is not None else None


def executor_registry() -> dict[str, type[Executor]]:
    """name -> Executor class; importing `vorl_trl.execution` lets its executors register."""
    _optional_module("vorl_trl.execution")
    return dict(EXECUTORS)


def allocator_registry() -> dict[str, type[GoalProvider]]:
    """name -> GoalProvider class: `nearest` plus `vorl_trl.allocation.ALLOCATORS`."""
    registry: dict[str, type[GoalProvider]] = {"nearest": NearestFrontierGoals}
    module = _optional_module("vorl_trl.allocation")
    registry.update(getattr(module, "ALLOCATORS", {}))
    return registry


def build(group: str, option: Any, registry: dict[str, type], context: dict[str, Any]) -> Any:
    """Instantiate registry[option.name] from the option dataclass and the context."""
    if not is_dataclass(option):
        raise ConfigError(f"{group} config must be a dataclass, got {type(option).__name__}")
    cls = registry.get(option.name)
    if cls is None:
        raise ConfigError(
            f"{group}={option.name!r} has a config but no registered class; registered: {sorted(registry)}"
        )
    from_config = getattr(cls, "from_config", None)
    if callable(from_config):
        return from_config(option, **context)
    kwargs = {f.name: getattr(option, f.name) for f in fields(option) if f.name != "name"}
    params = inspect.signature(cls).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    unknown = sorted(k for k in kwargs if k not in params and not takes_any)
    if unknown:
        raise ConfigError(f"{group}.{unknown[0]} is not a parameter of {cls.__name__}")
    for key, value in context.items():
        if key in params and key not in kwargs:
            kwargs[key] = value
    return cls(**kwargs)


def build_executor(option: Any, context: dict[str, Any]) -> Executor:
    return build("executor", option, executor_registry(), context)


def build_allocator(option: Any, context: dict[str, Any]) -> GoalProvider:
    return build("allocator", option, allocator_registry(), context)
