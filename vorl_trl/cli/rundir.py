"""The run directory of a CLI command, claimed before any work (the only place that knows
Hydra's run / sweep dir settings besides Hydra itself).

`claim` runs after the config is validated and before `hydra.main` writes anything: it pins the
run dir (a default `outputs/.../${now:...}` is resolved once, so Hydra and this check see the
same folder), makes sure it can be written (one line, not a traceback from deep inside Hydra),
refuses one that holds the results or checkpoints of an earlier run unless the command resumes
it or says `overwrite=true`, and takes a lock: a second process into the same dir fails at once.
The lock is an `flock` on `<dir>/.vorl.lock`, released by the kernel when the process ends, so a
killed run leaves no stale lock behind (the empty file stays).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

from hydra import compose, initialize_config_dir, initialize_config_module
from hydra.core.override_parser.overrides_parser import OverridesParser

from vorl_trl.cli.signals import run_interruptible as _run_interruptible
from vorl_trl.errors import ConfigError

LOCK = ".vorl.lock"


def initialize_conf(conf_dir: str):
    """Hydra's compose context for `conf_dir`: a `pkg://` module (the installed configs,
    `cli.config.CONF_PATH`) or a folder."""
    if conf_dir.startswith("pkg://"):
        return initialize_config_module(config_module=conf_dir[len("pkg://"):], version_base="1.3")
    return initialize_config_dir(config_dir=conf_dir, version_base="1.3")


MIN_FREE_BYTES = 16 << 20  # below this much free space a run would not get its files written

_held: list = []  # lock files this process holds open


def is_multirun(argv: list[str]) -> bool:
    return any(t in ("-m", "--multirun") for t in argv)


def no_run(argv: list[str]) -> bool:
    """True when Hydra will only print something (--cfg, --info, --help, ...), not run."""
    flags = ("--cfg", "-c", "--info", "-i", "--help", "-h", "--hydra-help", "--version",
             "--shell-completion", "-sc", "--package", "-p")  # fmt: skip
    return any(t.split("=", 1)[0] in flags for t in argv)


def override_value(argv: list[str], key: str) -> str | None:
    found = None
    for token in argv:
        if token.startswith(f"{key}="):
            found = token.split("=", 1)[1]
    return found


def pin_dir(conf_dir: str, config_name: str, argv: list[str]) -> tuple[list[str], Path | None]:
    """(argv with the run dir, or the sweep dir with -m, given as a resolved override; that dir),
    the dir None when it cannot be resolved before Hydra runs (then Hydra judges it alone)."""
    key = "hydra.sweep.dir" if is_multirun(argv) else "hydra.run.dir"
    overrides = [t for t in argv if not t.startswith("-")]
    try:
        # the sweep values do not matter for the dir: the first of each is enough to compose
        parsed = OverridesParser.create().parse_overrides(overrides)
        first = []
        for ov in parsed:
            if ov.is_sweep_override():
                first.append(f"{ov.get_key_element()}={next(iter(ov.sweep_string_iterator()))}")
            else:
                first.append(ov.input_line)
        with initialize_conf(conf_dir):
            cfg = compose(config_name, overrides=first, return_hydra_config=True)
            where = str(cfg.hydra.sweep.dir if key == "hydra.sweep.dir" else cfg.hydra.run.dir)
    except Exception:  # noqa: BLE001 - an interpolation only Hydra's job can fill: leave it
        return argv, None
    token = f"{key}={where}"
    out = [t for t in argv if not t.startswith(f"{key}=")]
    return [*out, token], Path(where)


def sweep_jobs(argv: list[str]) -> list[list[str]]:
    """The override lists of a sweep's jobs, in Hydra's BasicSweeper order."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    overrides = [t for t in argv if not t.startswith("-")]
    parsed = [
        ov
        for ov in OverridesParser.create().parse_overrides(overrides)
        if not ov.is_hydra_override()
    ]
    return [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]


def write_jobs(sweep_dir: Path, jobs: list[list[str]]) -> None:
    """jobs.json of a sweep dir: every job's overrides (vorl-report lists the ones that never
    ran)."""
    from vorl_trl.evaluation.aggregate import write_json
    from vorl_trl.evaluation.report import JOBS_FILE

    write_json(sweep_dir / JOBS_FILE, {"jobs": [{"job": str(i), "overrides": o}
                                                for i, o in enumerate(jobs)]})  # fmt: skip


def claim(
    run_dir: Path,
    earlier: Iterable[str] = (),
    allow_earlier: bool = False,
    hint: str = "",
    need_bytes: int = 0,
) -> Path:
    """Create `run_dir` (one line when it cannot be written), take its lock (one line when
    another process holds it), refuse it when it holds one of `earlier` (paths relative to it)
    unless `allow_earlier`, or when its disk has less than `need_bytes` (+16 MiB) free.
    ConfigError on each; returns the dir."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        handle = open(run_dir / LOCK, "a+")  # noqa: SIM115 - held until the process ends
    except OSError as err:
        why = err.strerror or type(err).__name__
        raise ConfigError(f"run dir {run_dir} cannot be written: {why}") from None
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        pid = handle.read().strip() or "?"
        handle.close()
        raise ConfigError(
            f"run dir {run_dir} is in use by another process (pid {pid} holds {LOCK}); "
            "wait for it or choose another hydra.run.dir"
        ) from None
    found = [name for name in earlier if (run_dir / name).exists()]
    try:
        free = shutil.disk_usage(run_dir).free
    except OSError as err:
        free, found = 0, [f"an unreadable disk ({err.strerror})"]
    if found and not allow_earlier:
        handle.close()
        raise ConfigError(
            f"run dir {run_dir} already holds {found[0]} of an earlier run: "
            f"{hint or 'give overwrite=true to replace it'}"
        )
    if free < MIN_FREE_BYTES + need_bytes:
        handle.close()
        raise ConfigError(
            f"run dir {run_dir}: only {free / 2**20:.1f} MiB free on its disk, the run needs "
            f"about {(MIN_FREE_BYTES + need_bytes) / 2**20:.0f} MiB"
        )
    try:
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
    except OSError as err:
        handle.close()
        raise ConfigError(f"run dir {run_dir} cannot be written: {err.strerror}") from None
    _held.append(handle)
    remove_stale_temps(run_dir)
    return run_dir


def release() -> None:
    """Give back every lock this process holds (the kernel does it at exit anyway)."""
    while _held:
        _held.pop().close()


def claim_pinned(
    conf_dir: str,
    config_name: str,
    argv: list[str],
    earlier: Iterable[str],
    allow_earlier: bool,
    hint: str,
    need_bytes: int = 0,
) -> list[str]:
    """`pin_dir` then `claim` the run dir (`hint` may name it as {dir}), or for a sweep (-m) the
    sweep dir, refused when it holds an earlier sweep unless `allow_earlier`, and its
    jobs.json written. The command line to hand to Hydra."""
    argv, where = pin_dir(conf_dir, config_name, argv)
    if where is None:
        return argv
    if is_multirun(argv):
        claim(
            where, ("multirun.yaml",), allow_earlier, "give overwrite=true to run the sweep again"
        )
        write_jobs(where, sweep_jobs(argv))
    else:
        claim(where, earlier, allow_earlier, hint.format(dir=where), need_bytes)
    return argv


def run_claimed(
    fail: Callable[[str], None],
    claim_argv: Callable[[list[str]], list[str]],
    run: Callable[[], None],
) -> None:
    """sys.argv through `claim_argv` (`fail` with its ConfigError), then `run()` (Hydra's main)
    holding the claimed dir's lock, released when it returns or exits. The claimed dir is
    `claimed()` meanwhile (for the line of an interrupted run)."""
    try:
        sys.argv = [sys.argv[0], *claim_argv(sys.argv[1:])]
    except ConfigError as err:
        fail(str(err))
    _claimed[:] = [pinned_dir(sys.argv[1:])]
    try:
        run()
    finally:
        release()


_claimed: list[Path | None] = []  # the dir of the command this process runs


def claimed() -> Path | None:
    """The run (or sweep) dir the running command claimed, None before it did."""
    return _claimed[0] if _claimed else None


def remove_stale_temps(run_dir: Path) -> list[Path]:
    """Temporary files an earlier process left in `run_dir` (and its checkpoints/, settings/)
    when it was killed mid-write: `*.tmp` of the atomic writers. Only for a claimed dir (no
    other process writes there). The files removed."""
    removed = []
    for folder in (run_dir, run_dir / "checkpoints", run_dir / "settings"):
        if not folder.is_dir():
            continue
        for path in folder.glob("*.tmp"):
            try:
                if path.is_file():
                    path.unlink()
                    removed.append(path)
            except OSError:
                pass
    return removed


def pinned_dir(argv: list[str]) -> Path | None:
    """The run (or sweep) dir a pinned command line names."""
    key = "hydra.sweep.dir" if is_multirun(argv) else "hydra.run.dir"
    value = override_value(argv, key)
    return Path(value) if value else None


def run_interruptible(prog: str, run: Callable[[], None], kept: Callable[[], str | None]) -> None:
    """`vorl_trl.cli.signals.run_interruptible` for a command that claims a run dir (`kept()`
    may read `claimed()`)."""
    _claimed.clear()
    _run_interruptible(prog, run, kept)
