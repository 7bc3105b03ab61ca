"""Typed configuration of a PPO training run (`vorl-train`); no Hydra here.

Frames are **agent-frames** (robot-steps): one env step of B worlds with N robots is B*N frames.
`frames_per_batch` must be a multiple of B*N*workers (whole env steps of every world).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from vorl_trl.env.config import EnvConfig, check_device, check_finite, check_range, env_preset
from vorl_trl.errors import ConfigError
from vorl_trl.execution.config import GateConfig, PolicyConfig, policy_config_from_dict
from vorl_trl.loggers import check_backend
from vorl_trl.seeds import EVAL_SEED, PRETRAIN_SEED, TRAIN_EVAL_SEED, TRAIN_SEED


@dataclass
class CollectorConfig:
    """`num_envs` worlds (B) per worker. `backend`: `local` (`workers` > 1 runs a
    `MultiSyncCollector` over worker processes of this machine) or `ray` (TorchRL's
    `RayCollector`: `workers` remote collectors, each on one Ray worker with `ray_cpus` CPUs,
    in sync; needs `pip install vorl-trl[ray]`). `ray_address`: None starts a local Ray,
    `auto` joins the cluster this machine belongs to, `ray://HOST:10001` a remote one."""

    total_frames: int = 50_000_000
    frames_per_batch: int = 65_536  # 16 worlds x 64 robots x 64 steps
    num_envs: int = 16
    workers: int = 1
    backend: str = "local"
    ray_address: str | None = None
    ray_cpus: int = 1


@dataclass
class PPOConfig:
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    epochs: int = 2
    minibatch_size: int = 1_024  # agent-frames per gradient step (capped at frames_per_batch)
    entropy_coef: float = 0.01
    critic_coef: float = 0.5
    loss_critic_type: str = "l2"
    normalize_advantage: bool = True
    lr: float = 1e-4
    max_grad_norm: float = 0.5
    anneal_lr: bool = False
    # The first K iterations of a run (counted over its sittings) fit the value head alone, the
    # trunk and the policy head frozen: a run started from other weights (init_weights) in a new
    # reward or traffic otherwise takes its first policy steps on a critic fitted to another
    # return distribution. 0 (default): every iteration updates everything.
    critic_warmup_iterations: int = 0


@dataclass
class ShapingConfig:
    """Reward terms added on top of the env's RewardConfig during training only (the TorchRL
    transform `vorl_trl.training.ExplorationShaping`).

    `progress`: per cell of progress in one step towards the goal the robot held before the step
    (negative for a step away); 0 turns it off. `metric`: how that distance is measured, `bfs`
    (shortest path over the known-free cells, Manhattan where the goal is unreachable) or
    `manhattan`. `no_move`: added for a step that left the robot on its cell, on top of the
    env's `reward.no_move` (0: off; conf/env/train.yaml sets the env's term instead).
    """

    progress: float = 0.05
    metric: str = "bfs"
    no_move: float = 0.0


@dataclass
class TrainEvalConfig:
    """Periodic deterministic rollouts on training-distribution worlds (seed < 10 000).

    `fixed_worlds`: every evaluation meets the same `num_envs` worlds (default: fresh worlds
    each time), so that evaluations compare checkpoints and `logger.keep_best` can rank them.
    `dynamic_obstacles`: evaluate at each of these obstacle counts (`num_envs` worlds each) and
    report the mean with an `eval/success_rate_d<D>` per count; empty: `env.dynamic_obstacles`.
    """

    every_frames: int = 2_000_000  # 0: only at the end
    num_envs: int = 4
    max_steps: int | None = None  # None: full episodes (T_max)
    seed: int = TRAIN_EVAL_SEED
    fixed_worlds: bool = False
    dynamic_obstacles: list[int] = field(default_factory=list)


PROGRESS_BAR = {"auto": None, "true": True, "always": True, "false": False, "never": False}


@dataclass
class CurriculumConfig:
    """Dynamic-obstacle density curriculum (the reactive policy must meet the traffic of the
    evaluation). With a non-empty `dynamic_obstacles` list the collector's worlds cycle
    through those obstacle counts, `iterations_per_stage` collector iterations each (the worlds
    are rebuilt at a stage change); the periodic evaluation keeps `env.dynamic_obstacles`."""

    dynamic_obstacles: list[int] = field(default_factory=list)
    iterations_per_stage: int = 8


@dataclass
class LoggerConfig:
    """`progress_bar`: `auto` (a tqdm bar on stderr when it is a terminal), `true`/`always` or
    `false`/`never`."""

    tensorboard: bool = True  # false: no metric logs at all
    # the metric logger (vorl_trl.loggers): tensorboard | csv | wandb | mlflow, files in <run>/tb
    backend: str = "tensorboard"
    progress_bar: str = "auto"
    # checkpoints/last.pt every this many frames, and always at the end and at SIGTERM /
    # Ctrl-C; None: every 10 % of collector.total_frames, at most 2M (`checkpoint_every`)
    checkpoint_every_frames: int | None = None
    # also keep each of those checkpoints as checkpoints/frames_<frames>.pt
    keep_checkpoints: bool = False
    # checkpoints/best.pt: the weights of the evaluation with the highest success rate (ties:
    # the lower el_all, then the earlier). Needs eval.fixed_worlds, so that every evaluation
    # meets the same worlds: the SR of fresh worlds does not rank checkpoints.
    keep_best: bool = False

    def show_progress_bar(self, stream) -> bool:
        """Whether to draw the bar on `stream` (auto: only on a terminal)."""
        choice = PROGRESS_BAR[str(self.progress_bar).lower()]
        return bool(stream.isatty()) if choice is None else choice


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=lambda: env_preset("train"))
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    # an allocator option (a dataclass whose `name` is the registry key, as in the `allocator`
    # group); None = `nearest` (vorl_trl.env.NearestFrontierGoals)
    allocator: Any = None
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    eval: TrainEvalConfig = field(default_factory=TrainEvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    seed: int = TRAIN_SEED
    device: str = "cpu"
    # torch and numba threads. 1 by default: on a small shared CPU, 2 threads stall at every
    # parallel op whenever another process holds a core (measured ~10x slower under load).
    threads: int | None = 1
    resume: str | None = None  # a checkpoints/last.pt (or its run dir) to continue from
    overwrite: bool = False  # allow a run dir that already holds a checkpoint (replaced)
    # policy weights to start from (a vorl-train checkpoint or the shipped asset): fresh
    # optimizer and counters, the policy config must match; None = random initialisation
    init_weights: str | None = None
    # with resume=: fields this sitting may change although they change what the run learns
    # (e.g. [ppo.lr]); recorded in the run dir's history.jsonl. See RESUME_MAY_CHANGE.
    resume_allow: list[str] = field(default_factory=list)

    def checkpoint_every(self) -> int:
        """Frames between checkpoints: the logger's, else 10 % of the run (at most 2M, at least
        one batch), so that a killed small run still leaves one behind."""
        every = self.logger.checkpoint_every_frames
        if every is not None:
            return every
        c = self.collector
        return max(c.frames_per_batch, min(2_000_000, c.total_frames // 10))

    def _check_counts(self, name: str, counts: list[int]) -> None:
        """Obstacle counts (curriculum stages, evaluation counts): each >= 0 and a valid env."""
        for d in counts:
            if d < 0:
                raise ConfigError(f"{name} must be >= 0, got {d}")
            replace(self.env, dynamic_obstacles=int(d)).validate()

    def validate(self) -> TrainConfig:
        """Raise ConfigError (one line) on the first invalid field; returns self."""
        if self.env.stale_marks == "auto":  # the policy's own reading of stale marks
            self.env.stale_marks = self.policy.stale_marks
        if self.env.stale_marks != self.policy.stale_marks:
            raise ConfigError(
                f"env.stale_marks={self.env.stale_marks} but policy.stale_marks="
                f"{self.policy.stale_marks}: the training window must read marks as the policy will"
            )
        check_finite(self)
        self.env.validate()
        self.policy.validate()
        check_device(self.device)
        c, p = self.collector, self.ppo
        if self.logger.tensorboard:
            check_backend(self.logger.backend)
        if str(self.logger.progress_bar).lower() not in PROGRESS_BAR:
            raise ConfigError(
                f"logger.progress_bar={self.logger.progress_bar!r}: use {', '.join(PROGRESS_BAR)}"
            )
        if self.shaping.metric not in ("bfs", "manhattan"):
            raise ConfigError(f"shaping.metric={self.shaping.metric!r}: use bfs or manhattan")
        for name in ("progress", "no_move"):
            if not math.isfinite(getattr(self.shaping, name)):
                raise ConfigError(f"shaping.{name} must be a finite number")
        if self.policy.obs_radius != self.env.R_obs:
            raise ConfigError(
                f"policy.obs_radius={self.policy.obs_radius} differs from the env's R_obs={self.env.R_obs}"
            )
        if c.backend not in ("local", "ray"):
            raise ConfigError(f"collector.backend={c.backend!r}: use local or ray")
        if c.ray_cpus < 1:
            raise ConfigError("collector.ray_cpus must be at least 1")
        if c.num_envs < 1 or c.workers < 1:
            raise ConfigError("collector.num_envs and collector.workers must be at least 1")
        step = c.num_envs * c.workers * self.env.robots
        if c.frames_per_batch < step or c.frames_per_batch % step:
            raise ConfigError(
                f"collector.frames_per_batch={c.frames_per_batch} must be a multiple of "
                f"num_envs*workers*robots={step} (agent-frames of one env step)"
            )
        if c.total_frames < c.frames_per_batch:
            raise ConfigError("collector.total_frames must be at least frames_per_batch")
        if p.minibatch_size < 1 or p.epochs < 1:
            raise ConfigError("ppo.minibatch_size and ppo.epochs must be at least 1")
        if p.loss_critic_type not in ("l1", "l2", "smooth_l1"):
            raise ConfigError(
                f"ppo.loss_critic_type must be l1, l2 or smooth_l1, got {p.loss_critic_type!r}"
            )
        if not 0 < p.gamma <= 1 or not 0 <= p.gae_lambda <= 1:
            raise ConfigError("ppo.gamma must be in (0, 1] and ppo.gae_lambda in [0, 1]")
        if self.seed < 0 or self.seed >= EVAL_SEED or not 0 <= self.eval.seed < EVAL_SEED:
            raise ConfigError(
                f"seed={self.seed} eval.seed={self.eval.seed}: training seeds must be in "
                f"[0, {EVAL_SEED}) (evaluation uses >= {EVAL_SEED})"
            )
        if self.logger.keep_best and not (self.eval.fixed_worlds and self.eval.every_frames):
            raise ConfigError(
                "logger.keep_best=true needs eval.fixed_worlds=true and eval.every_frames > 0 "
                "(checkpoints are ranked by their SR on the same worlds)"
            )
        self._check_counts("eval.dynamic_obstacles", self.eval.dynamic_obstacles)
        cur = self.curriculum
        if cur.iterations_per_stage < 1:
            raise ConfigError(
                f"curriculum.iterations_per_stage must be at least 1, got {cur.iterations_per_stage}"
            )
        self._check_counts("curriculum.dynamic_obstacles", cur.dynamic_obstacles)
        if self.resume and self.init_weights:
            raise ConfigError("give resume= (continue a run) or init_weights= (start from weights), not both")
        if self.eval.num_envs < 1:
            raise ConfigError("eval.num_envs must be at least 1")
        check_range("ppo.lr", p.lr, 0.0)
        check_range("ppo.clip_epsilon", p.clip_epsilon, 0.0, lo_open=True)
        check_range("ppo.max_grad_norm", p.max_grad_norm, 0.0, lo_open=True)
        check_range("ppo.entropy_coef", p.entropy_coef, 0.0)
        check_range("ppo.critic_coef", p.critic_coef, 0.0)
        check_range("ppo.critic_warmup_iterations", p.critic_warmup_iterations, 0)
        if self.shaping.metric not in ("bfs", "manhattan"):
            raise ConfigError(
                f"shaping.metric must be bfs or manhattan, got {self.shaping.metric!r}"
            )
        check_range("eval.every_frames", self.eval.every_frames, 0)
        if self.eval.max_steps is not None:
            check_range("eval.max_steps", self.eval.max_steps, 1)
        if self.logger.checkpoint_every_frames is not None:
            check_range("logger.checkpoint_every_frames", self.logger.checkpoint_every_frames, 1)
        if self.threads is not None:
            check_range("threads", self.threads, 1)
        return self


def resume_checkpoint(resume: str) -> Path:
    """The checkpoint `resume=` names: a file, or a run dir holding checkpoints/last.pt.
    ConfigError when there is none."""
    path = Path(resume)
    if path.is_dir():
        inner = path / "checkpoints" / "last.pt"
        if inner.is_file():
            return inner
        raise ConfigError(f"resume={resume} is a directory without checkpoints/last.pt")
    if not path.is_file():
        raise ConfigError(f"resume={resume}: no such checkpoint file")
    return path


def check_resume(cfg: TrainConfig) -> dict:
    """The checkpoint `cfg.resume` names, read and verified (digest), and checked to fit the
    network of `cfg.policy` (the same layers; a checkpoint reading fewer window channels is
    grown at resume). ConfigError (one line) otherwise."""
    from vorl_trl.execution.policy import EpomPolicy
    from vorl_trl.integrity import check_tensors, load_verified

    path = resume_checkpoint(cfg.resume)
    try:
        ckpt = load_verified(path)
        if "optimizer" not in ckpt or "frames" not in ckpt:
            raise ValueError(f"checkpoint {path} is no vorl-train checkpoint (no optimizer/frames)")
        old_cfg = policy_config_from_dict(ckpt["policy_config"])
        old = EpomPolicy(old_cfg)
        check_tensors(path, "policy", ckpt["policy"], old.state_dict())
        old.load_state_dict(ckpt["policy"])
    except (OSError, ValueError, KeyError, TypeError, RuntimeError) as err:
        line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ConfigError(f"resume={cfg.resume}: {line}") from None
    new = EpomPolicy(cfg.policy).state_dict()
    for key, tensor in old.state_dict().items():
        shape = tuple(new[key].shape) if key in new else None
        same = shape == tuple(tensor.shape)
        if key == "trunk.conv.0.weight" and shape is not None:  # channels may grow
            same = (shape[0], *shape[2:]) == (tensor.shape[0], *tensor.shape[2:])
            same = same and all(c in cfg.policy.channel_index for c in old_cfg.channel_index)
        if not same:
            raise ConfigError(
                f"resume={cfg.resume}: the checkpoint's network does not fit policy= of this run "
                f"({key}: {tuple(tensor.shape)} in the checkpoint, {shape} here)"
            )
    missing = sorted(set(new) - set(old.state_dict()))
    if missing:
        raise ConfigError(
            f"resume={cfg.resume}: the checkpoint's network has no {missing[0]} (policy= differs)"
        )
    return ckpt


def check_init_weights(cfg: TrainConfig) -> None:
    """`init_weights=` read and checked before any work, as the trainer will load it (a
    vorl-train checkpoint or the shipped asset; the same network as `policy=`, which may read
    more window channels; every tensor finite, of its shape and dtype). ConfigError (one
    line) otherwise."""
    from dataclasses import asdict

    from vorl_trl.execution.policy import EpomPolicy
    from vorl_trl.integrity import check_tensors, load_verified

    if not cfg.init_weights:
        return
    path = Path(cfg.init_weights)
    what = f"init_weights={cfg.init_weights}"
    if not path.is_file():
        raise ConfigError(f"{what}: no such file" if not path.exists() else f"{what} is not a file")
    try:
        ckpt = load_verified(path)
        if "policy" not in ckpt or "policy_config" not in ckpt:
            raise ValueError(f"checkpoint {path} is no policy checkpoint (no 'policy'/'policy_config')")
        saved = policy_config_from_dict(ckpt["policy_config"])
        check_tensors(path, "policy", ckpt["policy"], EpomPolicy(saved).state_dict())
    except (OSError, ValueError, KeyError, TypeError, RuntimeError) as err:
        line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ConfigError(f"{what}: {line}") from None
    ignored = {"stale_marks": None, "dynamic_trail": None}  # as the trainer's load_weights
    same = {**asdict(saved), **ignored} == {**asdict(cfg.policy), **ignored}
    if not same or any(c not in cfg.policy.channel_index for c in saved.channel_index):
        diff = sorted(k for k, v in asdict(saved).items()
                      if k not in ignored and asdict(cfg.policy).get(k) != v)  # fmt: skip
        raise ConfigError(
            f"{what} holds another network than policy= of this run (it differs in "
            f"{', '.join('policy.' + k for k in diff) or 'its input channels'})"
        )


# What a resumed `vorl-train` may change without `resume_allow=`: none of them changes what the
# run learns (its length, its logging and checkpoints, its threads and device, the resume itself).
RESUME_MAY_CHANGE = ("collector.total_frames", "logger", "threads", "device", "resume",
                     "overwrite", "resume_allow", "init_weights")  # fmt: skip


def check_resume_config(cfg: TrainConfig, ckpt: dict) -> dict:
    """The fields `cfg` changes from the config saved in the resumed checkpoint `ckpt`
    (`vorl_trl.cli.rundir.resume_changes`: ConfigError for one outside RESUME_MAY_CHANGE and
    `cfg.resume_allow`). A checkpoint without a saved config is refused."""
    from dataclasses import asdict

    from vorl_trl.resume import resume_changes

    saved = ckpt.get("config")
    if not isinstance(saved, dict) or not saved:
        raise ConfigError(
            f"resume={cfg.resume}: the checkpoint holds no config to compare this run's with "
            "(not written by vorl-train); init_weights= starts a new run from its weights"
        )
    return resume_changes(cfg.resume, saved, asdict(cfg), RESUME_MAY_CHANGE, cfg.resume_allow)


# ------------------------------------------------------------------- vorl-pretrain-gate
@dataclass
class PretrainGateConfig:
    """`vorl-pretrain-gate`: `batches` rollouts of `worlds` training worlds each."""

    env: EnvConfig = field(default_factory=lambda: env_preset("train"))
    gate: GateConfig = field(default_factory=GateConfig)
    allocator: Any = None  # an `allocator` group option (its dataclass)
    reactive: str = "rl"  # rl | random
    checkpoint: str | None = None  # the rl policy; None = the shipped one
    worlds: int = 8
    batches: int = 2
    seed: int = PRETRAIN_SEED
    device: str = "cpu"
    output: str = "gate_warm.pt"
    progress: bool = True

    def validate(self) -> PretrainGateConfig:
        """Raise ConfigError (one line naming the field and its value) on a bad field."""
        from vorl_trl.env.config import (
            check_device,
            check_finite,
            check_range,
            check_seed,
        )
        from vorl_trl.errors import ConfigError
        from vorl_trl.execution.config import check_gate_config

        check_finite(self)
        self.env.validate()
        check_gate_config(self.gate)
        if self.reactive not in ("rl", "random"):
            raise ConfigError(f"reactive must be 'rl' or 'random', got {self.reactive!r}")
        check_range("worlds", self.worlds, 1)
        check_range("batches", self.batches, 1)
        check_seed(self.seed)
        check_device(self.device)
        return self

