"""Env-step throughput with `comm=ideal` against `comm=limited`, in one sitting.

Both loops step one World with random feasible actions and reset its finished worlds; the
limited loop also steps the channel (and resets its rows). The two are timed in alternating
rounds so that they share the machine's load; the medians of the rounds are reported.

    python scripts/bench_comm.py                        # B = 1024, 40x40 / 4 robots / 8 obstacles
    python scripts/bench_comm.py --range 10 --delay 5 --loss 0.2 --rounds 3 --seconds 4
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import torch

from vorl_trl.env import EnvConfig, World
from vorl_trl.env.comm import CommChannel, CommConfig


def random_feasible(mask: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    u = torch.rand(mask.shape, generator=gen, device=mask.device)
    return torch.where(mask, u, -1.0).argmax(-1)


def run(world: World, channel: CommChannel | None, seconds: float,
        gen: torch.Generator) -> tuple[float, float]:  # fmt: skip
    """Agent-steps per second of `seconds` of stepping: per wall second and per CPU second of
    this process (all its threads; steadier than wall time on a loaded machine)."""
    sync = torch.cuda.synchronize if world.device.type == "cuda" else (lambda: None)
    sync()
    steps, start, cpu = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        running = ~world.done
        world.step(random_feasible(world.action_mask(), gen))
        if channel is not None:
            channel.step(world, running)
        finished = world.done
        if bool(finished.any()):
            world.reset(finished)
            if channel is not None:
                channel.reset(world, finished)
        steps += 1
    sync()
    done = steps * world.B * world.N
    return done / (time.perf_counter() - start), done / (time.process_time() - cpu)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=40)
    p.add_argument("--robots", type=int, default=4)
    p.add_argument("--dynamic", type=int, default=8)
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--range", type=int, default=10)
    p.add_argument("--delay", type=int, default=5)
    p.add_argument("--loss", type=float, default=0.2)
    p.add_argument("--relay", action="store_true")
    p.add_argument("--bandwidth", type=int, default=None)
    p.add_argument("--resync", type=int, default=CommConfig.resync)
    p.add_argument("--backend", default="auto")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--device", default="cpu")
    a = p.parse_args()
    env = EnvConfig(size=a.size, robots=a.robots, dynamic_obstacles=a.dynamic)
    comm = CommConfig(name="limited", range=a.range, delay=a.delay, loss=a.loss, relay=a.relay,
                      bandwidth=a.bandwidth, resync=a.resync, backend=a.backend)  # fmt: skip
    gen = torch.Generator(device=a.device).manual_seed(0)
    ideal_w = World(env, a.batch, seed=0, device=a.device)
    limited_w = World(env, a.batch, seed=0, device=a.device)
    channel = CommChannel(comm, limited_w, seed=0)
    channel.reset(limited_w)
    run(ideal_w, None, 1.0, gen)  # warm-up (numba compiles on first calls)
    run(limited_w, channel, 1.0, gen)
    ideal, limited, ideal_cpu, limited_cpu = [], [], [], []
    for _ in range(a.rounds):
        for rates, cpus, w, ch in ((ideal, ideal_cpu, ideal_w, None),
                                   (limited, limited_cpu, limited_w, channel)):  # fmt: skip
            wall, cpu = run(w, ch, a.seconds, gen)
            rates.append(wall)
            cpus.append(cpu)
    i, lim = statistics.median(ideal), statistics.median(limited)
    i_cpu, lim_cpu = statistics.median(ideal_cpu), statistics.median(limited_cpu)
    print(json.dumps({
        "size": a.size, "robots": a.robots, "dynamic": a.dynamic, "batch": a.batch,
        "comm": comm.tag(), "backend": channel.backend, "device": a.device,
        "ideal_agent_steps_per_s": round(i, 1), "limited_agent_steps_per_s": round(lim, 1),
        "ratio": round(lim / i, 3), "rounds": a.rounds, "seconds": a.seconds,
        "ideal_cpu_agent_steps_per_s": round(i_cpu, 1), "limited_cpu_agent_steps_per_s": round(lim_cpu, 1),
        "cpu_ratio": round(lim_cpu / i_cpu, 3),
        "ideal_rounds": [round(x) for x in ideal], "limited_rounds": [round(x) for x in limited],
        "torch_threads": torch.get_num_threads(), "load_average": os.getloadavg(),
        "machine": platform.machine(),
    }))  # fmt: skip


if __name__ == "__main__":
    main()
