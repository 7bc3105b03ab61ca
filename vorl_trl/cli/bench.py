"""`vorl-bench`: environment throughput with random feasible actions (`--mode env`), the cost
of one reassignment round and one planner step (`--mode allocation`, default 80x80, 16 robots,
B = 100, split between BFS and the rest), or PPO training throughput on conf/train.yaml's
distribution, collection and update together and apart (`--mode train`: runs `vorl-train` for
`--iterations` batches in a temporary directory; `--set KEY=VALUE` passes overrides, e.g.
`--set threads=2`; the first iteration, which compiles, is left out of the means).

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

import torch

from vorl_trl import __version__
from vorl_trl.env import make_env
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.benchmarks import bench_allocation
from vorl_trl.memory import keep_freed_memory


def random_feasible(mask: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Uniform over the feasible actions: argmax of iid uniforms restricted to mask [..., 5]."""
    u = torch.rand(mask.shape, generator=generator, device=mask.device)
    return torch.where(mask, u, -1.0).argmax(-1)


def bench_env(
    size: int, robots: int, dynamic: int, batch: int, seconds: float, device: str, seed: int = 0,
    backend: str = "auto",
) -> dict:
    """Step the TorchRL env (auto-resetting finished worlds) for `seconds`; returns throughput."""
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


def _fail(message: str) -> None:
    print(f"vorl-bench: error: {message}", file=sys.stderr)
    sys.exit(2)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="vorl-bench", description=__doc__)
    p.add_argument("--version", action="version", version=f"vorl-bench {__version__}")
    p.add_argument("--mode", choices=("env", "allocation", "train"), default="env")
    p.add_argument("--iterations", type=int, default=6, help="train mode: PPO iterations")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="train mode: a vorl-train override (repeatable)")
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
    defaults = {"env": (40, 4, 8, 1024), "allocation": (80, 16, 16, 100)}[a.mode]
    for key, value in zip(("size", "robots", "dynamic", "batch"), defaults, strict=True):
        if getattr(a, key) is None:
            setattr(a, key, value)
    if a.mode == "allocation":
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
