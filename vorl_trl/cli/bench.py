"""`vorl-bench`: environment throughput with random feasible actions (`--mode env`), the cost
of one reassignment round and one planner step (`--mode allocation`, default 80x80, 16 robots,
B = 100, split between BFS and the rest), or PPO training throughput on conf/train.yaml's
distribution, collection and update together and apart (`--mode train`: runs `vorl-train` for
`--iterations` batches in a temporary directory; `--set KEY=VALUE` passes overrides, e.g.
`--set threads=2`; the first iteration, which compiles, is left out of the means), or the
policy network of that config alone (`--mode network`: its forward pass per collected step and
its forward + backward per update minibatch, and the agent-frames/s that training cannot
exceed with this network even if everything else were free).

The last line printed is one JSON object (see `--help`)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from vorl_trl import __version__
from vorl_trl.errors import ConfigError
from vorl_trl.memory import keep_freed_memory

if TYPE_CHECKING:
    import torch


def random_feasible(mask: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Uniform over the feasible actions: argmax of iid uniforms restricted to mask [..., 5]."""
    import torch

    u = torch.rand(mask.shape, generator=generator, device=mask.device)
    return torch.where(mask, u, -1.0).argmax(-1)


def bench_env(
    size: int, robots: int, dynamic: int, batch: int, seconds: float, device: str, seed: int = 0,
    backend: str = "auto",
) -> dict:
    """Step the TorchRL env (auto-resetting finished worlds) for `seconds`; returns throughput."""
    import torch

    from vorl_trl.env import make_env

    env = make_env(
        size=size,
        robots=robots,
        dynamic_obstacles=dynamic,
        batch_size=batch,
        seed=seed,
        device=device,
        backend=backend,
    )
    gen = torch.Generator(device=env.device).manual_seed(seed)
    td = env.reset()

    def one_step(td):
        td.set(("agents", "action"), random_feasible(td.get(("agents", "action_mask")), gen))
        _, td = env.step_and_maybe_reset(td)
        return td

    for _ in range(5):  # warm-up
        td = one_step(td)
    sync = torch.cuda.synchronize if env.device.type == "cuda" else (lambda: None)
    sync()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        td = one_step(td)
        steps += 1
    sync()
    elapsed = time.perf_counter() - start
    return {
        "size": size,
        "robots": robots,
        "dynamic": dynamic,
        "batch": batch,
        "device": str(env.device),
        "backend": env.world.backend,
        "steps": steps,
        "seconds": round(elapsed, 3),
        "env_steps_per_s": round(steps * batch / elapsed, 1),
        "agent_steps_per_s": round(steps * batch * robots / elapsed, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "torch_threads": torch.get_num_threads(),
        **_kernel_pool(),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "load_1min": round(os.getloadavg()[0], 2),
    }


def _kernel_pool() -> dict:
    """The numba kernels' workers and threading layer (after a first kernel call)."""
    import numba

    from vorl_trl.env.threads import kernel_threads

    return {"kernel_threads": kernel_threads(), "threading_layer": numba.threading_layer()}


# Runs inside POGEMA's own interpreter (it pins numpy<2 and pydantic 1.x): random actions, one world.
_POGEMA_SNIPPET = """
import json, sys, time
import numpy as np
from pogema import GridConfig, pogema_v0
size, robots, seconds = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
env = pogema_v0(grid_config=GridConfig(size=size, num_agents=robots, obs_radius=3, density=0.3,
                                       max_episode_steps=8 * size, seed=0, on_target="nothing"))
rng = np.random.default_rng(0)
env.reset()
steps, start = 0, time.perf_counter()
while time.perf_counter() - start < seconds:
    _, _, term, trunc, _ = env.step(rng.integers(0, 5, robots).tolist())
    steps += 1
    if all(term) or all(trunc):
        env.reset()
elapsed = time.perf_counter() - start
import pogema
print(json.dumps({"env": "pogema " + pogema.__version__, "size": size, "robots": robots,
                  "batch": 1, "agent_steps_per_s": round(steps * robots / elapsed, 1)}))
"""


def bench_pogema(python: str, size: int, robots: int, seconds: float) -> dict:
    """POGEMA's throughput measured in its own interpreter `python` (a separate venv)."""
    import subprocess

    out = subprocess.run(
        [python, "-c", _POGEMA_SNIPPET, str(size), str(robots), str(seconds)],
        capture_output=True, text=True, check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_train(iterations: int, overrides: list[str]) -> dict:
    """Mean frames/s of `vorl-train` over iterations 2..`iterations` (agent-frames)."""
    with tempfile.TemporaryDirectory() as tmp:
        args = [f"hydra.run.dir={tmp}", "eval.every_frames=0", "logger.tensorboard=false",
                "logger.progress_bar=false", "logger.checkpoint_every_frames=1_000_000_000",
                "eval.num_envs=1", "eval.max_steps=1", *overrides]  # fmt: skip
        fpb = 65_536
        for o in overrides:
            if o.startswith("collector.frames_per_batch="):
                fpb = int(o.split("=", 1)[1].replace("_", ""))
        args.append(f"collector.total_frames={iterations * fpb}")
        script = Path(__file__).with_name("train.py")
        done = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True)
        if done.returncode:
            raise SystemExit(f"vorl-bench: vorl-train failed: {done.stderr.strip().splitlines()[-1]}")
        metrics = json.loads(Path(tmp, "metrics.json").read_text())
    rows = metrics["history"][1:] or metrics["history"]

    def mean(key: str) -> float:
        return round(sum(r[key] for r in rows) / len(rows), 3)

    collect_s, update_s = mean("time/collect_s"), mean("time/update_s")
    frames = fpb  # every iteration collects exactly one batch
    return {
        "mode": "train",
        "overrides": overrides,
        "iterations_timed": len(rows),
        "frames_per_iteration": frames,
        "agent_frames_per_s": round(frames / (collect_s + update_s), 1),
        "collect_frames_per_s": round(frames / collect_s, 1),
        "update_frames_per_s": round(frames / update_s, 1),
        "collect_s": collect_s,
        "update_s": update_s,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(),
        "load_1min": round(os.getloadavg()[0], 2),
    }


def bench_network(overrides: list[str], seconds: float) -> dict:
    """The policy network of conf/train.yaml (with `overrides`) alone, on random inputs of its
    shapes, with the run's `threads`: a forward pass without gradients on one collection step
    (collector.num_envs x env.robots robot-steps), and forward + backward of a loss on both heads
    per update minibatch (ppo.minibatch_size). A training iteration of F frames runs the first F /
    step-size times and the second ppo.epochs x F / minibatch_size times, so
    `bound_agent_frames_per_s` is what training cannot exceed with this network on this
    machine, whatever the env, allocator, shaping, loss and optimizer cost."""
    import torch
    from hydra import compose, initialize_config_module
    from hydra.errors import HydraException

    from vorl_trl.cli.config import CONF_MODULE, typed_config
    from vorl_trl.cli.train import register_train_configs
    from vorl_trl.execution.policy import EpomPolicy
    from vorl_trl.training.ppo import _set_threads

    register_train_configs()
    try:
        with initialize_config_module(CONF_MODULE, version_base="1.3"):
            cfg = typed_config(compose("train", overrides=overrides))
    except HydraException as err:
        raise ConfigError(str(err).splitlines()[0]) from None
    cfg.validate()
    if cfg.threads:  # as start_run: threads=null leaves the pools as they are
        _set_threads(cfg.threads)
    net = EpomPolicy(cfg.policy)
    step, mb = cfg.collector.num_envs * cfg.env.robots, cfg.ppo.minibatch_size
    side, gen = cfg.policy.side, torch.Generator().manual_seed(0)

    def inputs(m: int) -> tuple[torch.Tensor, ...]:
        obs = torch.rand(m, cfg.policy.channels, side, side, generator=gen)
        return obs, torch.rand(m, 2, generator=gen) * 2 - 1, torch.ones(m, 5, dtype=torch.bool)

    step_in, mb_in = inputs(step), inputs(mb)

    def forward() -> None:
        with torch.no_grad():
            net(*step_in)

    def forward_backward() -> None:
        logits, value, _ = net(*mb_in)
        (logits.logsumexp(-1).sum() + value.sum()).backward()

    def per_call(fn) -> float:
        for _ in range(3):  # warm-up
            fn()
        calls, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds / 2 or calls < 3:
            fn()
            calls += 1
        return (time.perf_counter() - start) / calls

    fwd, fwd_bwd = per_call(forward), per_call(forward_backward)
    per_frame = fwd / step + cfg.ppo.epochs * fwd_bwd / mb
    return {
        "mode": "network",
        "overrides": overrides,
        "parameters": sum(q.numel() for q in net.parameters()),
        "threads": torch.get_num_threads(),
        "collect_step_robots": step,
        "forward_ms": round(fwd * 1e3, 3),
        "minibatch": mb,
        "epochs": cfg.ppo.epochs,
        "forward_backward_ms": round(fwd_bwd * 1e3, 3),
        "bound_agent_frames_per_s": round(1 / per_frame, 1),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(),
        "load_1min": round(os.getloadavg()[0], 2),
    }


def _fail(message: str) -> None:
    print(f"vorl-bench: error: {message}", file=sys.stderr)
    sys.exit(2)


def main(argv: list[str] | None = None) -> None:
    """`vorl-bench`; SIGTERM / Ctrl-C: one line, exit 143 / 130 (a timing prints at its end)."""
    from vorl_trl.cli.signals import run_interruptible

    run_interruptible("vorl-bench", lambda: _main(argv), lambda: None)


def _main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="vorl-bench", description=__doc__)
    p.add_argument("--version", action="version", version=f"vorl-bench {__version__}")
    p.add_argument("--mode", choices=("env", "allocation", "train", "network"), default="env")
    p.add_argument("--iterations", type=int, default=6, help="train mode: PPO iterations")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="train and network modes: a vorl-train override (repeatable)")
    p.add_argument("--size", type=int, default=None, help="40 (env), 80 (allocation)")
    p.add_argument("--robots", type=int, default=None, help="4 (env), 16 (allocation)")
    p.add_argument("--dynamic", type=int, default=None, help="8 (env), 16 (allocation)")
    p.add_argument("--batch", type=int, default=None, help="1024 (env), 100 (allocation)")
    p.add_argument("--allocator", default="coupled", help="allocation mode: registry name")
    p.add_argument("--warmup", type=int, default=60, help="allocation mode: steps before timing")
    p.add_argument("--repeats", type=int, default=5, help="allocation mode: timed repeats")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--backend", choices=("auto", "numba", "torch"), default="auto",
                   help="env mode: the world step's (auto: numba on the CPU, torch elsewhere)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pogema-python", default=None, metavar="PYTHON",
                   help="also time POGEMA (same size and agents, one world) with this interpreter")
    a = p.parse_args(argv)
    keep_freed_memory()
    for key, low in (("size", 2), ("robots", 1), ("dynamic", 0), ("batch", 1), ("iterations", 1),
                     ("warmup", 0), ("repeats", 1), ("seed", 0)):  # fmt: skip
        value = getattr(a, key)
        if value is not None and value < low:
            _fail(f"--{key} must be at least {low}, got --{key} {value}")
    if not 0 < a.seconds < float("inf"):
        _fail(f"--seconds must be a positive number, got --seconds {a.seconds}")
    if a.mode == "train":
        print(json.dumps(bench_train(a.iterations, a.set)))
        return
    if a.mode == "network":
        try:
            print(json.dumps(bench_network(a.set, a.seconds)))
        except ConfigError as err:
            _fail(str(err))
        return
    defaults = {"env": (40, 4, 8, 1024), "allocation": (80, 16, 16, 100)}[a.mode]
    for key, value in zip(("size", "robots", "dynamic", "batch"), defaults, strict=True):
        if getattr(a, key) is None:
            setattr(a, key, value)
    if a.mode == "allocation":
        from vorl_trl.evaluation.benchmarks import bench_allocation

        try:
            result = bench_allocation(a.size, a.robots, a.dynamic, a.batch, a.allocator,
                                      a.warmup, a.repeats, a.device, a.seed)
        except ConfigError as err:
            _fail(str(err))
        print(json.dumps(result))
        return
    try:
        result = bench_env(a.size, a.robots, a.dynamic, a.batch, a.seconds, a.device, a.seed,
                           a.backend)
    except ConfigError as err:
        _fail(str(err))
    if a.pogema_python:
        ref = bench_pogema(a.pogema_python, a.size, a.robots, a.seconds)
        print(json.dumps(ref))
        result["pogema_agent_steps_per_s"] = ref["agent_steps_per_s"]
        result["speedup_vs_pogema"] = round(result["agent_steps_per_s"] / ref["agent_steps_per_s"], 2)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
