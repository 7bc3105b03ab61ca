"""Typed configuration of the exploration world, validated before any work is done."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from vorl_trl.env.layouts import LAYOUTS
from vorl_trl.errors import ConfigError
from vorl_trl.registry import Registry, load_class

if TYPE_CHECKING:
    import torch

# docs/spec.md section 1: episode budgets of the paper's maps; any other size gets 8 * max(H, W).
_T_MAX = {40: 320, 80: 480, 64: 512}


# Seeds are whole int64 values (the keyed hash and torch.Generator take 64 bits): a seed that
# does not fit is refused rather than wrapped (docs/spec.md section 6: a seed names its worlds).
SEED_LIMIT = 1 << 63


def check_seed(seed: Any, what: str = "seed") -> int:
    """`seed` as an int, or ConfigError when it is no integer or outside [0, 2^63)."""
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"{what} must be an integer, got {seed!r} ({type(seed).__name__})")
    if not 0 <= seed < SEED_LIMIT:
        raise ConfigError(f"{what} must be in [0, 2^63), got {what}={seed}")
    return int(seed)


def check_finite(obj: Any, prefix: str = "") -> None:
    """ConfigError naming the first float field (nested dataclasses, lists and dicts included)
    of the dataclass `obj` that is NaN or infinite; every new float field is covered."""
    for f in fields(obj):
        _check_finite_value(getattr(obj, f.name), f"{prefix}{f.name}")


def _check_finite_value(value: Any, name: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{name}={value} is not a finite number")
    if is_dataclass(value) and not isinstance(value, type):
        check_finite(value, f"{name}.")
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_finite_value(item, f"{name}[{i}]")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_finite_value(item, f"{name}.{key}")


def check_range(
    name: str,
    value: float,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """ConfigError `name must be in [lo, hi], got name=value` unless lo <= value <= hi (an open
    bound excludes its end; None: unbounded)."""
    bad = (lo is not None and (value < lo or (lo_open and value == lo))) or (
        hi is not None and (value > hi or (hi_open and value == hi))
    )
    if bad or (isinstance(value, float) and not math.isfinite(value)):
        left = "(" if lo_open or lo is None else "["
        right = ")" if hi_open or hi is None else "]"
        span = f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"
        raise ConfigError(f"{name} must be in {span}, got {name}={value}")


@dataclass
class RewardConfig:
    """Per-robot reward shaping (EPOM-like, docs/spec.md section 5)."""

    goal: float = 1.0  # reaching the assigned goal cell
    step: float = -0.0001  # every step
    no_move: float = -0.0002  # a step that did not change the robot's cell (blocked or stay)
    collision: float = -0.1  # robot-dynamic-obstacle collision
    # per cell of the robot's sensing window that no robot had seen before this step (the
    # team's new coverage, StepInfo.new_cells); 0 (default) leaves the EPOM reward as it was
    new_cell: float = 0.0


# The `env` group: EnvConfig (`env=default`) and the presets below it.
ENVS = Registry("env")


@ENVS.register
@dataclass
class EnvConfig:
    """The world of docs/spec.md section 1; the defaults are Table I's small setting
    (`env=default`).

    `p_occ` is the static density; when `p_occ_max` is set, each world draws its density from
    U[p_occ, p_occ_max] (the training distribution). `map` is None (random), a built-in layout
    name (`factory`, `empty`) or a MovingAI `.map` file path.
    """

    name: ClassVar[str] = "default"  # the preset's registry key (not a field)
    size: int = 40
    height: int | None = None  # defaults to size
    width: int | None = None  # defaults to size
    robots: int = 4
    dynamic_obstacles: int = 8
    p_occ: float = 0.30
    p_occ_max: float | None = None
    map: str | None = None
    start: str = "uniform"  # uniform | cluster
    pattern: str = "random"  # random | patrol
    speed: float = 0.5  # speed ratio nu of the dynamic obstacles
    turn_prob: float = 0.1
    sense_radius: int = 3  # R_s, Chebyshev
    obs_radius: int | None = None  # R_obs of the local observation, defaults to R_s
    # add the goal_distance and visited channels (CHANNELS[5:]) to the env's observation; the
    # training env turns them on for a policy that reads them
    obs_extras: bool = False
    # with obs_extras: add CHANNELS[7], the dynamic obstacles' previous cells (turned on like it)
    obs_trail: bool = False
    max_steps: int | None = None  # T_max, defaults to the SPEC's rule
    reassign_every: int = 10  # Delta_as of the goal provider
    # How planner and allocator read a cell marked occupied by a dynamic obstacle that no robot
    # sees now (M_t keeps a cell's last observed value): `blocked` (the SPEC's map as it is),
    # `passable` (the obstacle has most likely moved on; the cell is re-observed on approach) or
    # `auto`: the executor's own reading (`Executor.stale_marks`: passable for the planner and
    # the hybrid; for the reactive policy, as its window reads them, `PolicyConfig.stale_marks`:
    # passable for the shipped one); a World left at `auto` reads them as passable.
    stale_marks: str = "auto"
    # free cells outside the largest 4-connected component: `largest` closes them (said on
    # stderr and in the run's metadata), `error` refuses such a map
    map_components: str = "largest"
    reward: RewardConfig = field(default_factory=RewardConfig)

    @property
    def H(self) -> int:
        return self.height if self.height is not None else self.size

    @property
    def W(self) -> int:
        return self.width if self.width is not None else self.size

    @property
    def R_obs(self) -> int:
        return self.obs_radius if self.obs_radius is not None else self.sense_radius

    @property
    def t_max(self) -> int:
        return self.t_max_for(self.H, self.W)

    def t_max_for(self, H: int, W: int) -> int:
        """T_max of an H x W map: `max_steps` when set, else the SPEC's rule."""
        if self.max_steps is not None:
            return self.max_steps
        if H == W and H in _T_MAX:
            return _T_MAX[H]
        return 8 * max(H, W)

    def validate(self) -> EnvConfig:
        """Raise ConfigError on the first invalid field; returns self for chaining."""
        check_finite(self, "env.")
        for name in ("size", "height", "width", "robots", "dynamic_obstacles", "sense_radius",
                     "obs_radius", "max_steps", "reassign_every"):  # fmt: skip
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
                raise ConfigError(
                    f"env.{name} must be an integer, got {value!r} ({type(value).__name__})"
                )
        if self.map_components not in ("largest", "error"):
            raise ConfigError(
                f"env.map_components must be 'largest' or 'error', got {self.map_components!r}"
            )
        if self.map is None or self.map in LAYOUTS:
            if self.H < 2 or self.W < 2:
                raise ConfigError(
                    f"env size must be at least 2x2, got {self._size_fields()} ({self.H}x{self.W})"
                )
            # refused here rather than by the allocator of an [B, H, W] tensor
            if self.H * self.W > MAX_CELLS:
                raise ConfigError(
                    f"{self._size_fields()}: a {self.H}x{self.W} map is too large "
                    f"(at most {MAX_CELLS:,} cells)"
                )
        elif not Path(self.map).is_file():
            raise ConfigError(
                f"env.map={self.map!r} is neither a built-in layout {sorted(LAYOUTS)} nor an existing file"
            )
        if not 0.0 <= self.p_occ < 1.0:
            raise ConfigError(f"env.p_occ must be in [0, 1), got {self.p_occ}")
        if self.p_occ_max is not None and not self.p_occ <= self.p_occ_max < 1.0:
            raise ConfigError(f"env.p_occ_max must be in [p_occ, 1), got {self.p_occ_max}")
        if self.robots < 1:
            raise ConfigError(f"env.robots must be at least 1, got {self.robots}")
        if self.dynamic_obstacles < 0:
            raise ConfigError(f"env.dynamic_obstacles must be >= 0, got {self.dynamic_obstacles}")
        if self.start not in ("uniform", "cluster"):
            raise ConfigError(f"env.start must be 'uniform' or 'cluster', got {self.start!r}")
        if self.pattern not in ("random", "patrol"):
            raise ConfigError(f"env.pattern must be 'random' or 'patrol', got {self.pattern!r}")
        if not 0.0 <= self.speed <= 1.0:
            raise ConfigError(f"env.speed must be in [0, 1], got {self.speed}")
        if not 0.0 <= self.turn_prob <= 1.0:
            raise ConfigError(f"env.turn_prob must be in [0, 1], got {self.turn_prob}")
        if self.sense_radius < 1 or self.R_obs < 1:
            raise ConfigError("env.sense_radius and env.obs_radius must be at least 1")
        if self.t_max < 1:
            raise ConfigError(f"env.max_steps must be at least 1, got {self.t_max}")
        if self.stale_marks not in ("auto", "blocked", "passable"):
            raise ConfigError(f"env.stale_marks must be auto, blocked or passable, got {self.stale_marks!r}")
        if self.obs_trail and not self.obs_extras:
            raise ConfigError("env.obs_trail adds a channel to the extras: set env.obs_extras=true too")
        if self.reassign_every < 1:
            raise ConfigError(f"env.reassign_every must be at least 1, got {self.reassign_every}")
        if self.map is None or self.map in LAYOUTS:
            cells = self.H * self.W
            if self.robots + self.dynamic_obstacles > cells * (1.0 - self.p_occ):
                raise ConfigError(
                    f"env.robots={self.robots} + env.dynamic_obstacles={self.dynamic_obstacles} do not "
                    f"fit the ~{int(cells * (1 - self.p_occ))} free cells of a {self.H}x{self.W} map "
                    f"({self._size_fields()}) at p_occ={self.p_occ}"
                )
            check_explorable(self.H, self.W, self.sense_radius, self._size_fields())
        return self

    def _size_fields(self) -> str:
        """`env.size=S` (and height/width when set): the fields that make the map's size."""
        parts = [f"env.size={self.size}"] if self.height is None or self.width is None else []
        parts += [
            f"env.{k}={getattr(self, k)}"
            for k in ("height", "width")
            if getattr(self, k) is not None
        ]
        return " ".join(parts)


@ENVS.register
@dataclass
class S80Env(EnvConfig):
    """`env=s80`: Table I large setting, 80x80, 30 % static, 16 robots, 16 dynamic obstacles."""

    name: ClassVar[str] = "s80"
    size: int = 80
    robots: int = 16
    dynamic_obstacles: int = 16


@ENVS.register
@dataclass
class FactoryEnv(EnvConfig):
    """`env=factory`: the factory scene (docs/spec.md section 6), the built-in warehouse layout, 4
    robots, 2 patrolling pedestrians."""

    name: ClassVar[str] = "factory"
    map: str | None = "factory"
    dynamic_obstacles: int = 2
    pattern: str = "patrol"


@ENVS.register
@dataclass
class TinyEnv(EnvConfig):
    """`env=tiny`: a world for smoke tests, 12x12, 2 robots, 2 dynamic obstacles, 40 steps."""

    name: ClassVar[str] = "tiny"
    size: int = 12
    robots: int = 2
    dynamic_obstacles: int = 2
    max_steps: int | None = 40


@ENVS.register
@dataclass
class TrainEnv(EnvConfig):
    """`env=train`: the training distribution (docs/spec.md section 5), 64x64, 64 robots, p_occ ~
    U[0.15, 0.45] per world, T_max 512; the reactive policy's 11x11 window."""

    name: ClassVar[str] = "train"
    size: int = 64
    robots: int = 64
    dynamic_obstacles: int = 32
    p_occ: float = 0.15
    p_occ_max: float | None = 0.45
    obs_radius: int | None = 5  # EPOM's 11x11 window of the shared map (R_s stays 3)
    # training only: a step without moving costs 1/5 of a cell of progress
    reward: RewardConfig = field(default_factory=lambda: RewardConfig(no_move=-0.01))


def env_preset(name: str) -> EnvConfig:
    """The `env` option `name` as a plain EnvConfig: the default of a field typed EnvConfig,
    which Hydra then lets any preset (a subclass) be merged into."""
    preset = ENVS.config(name)()
    return EnvConfig(**{f.name: getattr(preset, f.name) for f in fields(EnvConfig)})


# The largest map side x side accepted (4096^2): the per-robot state is [B, N, H*W].
MAX_CELLS = 1 << 24


def check_explorable(H: int, W: int, sense_radius: int, what: str) -> None:
    """ConfigError for a map that every robot sees whole from its start cell (every episode
    would be done at reset: nothing to explore)."""
    if max(H, W) <= sense_radius + 1:
        raise ConfigError(
            f"{what}: a {H}x{W} map is seen whole from any cell at sense_radius={sense_radius} "
            f"(nothing to explore); use a side of at least {sense_radius + 2}"
        )


def check_device(device: str | torch.device) -> None:
    """ConfigError (one line) unless `device` is usable here, as `resolve_device` says; the CPU is
    accepted without importing torch (config validation stays light), any other device asks
    torch."""
    if isinstance(device, str) and device in ("cpu", "cpu:0"):
        return
    resolve_device(device)


def resolve_device(device: str | torch.device) -> torch.device:
    """A torch.device, or ConfigError when it is unknown or not available here."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ConfigError(f"unknown device {device!r}: {err}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {device!r} asked for, but CUDA is not available on this machine")
    if dev.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"unsupported device {device!r}: use cpu or cuda")
    return dev


# ---------------------------------------------------- the observation's channels (observation.py)
CHANNELS = (
    "obstacle", "dynamic", "robots", "unknown", "goal", "goal_distance", "visited", "dynamic_trail"
)  # fmt: skip


SPEC_CHANNELS = 5  # CHANNELS[:5] are the SPEC's; the rest are opt-in extras


EXTRA_CHANNELS = 7  # CHANNELS[:7]: the window with `extras`; CHANNELS[7] needs `dyn_last` too


# ----------------------------------------------------------------------- the comm group (comm.py)
# The `comm` group: CommConfig is `ideal`, LimitedComm below `limited`.
COMMS = Registry("comm")


# stamps and outbox ranks are int16: 3 T_max + 2 must fit
MAX_STEPS = 10_000


@COMMS.register
@dataclass
class CommConfig:
    """The `comm` group: `ideal` (the shared map of docs/spec.md section 1) or `limited` (per-robot
    maps)."""

    name: str = "ideal"
    range: int | None = None  # R_c, cells (see range_metric); null: unlimited
    range_metric: str = "chebyshev"  # chebyshev: max(|dr|, |dc|); hops: BFS steps on the known map
    delay: int = 0  # steps from send to arrival
    loss: float = 0.0  # probability that one (sender, receiver) link drops a step's message
    relay: bool = False  # forward over chains of links within one step
    bandwidth: int | None = None  # changed cells per message (the rest queued); null: all
    claim_ttl: int = 20  # steps after which a teammate's last received claim is dropped
    resync: int = 10  # every `resync` steps a robot queues its whole map again; 0: never
    backend: str = "auto"  # auto (numba on the CPU), numba, torch

    @property
    def limited(self) -> bool:
        return self.name == "limited"

    def validate(self) -> CommConfig:
        if self.name not in COMMS:
            raise ConfigError(f"unknown comm {self.name!r}: use {' or '.join(COMMS.names())}")
        for key in ("range", "delay", "bandwidth", "claim_ttl", "resync"):
            value = getattr(self, key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
                raise ConfigError(f"comm.{key} must be an integer, got {value!r}")
        if isinstance(self.loss, bool) or not isinstance(self.loss, (int, float)):
            raise ConfigError(f"comm.loss must be a number, got {self.loss!r}")
        if isinstance(self.loss, float) and not math.isfinite(self.loss):
            raise ConfigError(f"comm.loss={self.loss} is not a finite number")
        if self.range is not None:
            check_range("comm.range", self.range, 0)
        check_range("comm.delay", self.delay, 0, MAX_STEPS)
        check_range("comm.loss", self.loss, 0.0, 1.0)
        if self.bandwidth is not None:
            check_range("comm.bandwidth", self.bandwidth, 1)
        check_range("comm.claim_ttl", self.claim_ttl, 0)
        check_range("comm.resync", self.resync, 0)
        if not isinstance(self.relay, bool):
            raise ConfigError(f"comm.relay must be true or false, got {self.relay!r}")
        if self.range_metric not in ("chebyshev", "hops"):
            raise ConfigError(f"comm.range_metric must be chebyshev or hops, got {self.range_metric!r}")
        if self.backend not in ("auto", "numba", "torch"):
            raise ConfigError(f"comm.backend must be auto, numba or torch, got {self.backend!r}")
        if not self.limited and self != CommConfig(name=self.name, backend=self.backend):
            raise ConfigError("comm=ideal has no channel fields: use comm=limited to set them")
        return self

    def tag(self) -> str:
        """Short name of the channel for setting names, e.g. `comm-r10-d5-p0.2`."""
        hops = "h" if self.range_metric == "hops" else ""
        parts = ["comm", f"r{'inf' if self.range is None else self.range}{hops}", f"d{self.delay}",
                 f"p{self.loss:g}"]  # fmt: skip
        if self.relay:
            parts.append("relay")
        if self.bandwidth is not None:
            parts.append(f"bw{self.bandwidth}")
        if self.claim_ttl != CommConfig.claim_ttl:
            parts.append(f"ttl{self.claim_ttl}")
        if self.resync != CommConfig.resync:
            parts.append(f"sync{self.resync}")
        return "-".join(parts)


@COMMS.register
@dataclass
class LimitedComm(CommConfig):
    """`comm=limited`: per-robot maps over the limited, delayed, lossy channel (the fields)."""

    name: str = "limited"


# ------------------------------------- the allocator group: its registry and `nearest` (goals.py)
# The `allocator` group: `nearest` here, the frontier allocators in vorl_trl.allocation.
ALLOCATORS = Registry("allocator")


@ALLOCATORS.register
@dataclass
class NearestAllocatorConfig:
    """`allocator=nearest`: `NearestFrontierGoals` (Manhattan-nearest frontier)."""

    name: str = "nearest"

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.env.goals.NearestFrontierGoals")

