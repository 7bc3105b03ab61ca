"""`vorl-pretrain-gate`: fit the warm-start gate on self-supervised rollouts (conf/pretrain_gate.yaml).

    vorl-pretrain-gate                                  # writes gate_warm.pt in the run dir
    vorl-pretrain-gate worlds=2 batches=1 env=tiny      # a quick try
    vorl-pretrain-gate allocator=coupled                # goals from another allocator
"""

from __future__ import annotations

import json
import logging
import os
import sys
from dataclasses import replace
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from vorl_trl.cli import rundir
from vorl_trl.cli.config import (
    CONF_PATH,
    check_loadable,
    check_option,
    handle_help,
    handle_version,
    precheck,
    register_configs,
    typed_config,
)
from vorl_trl.errors import ConfigError
from vorl_trl.execution.config import HybridExecutorConfig
from vorl_trl.memory import keep_freed_memory
from vorl_trl.training.config import PretrainGateConfig

PROG = "vorl-pretrain-gate"
log = logging.getLogger("vorl_trl.cli.pretrain_gate")  # stdout and the job's .log (cli.config.JOB_LOGGING)
register_configs()
ConfigStore.instance().store(name="pretrain_gate_schema", node=PretrainGateConfig)


@hydra.main(config_path=CONF_PATH, config_name="pretrain_gate", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    typed = _typed(cfg)
    _threads()
    from vorl_trl.evaluation.components import build_allocator
    from vorl_trl.execution.base import RandomExecutor
    from vorl_trl.execution.hybrid import HybridExecutor
    from vorl_trl.training.gate_pretrain import NotEnoughPairs, pretrain_gate

    gate = replace(typed.gate, init="cold", online=False, weights=[], bias=None)
    context = {"seed": typed.seed, "env": typed.env, "reassign_every": typed.env.reassign_every}

    def make_provider():
        return build_allocator(typed.allocator, context)

    def make_executor():
        # the gate-fitting rollouts wait at a dead-end (no_path stay), as the shipped gates were fitted
        if typed.reactive == "random":
            option = HybridExecutorConfig(no_path="stay")
            return HybridExecutor(option, gate, RandomExecutor(typed.seed), typed.seed)
        option = HybridExecutorConfig(no_path="stay", checkpoint=typed.checkpoint)
        return HybridExecutor.from_config(option, gate, typed.seed, typed.device)

    typed.output = str(out_dir / Path(typed.output).name) if not Path(typed.output).is_absolute() else typed.output
    parent = Path(typed.output).parent
    if not (parent.is_dir() and os.access(parent, os.W_OK)):  # known now, not after the rollouts
        _fail(f"output={typed.output}: its folder {parent} is not a writable directory")
    try:
        summary = pretrain_gate(typed, make_provider, make_executor)
    except (NotEnoughPairs, ValueError) as err:  # too little data; a fit that is not finite
        print(f"{PROG}: error: {str(err).splitlines()[0]}; nothing written to {typed.output}",
              file=sys.stderr)  # fmt: skip
        sys.exit(1)
    (out_dir / "metrics.json").write_text(json.dumps(summary, indent=2, default=str))
    log.info(f"vorl-pretrain-gate: {summary['pairs']} pairs ({summary['positives']} positive), "
          f"BCE {summary['loss_before']:.4f} -> {summary['loss_after']:.4f}, "
          f"{summary['wall_s']}s -> {typed.output}")


def _fail(message: str) -> None:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    sys.exit(2)


def _typed(cfg: DictConfig) -> PretrainGateConfig:
    try:
        return typed_config(cfg).validate()
    except ConfigError as err:
        _fail(str(err))


def _validate(cfg: DictConfig, _overrides: list[str]) -> None:
    """Every field before the run dir exists: the typed config, the allocator built, the
    reactive policy `checkpoint=` read (finite, of its network's shapes), an absolute
    `output=`'s folder writable."""
    typed: PretrainGateConfig = typed_config(cfg).validate()
    check_option("allocator", typed.allocator)
    _threads()  # the config is valid: now torch and the allocator
    from vorl_trl.evaluation.components import build_allocator

    context = {"seed": typed.seed, "env": typed.env, "reassign_every": typed.env.reassign_every}
    check_loadable(f"allocator={getattr(typed.allocator, 'name', typed.allocator)}",
                   lambda: build_allocator(typed.allocator, context))  # fmt: skip
    if typed.reactive == "rl":
        from vorl_trl.execution.policy import load_policy

        check_loadable(f"checkpoint={typed.checkpoint}", lambda: load_policy(typed.checkpoint))
    elif typed.checkpoint is not None:
        raise ConfigError(f"checkpoint={typed.checkpoint} is for reactive=rl, not reactive={typed.reactive}")
    output = Path(typed.output)
    if output.is_absolute() and not (output.parent.is_dir() and os.access(output.parent, os.W_OK)):
        raise ConfigError(f"output={typed.output}: its folder {output.parent} is not a writable directory")
    if output.is_dir():
        raise ConfigError(f"output={typed.output} is a directory")


def _claim(argv: list[str]) -> list[str]:
    if rundir.no_run(argv):
        return argv
    return rundir.claim_pinned(CONF_PATH, "pretrain_gate", argv, (), True, "")


def kept(run_dir: Path | None) -> str | None:
    return None  # the gate is written at the end only: nothing of an interrupted run is kept


def _threads() -> None:
    """One torch thread (`env.threads.evaluation_threads`), before the first torch op; torch is
    imported only once the command line is known to be valid."""
    from vorl_trl.env.threads import evaluation_threads

    evaluation_threads()


def main() -> None:
    keep_freed_memory()
    argv = sys.argv[1:]
    handle_version(PROG, argv)
    handle_help("pretrain_gate", argv)

    def body() -> None:
        message = precheck(CONF_PATH, "pretrain_gate", argv, _validate)
        if message:
            _fail(message)
        rundir.run_claimed(_fail, _claim, _run)

    rundir.run_interruptible(PROG, body, lambda: kept(rundir.claimed()))


if __name__ == "__main__":
    main()
