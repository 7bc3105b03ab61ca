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
from omegaconf import DictConfig, OmegaConf

from vorl_trl.cli import rundir
from vorl_trl.cli.config import (
    CONF_PATH,
    handle_version,
    precheck,
    register_configs,
    typed_config,
)
from vorl_trl.env.threads import evaluation_threads
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.components import build_allocator
from vorl_trl.execution.base import RandomExecutor
from vorl_trl.execution.hybrid import HybridExecutor, HybridExecutorConfig
from vorl_trl.memory import keep_freed_memory
from vorl_trl.training.gate_pretrain import PretrainGateConfig, pretrain_gate

PROG = "vorl-pretrain-gate"
log = logging.getLogger("vorl_trl.cli.pretrain_gate")  # stdout and the job's .log (cli.config.JOB_LOGGING)
register_configs()
ConfigStore.instance().store(name="pretrain_gate_schema", node=PretrainGateConfig)


@hydra.main(config_path=CONF_PATH, config_name="pretrain_gate", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    typed = _typed(cfg)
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
    summary = pretrain_gate(typed, make_provider, make_executor)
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


def main() -> None:
    evaluation_threads()  # before the first torch op
    keep_freed_memory()
    argv = sys.argv[1:]
    handle_version(PROG, argv)
    message = precheck(
        CONF_PATH, "pretrain_gate", argv, lambda cfg, _: OmegaConf.to_object(cfg).validate()
    )
    if message:
        _fail(message)
    if not rundir.no_run(argv) and not rundir.is_multirun(argv):
        argv, where = rundir.pin_dir(CONF_PATH, "pretrain_gate", argv)
        try:
            if where is not None:
                rundir.claim(where)  # writable, and no other process in it
        except ConfigError as err:
            _fail(str(err))
        sys.argv = [sys.argv[0], *argv]
    try:
        _run()
    finally:
        rundir.release()


if __name__ == "__main__":
    main()
