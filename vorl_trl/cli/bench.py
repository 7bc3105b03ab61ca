"""`vorl-bench`: environment throughput with random feasible actions.

The last line printed is one JSON object (see `--help`)."""

from __future__ import annotations

import argparse
import json
import platform
import resource
import time

import torch

from vorl_trl.env import ConfigError, make_env


def random_feasible(mask: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Uniform over the feasible actions: argmax of iid uniforms restricted to mask [..., 5]."""
    u = torch.rand(mask.shape, generator=generator, device=mask.device)
    return torch.where(mask, u, -1.0).argmax(-1)


def bench_env(
    size: int, robots: int, dynamic: int, batch: int, seconds: float, device: str, seed: int = 0
) -> dict:
    """Step the TorchRL env (auto-resetting finished worlds) for `seconds`; returns throughput."""
    env = make_env(
        size=size,
        robots=robots,
        dynamic_obstacles=dynamic,
        batch_size=batch,
        seed=seed,
        device=device,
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
        "steps": steps,
        "seconds": round(elapsed, 3),
        "env_steps_per_s": round(steps * batch / elapsed, 1),
        "agent_steps_per_s": round(steps * batch * robots / elapsed, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "torch_threads": torch.get_num_threads(),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
    }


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


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="vorl-bench", description=__doc__)
    p.add_argument("--size", type=int, default=40)
    p.add_argument("--robots", type=int, default=4)
    p.add_argument("--dynamic", type=int, default=8)
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pogema-python", default=None, metavar="PYTHON",
                   help="also time POGEMA (same size and agents, one world) with this interpreter")
    a = p.parse_args(argv)
    try:
        result = bench_env(a.size, a.robots, a.dynamic, a.batch, a.seconds, a.device, a.seed)
    except ConfigError as err:
        raise SystemExit(f"vorl-bench: {err}") from None
    if a.pogema_python:
        ref = bench_pogema(a.pogema_python, a.size, a.robots, a.seconds)
        print(json.dumps(ref))
        result["pogema_agent_steps_per_s"] = ref["agent_steps_per_s"]
        result["speedup_vs_pogema"] = round(result["agent_steps_per_s"] / ref["agent_steps_per_s"], 2)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
