"""`vorl-train-dhc`: DHC or PICO by TorchRL DQN (conf/train_dhc.yaml); files go to the run dir.

    vorl-train-dhc                                   # DHC, the published hyperparameters
    vorl-train-dhc algo=pico net.priority=true       # PICO
    vorl-train-dhc resume=DIR max_wall_s=1200        # one more sitting of 20 minutes

The same contract as `vorl-train`: the run dir gets checkpoints/last.pt (weights, target
network, optimizer, scheduler, counters, curriculum stage, config), metrics.json, config.yaml
and TensorBoard events under tb/; bad input fails before any work with one line on stderr
(exit 2); a run dir holding a checkpoint is refused unless resume= or overwrite=true;
SIGTERM / Ctrl-C (or max_wall_s) end the sitting with a checkpoint (exit 143 / 130 / 0).
"""

from __future__ import annotations

import logging
import sys

from vorl_trl.cli import early_threads, running_command

if running_command() == "vorl-train-dhc":
    early_threads(sys.argv[1:])

from pathlib import Path  # noqa: E402

import hydra  # noqa: E402
from hydra.core.config_store import ConfigStore  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402
from omegaconf.errors import OmegaConfBaseException  # noqa: E402

from vorl_trl import __version__  # noqa: E402
from vorl_trl.cli import rundir  # noqa: E402
from vorl_trl.cli.config import (  # noqa: E402
    CONF_PATH,
    explain_config_error,
    handle_version,
    precheck,
    register_configs,
)
from vorl_trl.errors import ConfigError  # noqa: E402
from vorl_trl.training.config import resume_checkpoint  # noqa: E402
from vorl_trl.training.dqn_config import DqnTrainConfig  # noqa: E402

PROG = "vorl-train-dhc"
log = logging.getLogger("vorl_trl.cli.train_dhc")

register_configs()
ConfigStore.instance().store(name="dqn_train_schema", node=DqnTrainConfig)


def _fail(message: str) -> None:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    sys.exit(2)


def _typed(cfg: DictConfig) -> DqnTrainConfig:
    try:
        typed = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ConfigError(explain_config_error(err) or str(err).splitlines()[0]) from None
    typed.validate()
    if typed.resume is not None:
        typed.resume = str(resume_checkpoint(typed.resume))
        from vorl_trl.training.dqn import load_checkpoint

        try:
            ckpt = load_checkpoint(typed.resume)
        except (OSError, ValueError, KeyError, RuntimeError) as err:
            raise ConfigError(f"resume={typed.resume}: {str(err).splitlines()[0]}") from None
        from dataclasses import asdict

        if ckpt["net_config"] != asdict(typed.net):
            raise ConfigError(f"resume={typed.resume}: the checkpoint's net {ckpt['net_config']} is not net={asdict(typed.net)}")
    return typed


@hydra.main(config_path=CONF_PATH, config_name="train_dhc", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    from vorl_trl.training.dqn import train

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        typed = _typed(cfg)
    except ConfigError as err:
        _fail(str(err))
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    summary = train(typed, out_dir)
    last = summary.get("last", {})
    log.info(f"{PROG} {__version__}: algo={typed.algo} frames={summary['frames']} "
             f"updates={summary['updates']} stage={summary['stage']} "
             f"reward={last.get('train/reward', float('nan')):.4f} "
             f"wall={summary.get('wall_s_this_sitting', 0.0):.1f}s stopped={summary['stopped']} -> {out_dir}")  # fmt: skip
    code = {"SIGTERM": 143, "SIGINT": 130}.get(summary["stopped"])
    if code:
        print(f"{PROG}: {summary['stopped']}: checkpoint {out_dir / 'checkpoints' / 'last.pt'}; "
              f"resume={out_dir} continues", file=sys.stderr)  # fmt: skip
        sys.exit(code)


_checked: list[DqnTrainConfig] = []


def _validate(cfg: DictConfig, overrides: list[str]) -> None:
    _checked.append(_typed(cfg))


def claim_dir(argv: list[str]) -> list[str]:
    """Pin and claim the run dir (a resumed run defaults to its checkpoint's run dir)."""
    typed = _checked[0] if _checked else None
    if typed is None or rundir.no_run(argv):
        return argv
    if typed.resume is not None and not rundir.is_multirun(argv) and rundir.override_value(argv, "hydra.run.dir") is None:
        ckpt = Path(typed.resume)
        if ckpt.parent.name == "checkpoints":
            argv = [*argv, f"hydra.run.dir={ckpt.parent.parent}"]
    hint = "give resume={dir} to continue it or overwrite=true to start afresh"
    return rundir.claim_pinned(CONF_PATH, "train_dhc", argv, ("checkpoints/last.pt", "metrics.json"),
                               typed.overwrite or typed.resume is not None, hint)  # fmt: skip


def main() -> None:
    argv = sys.argv[1:]
    handle_version(PROG, argv)
    _checked.clear()
    message = precheck(CONF_PATH, "train_dhc", argv, _validate)
    if message:
        _fail(message)
    rundir.run_claimed(_fail, claim_dir, _run)


if __name__ == "__main__":
    main()
