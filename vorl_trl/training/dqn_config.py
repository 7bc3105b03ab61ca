"""Typed configuration of `vorl-train-dhc` (DHC / PICO by double dueling DQN with TorchRL).

Every default is a published value, its source beside it: DHC = ZiyuanMa/DHC (configs.py,
worker.py, train.py: the authors' public code, which fills in what the ICRA 2021 paper leaves
out); PICO = mail-ecnu/PICO (ACNetComm_old.py, pico_training.py) and the ICRA 2022 paper.
Fields marked "ours" are interface adaptations (README: DHC and PICO).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar

from vorl_trl.env.config import EnvConfig, check_finite, check_seed
from vorl_trl.errors import ConfigError
from vorl_trl.execution.config import DhcNetConfig
from vorl_trl.loggers import check_backend


@dataclass
class DhcRewardConfig:
    """DHC configs.py reward_fn (move, stay_on_goal, stay_off_goal, collision) and its +3
    'finish', given here per robot on reaching its (frontier) goal (ours: goals are reassigned,
    so there is no episode-wide MAPF finish). A move that did not happen (a robot conflict or a
    dynamic obstacle) is DHC's collision."""

    move: float = -0.075
    stay_on_goal: float = 0.0
    stay_off_goal: float = -0.075
    collision: float = -0.5
    goal: float = 3.0


@dataclass
class DqnConfig:
    gamma: float = 0.99  # DHC configs.py gamma
    n_step: int = 2  # DHC configs.py forward_steps
    seq_len: int = 16  # DHC configs.py seq_len (stored GRU state, then seq_len steps replayed)
    batch_size: int = 192  # DHC configs.py batch_size, in robot-sequences (items = ceil(192 / N_max))
    lr: float = 1.0e-4  # DHC worker.py Adam lr
    lr_milestones: list[int] = field(default_factory=lambda: [200_000, 400_000])  # DHC worker.py MultiStepLR
    lr_decay: float = 0.5  # DHC worker.py MultiStepLR gamma
    target_update: int = 2000  # DHC configs.py target_network_update_freq (gradient steps)
    grad_clip: float = 40.0  # DHC configs.py grad_norm_dqn
    alpha: float = 0.6  # DHC configs.py prioritized_replay_alpha
    beta: float = 0.4  # DHC configs.py prioritized_replay_beta
    buffer_transitions: int = 524_288  # DHC configs.py episode_capacity 2048 x max_episode_length 256
    learning_starts: int = 50_000  # DHC configs.py learning_starts (robot-transitions)
    updates_per_batch: int = 4  # ours: gradient steps per collected batch (DHC's learner is asynchronous)
    eps_base: float = 0.4  # DHC train.py: actor i explores with 0.4 ** (1 + 7 i / (n - 1)) (Ape-X)
    eps_alpha: float = 7.0  # DHC train.py (the 7 above); here actor = world of the batch
    priority_coef: float = 0.5  # PICO ACNetComm_old.py: imitation_loss = bc + 0.5 * priority_loss


@dataclass
class CurriculumConfig:
    """DHC's curriculum (configs.py init_env_settings (1 agent, 10 cells), pass_rate 0.9 over
    the last 200 episodes of a setting in worker.py, max_map_lenght 40, +1 agent or +5 cells per
    step), as a ladder of (size, robots) stages (ours: DHC opens both neighbours of a passed
    setting; the ladder alternates them). `dynamic_density`: dynamic obstacles per cell (ours;
    0.01 = 16 on 40x40, Table I's range is 8..64)."""

    sizes: list[int] = field(default_factory=lambda: [10, 15, 15, 20, 20, 25, 25, 30, 35, 40])
    robots: list[int] = field(default_factory=lambda: [1, 1, 2, 2, 3, 3, 4, 4, 4, 4])
    pass_rate: float = 0.9
    window: int = 200
    dynamic_density: float = 0.01
    # DHC worker.py counts only actors 12..19 of 20 (the 8 with the least exploration) in the
    # pass rates: here the same share of the worlds, those with the smallest epsilon
    stat_share: float = 0.4


@dataclass
class DqnCollectorConfig:
    total_frames: int = 600_000_000  # world-steps x robots; DHC trains for 600k updates (configs.py training_times)
    num_envs: int = 16  # ours: worlds per batch (= DHC's actors for the epsilon ladder; DHC has 20)
    steps_per_batch: int = 16  # ours


@dataclass
class DqnLoggerConfig:
    tensorboard: bool = True  # false: no metric logs at all
    backend: str = "tensorboard"  # tensorboard | csv | wandb | mlflow (vorl_trl.loggers), <run>/tb
    checkpoint_every_updates: int = 2000  # DHC configs.py save_interval
    log_every: int = 1  # batches between metrics rows


@dataclass
class DqnTrainConfig:
    """`vorl-train-dhc`: algo dhc or pico; the env fields other than size / robots / dynamic
    obstacles (set by the curriculum) come from `env`."""

    algo: str = "dhc"
    seed: int = 0
    device: str = "cpu"
    threads: int = 1
    resume: str | None = None  # a checkpoint or its run dir: continue (counters, optimizer, target net)
    overwrite: bool = False  # allow a run dir that already holds a checkpoint (replaced)
    max_wall_s: float | None = None  # stop (and checkpoint) after this many seconds of this sitting
    # with resume=: fields this sitting may change beyond RESUME_MAY_CHANGE (e.g. [dqn.lr]);
    # recorded in the run dir's history.jsonl
    resume_allow: list[str] = field(default_factory=list)
    # static density ~ U[0.15, 0.45] per world (docs/spec.md section 5's training range; DHC:
    # triangular(0, .33, .5))
    env: EnvConfig = field(default_factory=lambda: EnvConfig(p_occ=0.15, p_occ_max=0.45))
    allocator: str = "greedy"  # goals from the allocator (ours; the PPO policy trains with it too)
    net: DhcNetConfig = field(default_factory=DhcNetConfig)
    dqn: DqnConfig = field(default_factory=DqnConfig)
    reward: DhcRewardConfig = field(default_factory=DhcRewardConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    collector: DqnCollectorConfig = field(default_factory=DqnCollectorConfig)
    logger: DqnLoggerConfig = field(default_factory=DqnLoggerConfig)

    # what a resumed run may change without resume_allow= (nothing of what it learns)
    RESUME_MAY_CHANGE: ClassVar[tuple[str, ...]] = (
        "collector.total_frames", "max_wall_s", "logger", "threads", "device", "resume",
        "overwrite", "resume_allow",
    )  # fmt: skip

    @property
    def max_robots(self) -> int:
        return max(self.curriculum.robots)

    @property
    def items_per_batch(self) -> int:
        """Replay items (one world, all its robots) per gradient step."""
        return max(1, math.ceil(self.dqn.batch_size / self.max_robots))

    def validate(self) -> DqnTrainConfig:
        """ConfigError (one line) on the first invalid field; returns self."""
        check_finite(self)
        if self.algo not in ("dhc", "pico"):
            raise ConfigError(f"algo must be dhc or pico, got {self.algo!r}")
        if self.logger.tensorboard:
            check_backend(self.logger.backend)
        check_seed(self.seed)
        self.net.validate()
        if (self.algo == "pico") != self.net.priority:
            raise ConfigError(f"algo={self.algo} needs net.priority={self.algo == 'pico'}")
        c = self.curriculum
        if not c.sizes or len(c.sizes) != len(c.robots):
            raise ConfigError("curriculum.sizes and curriculum.robots must be non-empty and of one length")
        if any(s < 7 for s in c.sizes) or any(r < 1 for r in c.robots):
            raise ConfigError("curriculum sizes must be >= 7 and robots >= 1")
        if not 0 < c.pass_rate <= 1 or c.window < 1 or not 0 <= c.dynamic_density < 0.5 or not 0 < c.stat_share <= 1:
            raise ConfigError("curriculum: pass_rate and stat_share in (0, 1], window >= 1, dynamic_density in [0, 0.5)")
        d = self.dqn
        ints = {"n_step": (1, 64), "seq_len": (1, 256), "batch_size": (1, 1 << 20),
                "target_update": (1, 1 << 30), "buffer_transitions": (1, 1 << 31),
                "learning_starts": (0, 1 << 40), "updates_per_batch": (0, 1024)}  # fmt: skip
        for key, (lo, hi) in ints.items():
            v = getattr(d, key)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ConfigError(f"dqn.{key} must be an integer in [{lo}, {hi}], got {v!r}")
        for key in ("lr", "grad_clip"):
            if getattr(d, key) <= 0:
                raise ConfigError(f"dqn.{key} must be > 0, got {getattr(d, key)}")
        for key in ("gamma", "alpha", "beta", "eps_base", "lr_decay"):
            if not 0 <= getattr(d, key) <= 1:
                raise ConfigError(f"dqn.{key} must be in [0, 1], got {getattr(d, key)}")
        k = self.collector
        for f in fields(k):
            v = getattr(k, f.name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"collector.{f.name} must be a positive integer, got {v!r}")
        if self.max_wall_s is not None and self.max_wall_s <= 0:
            raise ConfigError(f"max_wall_s must be > 0, got {self.max_wall_s}")
        return self
