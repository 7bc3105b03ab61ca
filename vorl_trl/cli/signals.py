"""SIGTERM and Ctrl-C in the commands: one line (`<prog>: interrupted (SIGTERM); <what was
kept>`) and exit code 128 + the signal (130, 143), no traceback. No Hydra, no torch here (the
commands without Hydra use it too)."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from typing import NoReturn


class Interrupted(BaseException):
    """SIGTERM or SIGINT (Ctrl-C) arrived while a command ran (a BaseException, like
    KeyboardInterrupt, so that no `except Exception` swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def interrupted_by(err: BaseException | None) -> int | None:
    """The signal behind `err` (itself, or in its cause chain: a numba kernel that a signal
    stopped raises a SystemError caused by the handler's exception); None when none."""
    seen = 0
    while err is not None and seen < 20:
        if isinstance(err, Interrupted):
            return err.signum
        if isinstance(err, KeyboardInterrupt):
            return int(signal.SIGINT)
        err, seen = err.__cause__ or err.__context__, seen + 1
    return None


def _raise_interrupted(signum, frame) -> None:
    raise Interrupted(signum)


def install_signals() -> dict:
    """SIGTERM and SIGINT raise `Interrupted` (the main thread only); the old handlers."""
    import threading

    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, _raise_interrupted)
    return old


def restore_signals(old: dict) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler)


def exit_interrupted(prog: str, signum: int, kept: str | None) -> NoReturn:
    """`<prog>: interrupted (SIGINT); <what was kept>` on stderr, exit 128 + signum."""
    what = kept or "nothing written"
    print(f"{prog}: interrupted ({signal.Signals(signum).name}); {what}", file=sys.stderr)
    sys.exit(128 + signum)


def run_interruptible(prog: str, run: Callable[[], None], kept: Callable[[], str | None]) -> None:
    """`run()` with SIGTERM / Ctrl-C turned into one line and exit 130 / 143 (`kept()`: what
    the interrupted run left, None for nothing)."""
    old = install_signals()
    try:
        run()
    except BaseException as err:  # noqa: BLE001 - only a signal is handled here
        if isinstance(err, SystemExit):
            raise
        signum = interrupted_by(err)
        if signum is None:
            raise
        restore_signals(old)
        old = {}
        exit_interrupted(prog, signum, kept())
    finally:
        restore_signals(old)
