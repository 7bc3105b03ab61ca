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
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from vorl_trl.cli.config import CONF_PATH, handle_version, register_configs
from vorl_trl.env.config import EnvConfig
from vorl_trl.env.threads import evaluation_threads
from vorl_trl.env.world import World
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.components import build_allocator
from vorl_trl.execution.features import FEATURE_SETS
from vorl_trl.execution.rl_executor import RlExecutor
from vorl_trl.memory import keep_freed_memory
from vorl_trl.seeds import DEV_SEED
from vorl_trl.training.gate_fit import fit_gate, save_gate
from vorl_trl.training.probe import ALL_FEATURES, collect_probe_pairs, cross_validated_auc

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
    seed: int = DEV_SEED  # development seeds (SPEC 6)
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

    def validate(self) -> ProbeConfig:
        self.env.validate()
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


@hydra.main(config_path=CONF_PATH, config_name="probe", version_base="1.3")
def _run(cfg: DictConfig) -> None:
    try:
        typed: ProbeConfig = OmegaConf.to_object(cfg).validate()
    except ConfigError as err:
        print(f"vorl-probe: error: {err}", file=sys.stderr)
        sys.exit(2)
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    s = run_probe(typed, out_dir)
    aucs = ", ".join(f"{k} {v:.3f}" for k, v in s["auc"].items())
    log.info(f"vorl-probe: {s['states']} states, {s['decided']} decided "
          f"(planner better in {s['planner_better']:.2f}); AUC {aucs}; {s['wall_s']}s -> {out_dir}")


def main() -> None:
    evaluation_threads()  # before the first torch op
    keep_freed_memory()
    handle_version(PROG, sys.argv[1:])
    _run()



if __name__ == "__main__":
    main()
