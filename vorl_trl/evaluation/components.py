"""Build the allocator (a GoalProvider) and the executor of a run from their typed configs.

An option config is a dataclass registered in `ALLOCATORS` or `EXECUTORS` (`vorl_trl.registry`):
the class it names is built as `cls.from_config(option, **context)` when the class defines that
classmethod, else as `cls(**fields_of_option_except_name, **context_it_accepts)`. The context a
constructor may ask for by parameter name: `seed` (int, the run's seed), `device`
(torch.device), `env` (the EnvConfig), `gate` (the GateConfig) and, for allocators,
`reassign_every` (EnvConfig.reassign_every, Delta_as). Importing this module imports every
package that registers an option.
"""

from __future__ import annotations

from typing import Any

import vorl_trl.allocation  # noqa: F401 - registers the frontier allocators
import vorl_trl.execution  # noqa: F401 - registers the executors of the execution layer
from vorl_trl.env.goals import ALLOCATORS, GoalProvider
from vorl_trl.execution.base import EXECUTORS, Executor


def build_executor(option: Any, context: dict[str, Any]) -> Executor:
    return EXECUTORS.build(option, **context)


def build_allocator(option: Any, context: dict[str, Any]) -> GoalProvider:
    return ALLOCATORS.build(option, **context)
