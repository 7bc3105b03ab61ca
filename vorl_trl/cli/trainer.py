"""What the training commands (`vorl-train`, `vorl-train-dhc`) share: the one-line failure,
and `main`: every job's config typed and checked before any work, the run dir pinned and
claimed (a resumed run defaults to its checkpoint's own run dir; a dir holding a checkpoint is
refused unless resume= or overwrite=true), then Hydra's main holding the dir's lock."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from vorl_trl.cli import rundir
from vorl_trl.cli.config import CONF_PATH, handle_help, handle_version, precheck
from vorl_trl.errors import ConfigError
from vorl_trl.memory import keep_freed_memory
from vorl_trl.resume import append_history

# what the run dir of an earlier training run holds
EARLIER = ("checkpoints/last.pt", "metrics.json")
HINT = "give resume={dir} to continue it or overwrite=true to start afresh"


def fail(prog: str, message: str) -> NoReturn:
    """`<prog>: error: <message>` on stderr, exit code 2 (bad input)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    sys.exit(2)


_sitting: dict = {}  # what the last `typed_of` found: the resume's changes (rundir.HISTORY)


def sitting(changes: dict, allow: list[str], resumed_from: str | None) -> None:
    """Called by a command's `typed_of`: the fields this sitting changes from the resumed run
    (`vorl_trl.resume.resume_changes`), for the run's history.jsonl."""
    _sitting.clear()
    _sitting.update(changes=changes, allow=list(allow), resumed_from=resumed_from)


def start_job(prog: str, cfg: DictConfig, typed_of: Callable[[DictConfig], object]) -> tuple:
    """In the `hydra.main` of a job: (its typed config, its run dir), the resolved config
    written to <run dir>/config.yaml and the sitting appended to its history.jsonl; a
    ConfigError fails with one line (exit 2)."""
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        typed = typed_of(cfg)
    except ConfigError as err:
        fail(prog, str(err))
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    append_history(out_dir, prog, list(HydraConfig.get().overrides.task),
                   _sitting.get("changes", {}), _sitting.get("allow", ()),
                   _sitting.get("resumed_from"))  # fmt: skip
    return typed, out_dir


def claim_dir(config_name: str, argv: list[str], typed) -> list[str]:
    """The command line with its run (or sweep) dir pinned and claimed (`vorl_trl.cli.rundir`);
    `typed`: the first job's checked config (None: nothing to claim)."""
    if typed is None or rundir.no_run(argv):
        return argv
    if (
        typed.resume is not None
        and not rundir.is_multirun(argv)
        and rundir.override_value(argv, "hydra.run.dir") is None
    ):
        ckpt = Path(typed.resume)
        if ckpt.parent.name == "checkpoints":
            argv = [*argv, f"hydra.run.dir={ckpt.parent.parent}"]
    allow = typed.overwrite or typed.resume is not None
    return rundir.claim_pinned(CONF_PATH, config_name, argv, EARLIER, allow, HINT)


def main(prog: str, config_name: str, typed_of: Callable[[DictConfig], object], run: Callable[[], None]) -> None:
    """A training command's main: `--version`; each job's composed config through `typed_of`
    (its ConfigError: one line, exit 2); the run dir claimed; `run()` (the `hydra.main`)."""
    argv = sys.argv[1:]
    handle_version(prog, argv)
    handle_help(config_name, argv)
    keep_freed_memory()
    checked: list = []

    def body() -> None:
        message = precheck(CONF_PATH, config_name, argv, lambda cfg, _: checked.append(typed_of(cfg)))
        if message:
            fail(prog, message)
        rundir.run_claimed(
            lambda message: fail(prog, message),
            lambda argv: claim_dir(config_name, argv, checked[0] if checked else None),
            run,
        )

    rundir.run_interruptible(prog, body, lambda: kept(rundir.claimed()))


def kept(run_dir: Path | None) -> str | None:
    """What an interrupted training run left: its last checkpoint, if any."""
    if run_dir is None:
        return None
    ckpt = run_dir / "checkpoints" / "last.pt"
    if ckpt.is_file():
        return f"the last checkpoint kept in {ckpt} (resume={run_dir} continues)"
    return None
