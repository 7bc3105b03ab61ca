"""Opt-in wall-clock sections, for the benchmarks' split of a step's time.

`@timed("bfs")` on a function adds its wall seconds to section "bfs" of the active `Stopwatch`
(a nested timed call counts once, inside the outer one); without an active stopwatch the
wrapper only reads one module global. Functions say themselves that they are timed: nothing
is patched from outside. Imports nothing of the package.
"""

from __future__ import annotations

import functools
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_active: Stopwatch | None = None


class Stopwatch:
    """`with Stopwatch() as watch: ...` -> watch.seconds[section], the time spent in the
    functions timed as `section` while it was active."""

    def __init__(self) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)
        self._depth = 0
        self._outer: Stopwatch | None = None

    def __enter__(self) -> Stopwatch:
        global _active
        self._outer, _active = _active, self
        return self

    def __exit__(self, *exc: object) -> None:
        global _active
        _active = self._outer


def timed(section: str) -> Callable[[F], F]:
    """Decorator: the function's calls count in `section` of the active Stopwatch."""

    def decorate(fn: F) -> F:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            watch = _active
            if watch is None or watch._depth:
                return fn(*args, **kwargs)
            watch._depth += 1
            tic = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                watch._depth -= 1
                watch.seconds[section] += time.perf_counter() - tic

        return wrapper  # type: ignore[return-value]

    return decorate
