"""One registry per kind of swappable part (allocator, executor, gate, policy, env preset).

An option is a config dataclass; its `name` (a field default, or a ClassVar for a preset
without a `name` field) is its registry key, written there and nowhere else in Python: the
`conf/<group>/<name>.yaml` file selects it, and the Hydra schema `<group>/<name>_schema` is
generated from the registry (`vorl_trl.cli.config.register_configs`). An option that stands for
a class names it (BenchMARL's `associated_class()`); presets of values (gate, env) have none.
Each value is written once: the dataclass default, or in the YAML where the option's YAML
deliberately differs from it (the test `tests/test_registry.py` checks that nothing is both).

Imports nothing of the package: every layer can hold a registry, and the layers above look
options up once the modules that register them are imported.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import fields, is_dataclass
from typing import Any

from vorl_trl.errors import ConfigError


def load_class(path: str) -> type:
    """The class at `path` ("package.module.Class"), imported when asked: a config dataclass
    names the class it stands for this way, so the config modules load without the heavy
    modules of the implementations (torch, numba) and without importing them back."""
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def option_name(config: Any) -> str:
    """The registry key of a config dataclass (class or instance): its `name`."""
    name = getattr(config, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{getattr(config, '__name__', config)!r} has no `name` (its registry key)")
    return name


class Registry:
    """name -> config dataclass of one kind (`group`, the Hydra config group)."""

    def __init__(self, group: str):
        self.group = group
        self._configs: dict[str, type] = {}

    def register(self, config: type) -> type:
        """Class decorator on a config dataclass: registered under its `name`."""
        if not is_dataclass(config):
            raise TypeError(f"{config.__name__}: a {self.group} option must be a dataclass")
        name = option_name(config)
        if name in self._configs and self._configs[name] is not config:
            raise ValueError(f"{self.group}={name} is registered twice "
                             f"({self._configs[name].__name__}, {config.__name__})")  # fmt: skip
        self._configs[name] = config
        return config

    def names(self) -> list[str]:
        return sorted(self._configs)

    def items(self) -> list[tuple[str, type]]:
        return sorted(self._configs.items())

    def __contains__(self, name: object) -> bool:
        return name in self._configs

    def config(self, name: str) -> type:
        """The config dataclass of option `name`; ConfigError listing the registered ones."""
        if name not in self._configs:
            raise ConfigError(f"{self.group}={name!r} is not registered; registered: "
                              f"{', '.join(self.names())}")  # fmt: skip
        return self._configs[name]

    def cls(self, name: str) -> type:
        """The class option `name` stands for (its config's `associated_class()`)."""
        return self.config(name).associated_class()

    def config_of(self, cls: type) -> type:
        """The config dataclass whose `associated_class()` is `cls` (a class built without its
        config takes that config's defaults)."""
        for _, config in self.items():
            if getattr(config, "associated_class", lambda: None)() is cls:
                return config
        raise ValueError(f"{cls.__name__} is no registered {self.group}")

    def classes(self) -> dict[str, type]:
        """name -> class, for every option that names one."""
        return {n: c.associated_class() for n, c in self.items() if hasattr(c, "associated_class")}

    def build(self, option: Any, **context: Any) -> Any:
        """An instance of the class `option` names: `cls.from_config(option, **context)` when the
        class defines it, else `cls(**option's fields except name, **the context it accepts)`."""
        if not is_dataclass(option) or isinstance(option, type):
            raise ConfigError(f"{self.group} config must be a dataclass, got {type(option).__name__}")
        cls = self.cls(option_name(option))
        from_config = getattr(cls, "from_config", None)
        if callable(from_config):
            return from_config(option, **context)
        kwargs = {f.name: getattr(option, f.name) for f in fields(option) if f.name != "name"}
        params = inspect.signature(cls).parameters
        takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
        unknown = sorted(k for k in kwargs if k not in params and not takes_any)
        if unknown:
            raise ConfigError(f"{self.group}.{unknown[0]} is not a parameter of {cls.__name__}")
        kwargs.update({k: v for k, v in context.items() if k in params and k not in kwargs})
        return cls(**kwargs)
