"""Build the allocator (a GoalProvider) and the executor of a run from their typed configs.

An option config is a dataclass whose `name` is the registry key; the class is looked up in the
registry and built as `cls.from_config(option, **context)` when the class defines that classmethod,
else as `cls(**fields_of_option_except_name, **context_it_accepts)`. The context a constructor may
ask for by parameter name: `seed` (int, the run's seed), `device` (torch.device), `env` (the
EnvConfig) and, for allocators, `reassign_every` (EnvConfig.reassign_every, Delta_as).
"""

from __future__ import annotations

import inspect
from dataclasses import fields, is_dataclass
from typing import Any

import vorl_trl.execution  # noqa: F401 - its modules register their executors
from vorl_trl.allocation import ALLOCATORS
from vorl_trl.env.goals import GoalProvider, NearestFrontierGoals
from vorl_trl.errors import ConfigError
from vorl_trl.planning.executor import EXECUTORS, Executor


def executor_registry() -> dict[str, type[Executor]]:
    """name -> Executor class (the executors of `vorl_trl.planning` and `vorl_trl.execution`)."""
    return dict(EXECUTORS)


def allocator_registry() -> dict[str, type[GoalProvider]]:
    """name -> GoalProvider class: `nearest` plus `vorl_trl.allocation.ALLOCATORS`."""
    return {"nearest": NearestFrontierGoals, **ALLOCATORS}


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
