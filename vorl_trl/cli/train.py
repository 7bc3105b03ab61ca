"""`vorl-train`: PPO for the reactive policy (conf/train.yaml); files go to the Hydra run dir.

    vorl-train          # docs/spec.md section 5's training distribution, 64x64 / 64 robots
    vorl-train env.size=16 env.robots=4 env.dynamic_obstacles=2 \\
        collector.total_frames=4096 collector.frames_per_batch=1024 hydra.run.dir=DIR
    vorl-train resume=DIR/checkpoints/last.pt collector.total_frames=8192 hydra.run.dir=DIR

Frames are agent-frames (robot-steps). The run dir gets checkpoints/last.pt, metrics.json,
config.yaml (resolved) and TensorBoard events under tb/. Bad input fails before any work with
one line `vorl-train: error: ...` on stderr and exit code 2 (a missing, corrupt or mismatched
`resume=` checkpoint included). A run dir that holds a checkpoint is refused unless `resume=`
(a checkpoint, or its run dir: the run continues there) or `overwrite=true`. SIGTERM / Ctrl-C
write a checkpoint after the iteration in progress (at once while it collects) and exit 143 /
130; a non-finite loss or gradient stops the run (exit 1) with the last good checkpoint kept.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import asdict

from vorl_trl.cli import early_threads, running_command  # noqa: E402  (sets no thread state itself)

if running_command() == "vorl-train":  # the command, not an import
    early_threads(sys.argv[1:])

import hydra  # noqa: E402
from hydra.core.config_store import ConfigStore  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from vorl_trl import __version__  # noqa: E402
from vorl_trl.cli import trainer  # noqa: E402
from vorl_trl.cli.config import CONF_PATH, check_option, register_configs, typed_config  # noqa: E402
from vorl_trl.resume import check_allow  # noqa: E402
from vorl_trl.training.config import (  # noqa: E402
    TrainConfig,
    check_init_weights,
    check_resume,
    check_resume_config,
    resume_checkpoint,
)

PROG = "vorl-train"
log = logging.getLogger("vorl_trl.cli.train")  # stdout and the job's .log (cli.config.JOB_LOGGING)


def register_train_configs() -> None:
    """The evaluator's schemas (env, allocator, ...) plus the training ones."""
    register_configs()
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)


register_train_configs()


def _fail(message: str) -> None:
    trainer.fail(PROG, message)


@hydra.main(config_path=CONF_PATH, config_name="train", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    from vorl_trl.training.ppo import (  # torchrl import after the config is known good
        TrainingDiverged,
        train,
    )

    typed, out_dir = trainer.start_job(PROG, cfg, _typed)
    try:
        summary = train(typed, out_dir)
    except TrainingDiverged as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        sys.exit(1)
    last = summary.get("last", {})
    log.info(
        f"{PROG} {__version__}: frames={summary['frames']} "
        f"reward={last.get('train/reward', float('nan')):.4f} "
        f"eval_sr={summary.get('last_eval', {}).get('eval/success_rate', float('nan')):.3f} "
        f"wall={summary.get('wall_s_this_sitting', 0.0):.1f}s -> {out_dir}"
    )
    if summary.get("interrupted"):
        ckpt = out_dir / "checkpoints" / "last.pt"
        print(f"{PROG}: {summary['interrupted']} at frames={summary['frames']}: checkpoint "
              f"{ckpt}; resume={out_dir} continues", file=sys.stderr)  # fmt: skip
        sys.exit(128 + summary["signal"])


def _typed(cfg: DictConfig) -> TrainConfig:
    """The typed, validated config (the resume checkpoint read and checked); ConfigError."""
    typed = typed_config(cfg)
    typed.validate()
    check_option("allocator", typed.allocator)
    check_init_weights(typed)
    check_allow(typed.resume_allow, asdict(typed), typed.resume)
    changes = {}
    if typed.resume is not None:
        ckpt = check_resume(typed)
        typed.resume = str(resume_checkpoint(typed.resume))
        changes = check_resume_config(typed, ckpt)
    trainer.sitting(changes, typed.resume_allow, typed.resume)
    return typed


def main() -> None:
    trainer.main(PROG, "train", _typed, _run)


if __name__ == "__main__":
    main()
