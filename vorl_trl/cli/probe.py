"""`vorl-probe`: the branch-advantage probe (vorl_trl/training/probe.py) and how well each gate
feature set predicts the better branch (cross-validated AUC).

    vorl-probe env.dynamic_obstacles=128 worlds=30              # 40x40 / 4 robots, seed 20 000
    vorl-probe env=train worlds=4 fit=vorl                      # + a warm gate fitted on the pairs

Writes pairs.pt (the probe's states), metrics.json (AUC per feature set and per feature, counts)
and, with `fit=SET`, gate_warm_SET.pt into the Hydra run dir.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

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
from vorl_trl.env.config import EnvConfig, check_device, check_finite, check_range, check_seed
from vorl_trl.errors import ConfigError
from vorl_trl.execution.config import FEATURE_SETS
from vorl_trl.memory import keep_freed_memory
from vorl_trl.seeds import DEV_SEED

PROG = "vorl-probe"
log = logging.getLogger("vorl_trl.cli.probe")  # stdout and the job's .log (cli.config.JOB_LOGGING)


@dataclass
class ProbeConfig:
    """`vorl-probe` (conf/probe.yaml)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    allocator: Any = None
    worlds: int = 30  # worlds of one batch
    batches: int = 1  # batches of `worlds` (fresh world ids each)
    # obstacle counts the batches cycle through (batch k: entry k % len); [] = env's own
    dynamic_obstacles: list[int] = field(default_factory=list)
    seed: int = DEV_SEED  # development seeds (docs/spec.md section 6)
    horizon: int = 4  # H: steps each branch runs from a probed state
    every: int = 16  # a probe every this many steps of the base rollout
    w_dist: float = 3.0  # weight of the robot's BFS progress against the cells it observes first
    outcome: str = "robot"  # robot: its own new cells + progress | team: the team's new cells
    folds: int = 5  # cross-validation folds (by world)
    checkpoint: str | None = None  # the reactive policy; None = the shipped one
    fit: str | None = None  # a feature set to fit a warm gate on all pairs (gate_warm_<set>.pt)
    l2: float = 1e-3
    device: str = "cpu"
    progress: bool = True
    overwrite: bool = False  # allow a run dir that holds an earlier probe (replaced)

    def validate(self) -> ProbeConfig:
        check_finite(self)
        check_seed(self.seed)
        check_device(self.device)
        self.env.validate()
        check_range("w_dist", self.w_dist, 0.0)
        check_range("l2", self.l2, 0.0)
        for key in ("worlds", "batches", "horizon", "every"):
            if getattr(self, key) < 1:
                raise ConfigError(f"{key} must be at least 1, got {getattr(self, key)}")
        if self.folds < 2:
            raise ConfigError(f"folds must be at least 2, got {self.folds}")
        if self.outcome not in ("robot", "team"):
            raise ConfigError(f"outcome must be robot or team, got {self.outcome!r}")
        if self.fit is not None and self.fit not in FEATURE_SETS:
            raise ConfigError(f"fit must be one of {sorted(FEATURE_SETS)}, got {self.fit!r}")
        if self.env.stale_marks == "auto":  # the hybrid's reading
            self.env.stale_marks = "passable"
        for d in self.dynamic_obstacles:
            replace(self.env, dynamic_obstacles=int(d)).validate()
        return self


register_configs()
ConfigStore.instance().store(name="probe_schema", node=ProbeConfig)


def run_probe(cfg: ProbeConfig, out_dir: Path) -> dict:
    import torch

    from vorl_trl.env.world import World
    from vorl_trl.evaluation.components import build_allocator
    from vorl_trl.execution.rl_executor import RlExecutor
    from vorl_trl.training.gate_fit import fit_gate, save_gate
    from vorl_trl.training.probe import ALL_FEATURES, collect_probe_pairs, cross_validated_auc

    tic = time.perf_counter()
    reactive = RlExecutor(cfg.checkpoint, cfg.device)
    context = {"seed": cfg.seed, "env": cfg.env, "reassign_every": cfg.env.reassign_every}
    pairs = None
    for k in range(cfg.batches):
        env = cfg.env
        if cfg.dynamic_obstacles:
            env = replace(env, dynamic_obstacles=int(cfg.dynamic_obstacles[k % len(cfg.dynamic_obstacles)]))
        world = World(env, cfg.worlds, seed=cfg.seed, device=cfg.device, world_offset=k * cfg.worlds)
        got = collect_probe_pairs(world, build_allocator(cfg.allocator, context), reactive,
                                  cfg.horizon, cfg.every, cfg.w_dist, cfg.seed, cfg.progress,
                                  cfg.outcome)  # fmt: skip
        pairs = got if pairs is None else pairs.cat(got)
    torch.save(pairs.__dict__, out_dir / "pairs.pt")
    decided = pairs.decided
    summary = {
        "states": int(len(pairs.delta)),
        "decided": int(decided.sum()),
        "planner_better": float(pairs.label[decided].mean()) if bool(decided.any()) else float("nan"),
        "auc": {name: cross_validated_auc(pairs, names, cfg.folds, cfg.l2) for name, names in FEATURE_SETS.items()},
        "auc_single": {n: cross_validated_auc(pairs, (n,), cfg.folds, cfg.l2) for n in ALL_FEATURES},
    }
    if cfg.fit and len(set(pairs.label[decided].tolist())) < 2:
        print(f"vorl-probe: note: {summary['decided']} decided states of one class: no gate fitted",
              file=sys.stderr)
    elif cfg.fit:
        names = FEATURE_SETS[cfg.fit]
        w, b, before, after = fit_gate(pairs.columns(names)[decided], pairs.label[decided], l2=cfg.l2)
        path = out_dir / f"gate_warm_{cfg.fit}.pt"
        meta = {"source": "probe", "pairs": summary["decided"], "loss_before": before,
                "loss_after": after, "config": asdict(cfg)}  # fmt: skip
        save_gate(path, w, b, meta, names)
        summary["fit"] = {"path": str(path), "weights": dict(zip(names, w.tolist(), strict=True)),
                          "bias": float(b), "loss_before": before, "loss_after": after}  # fmt: skip
    summary["wall_s"] = round(time.perf_counter() - tic, 1)
    summary["config"] = asdict(cfg)
    (out_dir / "metrics.json").write_text(json.dumps(summary, indent=1, default=str))
    return summary


def _fail(message: str) -> None:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    sys.exit(2)


def _typed(cfg: DictConfig) -> ProbeConfig:
    """The typed config, every field checked, the allocator built and the reactive policy
    `checkpoint=` read (finite, of its network's shapes): before the run dir exists."""
    typed: ProbeConfig = typed_config(cfg).validate()
    check_option("allocator", typed.allocator)
    # the config is valid: now torch (one thread, before the first op) and the components
    from vorl_trl.env.threads import evaluation_threads

    evaluation_threads()
    from vorl_trl.evaluation.components import build_allocator
    from vorl_trl.execution.policy import load_policy

    context = {"seed": typed.seed, "env": typed.env, "reassign_every": typed.env.reassign_every}
    check_loadable(f"allocator={getattr(typed.allocator, 'name', typed.allocator)}",
                   lambda: build_allocator(typed.allocator, context))  # fmt: skip
    check_loadable(f"checkpoint={typed.checkpoint}", lambda: load_policy(typed.checkpoint, typed.device))
    return typed


def auc_hint(summary: dict) -> str | None:
    """Why an AUC is nan, when one is: too few decided states, or of one class, to score."""
    if not any(math.isnan(v) for v in summary["auc"].values()):
        return None
    return (f"note: AUC nan: {summary['decided']} decided states (planner better in "
            f"{summary['planner_better']:.2f}) are too few, or all of one class, for {PROG} to "
            "score a feature set; give more worlds= or batches= (or a larger env)")  # fmt: skip


@hydra.main(config_path=CONF_PATH, config_name="probe", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    try:
        typed = _typed(cfg)
    except ConfigError as err:
        _fail(str(err))
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    s = run_probe(typed, out_dir)
    aucs = ", ".join(f"{k} {v:.3f}" for k, v in s["auc"].items())
    log.info(f"vorl-probe: {s['states']} states, {s['decided']} decided "
          f"(planner better in {s['planner_better']:.2f}); AUC {aucs}; {s['wall_s']}s -> {out_dir}")
    hint = auc_hint(s)
    if hint:
        print(f"{PROG}: {hint}", file=sys.stderr)


# what the run dir of an earlier probe holds (a new probe into it is refused unless overwrite)
EARLIER = ("metrics.json", "pairs.pt")


def _claim(argv: list[str], typed: ProbeConfig | None) -> list[str]:
    if typed is None or rundir.no_run(argv):
        return argv
    return rundir.claim_pinned(CONF_PATH, "probe", argv, EARLIER, typed.overwrite,
                               "give overwrite=true to replace it")  # fmt: skip


def main() -> None:
    keep_freed_memory()
    argv = sys.argv[1:]
    handle_version(PROG, argv)
    handle_help("probe", argv)
    checked: list[ProbeConfig] = []

    def body() -> None:
        message = precheck(CONF_PATH, "probe", argv, lambda cfg, _: checked.append(_typed(cfg)))
        if message:
            _fail(message)
        rundir.run_claimed(_fail, lambda a: _claim(a, checked[0] if checked else None), _run)

    rundir.run_interruptible(PROG, body, lambda: None)  # its files are written at the end only



if __name__ == "__main__":
    main()
