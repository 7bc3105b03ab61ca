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

import hydra  # noqa: E402
from hydra.core.config_store import ConfigStore  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from vorl_trl import __version__  # noqa: E402
from vorl_trl.cli import trainer  # noqa: E402
from vorl_trl.cli.config import CONF_PATH, register_configs, typed_config  # noqa: E402
from vorl_trl.errors import ConfigError  # noqa: E402
from vorl_trl.training.config import resume_checkpoint  # noqa: E402
from vorl_trl.training.dqn_config import DqnTrainConfig  # noqa: E402

PROG = "vorl-train-dhc"
log = logging.getLogger("vorl_trl.cli.train_dhc")

register_configs()
ConfigStore.instance().store(name="dqn_train_schema", node=DqnTrainConfig)


def _fail(message: str) -> None:
    trainer.fail(PROG, message)


def _typed(cfg: DictConfig) -> DqnTrainConfig:
    from dataclasses import asdict

    from vorl_trl.resume import check_allow, resume_changes

    typed = typed_config(cfg)
    typed.validate()
    check_allow(typed.resume_allow, asdict(typed), typed.resume)
    changes = {}
    if typed.resume is not None:
        typed.resume = str(resume_checkpoint(typed.resume))
        from vorl_trl.execution.dhc import DhcNet
        from vorl_trl.integrity import check_tensors
        from vorl_trl.training.dqn import load_checkpoint

        try:
            ckpt = load_checkpoint(typed.resume)
            if ckpt["net_config"] == asdict(typed.net):
                check_tensors(typed.resume, "policy", ckpt["policy"], DhcNet(typed.net).state_dict())
        except (OSError, ValueError, KeyError, RuntimeError) as err:
            raise ConfigError(f"resume={typed.resume}: {str(err).splitlines()[0]}") from None
        if ckpt["net_config"] != asdict(typed.net):
            raise ConfigError(f"resume={typed.resume}: the checkpoint's net {ckpt['net_config']} is not net={asdict(typed.net)}")
        saved = ckpt.get("config")
        if not isinstance(saved, dict) or not saved:
            raise ConfigError(f"resume={typed.resume}: the checkpoint holds no config to compare this run's with")
        changes = resume_changes(typed.resume, saved, asdict(typed), DqnTrainConfig.RESUME_MAY_CHANGE,
                                 typed.resume_allow)  # fmt: skip
    trainer.sitting(changes, typed.resume_allow, typed.resume)
    return typed


@hydra.main(config_path=CONF_PATH, config_name="train_dhc", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    from vorl_trl.training.dqn import train

    typed, out_dir = trainer.start_job(PROG, cfg, _typed)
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


def main() -> None:
    trainer.main(PROG, "train_dhc", _typed, _run)


if __name__ == "__main__":
    main()
