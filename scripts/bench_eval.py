"""Agent-steps per second of whole evaluations beside POGEMA's own A* agents (a benchmark).

    .venv/bin/python scripts/bench_eval.py --pogema-python /path/to/pogema_venv/bin/python
    .venv/bin/python scripts/bench_eval.py --sizes 40 --pipelines hybrid astar_greedy --runs 100

Each pipeline runs as the command a user types, `vorl-eval <pipeline> env=<size> runs=<runs>`
(a fresh process: start-up, the numba cache load and every batched step count; Hydra's own
start-up does not, as `wall_s` does not hold it), and its figure is the agent-steps of the
rollout over its `wall_s`: el_all x runs x robots / wall_s (results.csv). POGEMA's reference is
`pogema.a_star_policy.BatchAStarAgent` on one world in POGEMA's own interpreter (it pins
numpy<2 and pydantic 1.x), partially observable (`observation_type="POMAPF"`, obs_radius 3,
density 0.3, `on_target="restart"`), episodes of the same T_max, timed for `--seconds`.
Everything of one call is measured in one sitting; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PIPELINES = {
    "hybrid": ["executor=hybrid", "allocator=coupled", "gate=warm_static"],
    "astar_greedy": ["executor=astar", "allocator=greedy"],
    "astar_coupled": ["executor=astar", "allocator=coupled"],
}
SETTINGS = {40: (["env=default"], 4, 320), 80: (["env=s80"], 16, 480)}  # overrides, robots, T_max

# Runs inside POGEMA's interpreter: BatchAStarAgent on one world, episodes of T_max steps.
_POGEMA_ASTAR = """
import json, sys, time
from pogema import GridConfig, pogema_v0
from pogema.a_star_policy import BatchAStarAgent
size, robots, t_max, seconds = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
steps, episodes, seed = 0, 0, 0
start = time.perf_counter()
while time.perf_counter() - start < seconds:
    env = pogema_v0(grid_config=GridConfig(size=size, num_agents=robots, density=0.3, obs_radius=3,
                                           observation_type="POMAPF", on_target="restart",
                                           max_episode_steps=t_max, seed=seed))
    obs, _ = env.reset()
    agent = BatchAStarAgent()
    done = False
    while not done and time.perf_counter() - start < seconds:
        obs, _, term, trunc, _ = env.step(agent.act(obs))
        steps += 1
        done = all(term) or all(trunc)
    episodes += 1
    seed += 1
elapsed = time.perf_counter() - start
import pogema
print(json.dumps({"pipeline": "pogema BatchAStarAgent " + pogema.__version__, "size": size,
                  "robots": robots, "episodes": episodes, "steps": steps, "wall_s": round(elapsed, 3),
                  "agent_steps_per_s": round(steps * robots / elapsed, 1)}))
"""


def bench_pogema_astar(python: str, size: int, robots: int, t_max: int, seconds: float) -> dict:
    """POGEMA's A* agents' agent-steps/s, measured in POGEMA's interpreter `python`."""
    out = subprocess.run(
        [python, "-c", _POGEMA_ASTAR, str(size), str(robots), str(t_max), str(seconds)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_pipeline(name: str, size: int, runs: int, extra: list[str]) -> dict:
    """One `vorl-eval` run of pipeline `name`: agent-steps/s of its rollout."""
    overrides, robots, _ = SETTINGS[size]
    exe = Path(sys.executable).with_name("vorl-eval")
    with tempfile.TemporaryDirectory(prefix="bench_eval_") as tmp:
        cmd = [str(exe), *PIPELINES[name], *overrides, f"runs={runs}", "progress=false",
               f"hydra.run.dir={tmp}", *extra]  # fmt: skip
        tic = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        process_s = time.perf_counter() - tic
        row = next(csv.DictReader(open(Path(tmp) / "results.csv")))
    wall = float(row["wall_s"])
    steps = float(row["el_all_mean"]) * int(row["runs"]) * int(row["robots"])
    return {"pipeline": name, "size": size, "robots": int(row["robots"]), "runs": int(row["runs"]),
            "el_all": float(row["el_all_mean"]), "sr": float(row["sr_mean"]),
            "wall_s": round(wall, 3), "process_s": round(process_s, 2),
            "agent_steps_per_s": round(steps / wall, 1)}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[40, 80], choices=sorted(SETTINGS))
    p.add_argument("--pipelines", nargs="+", default=list(PIPELINES), choices=list(PIPELINES))
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--pogema-python", default=None, metavar="PYTHON",
                   help="also time POGEMA's BatchAStarAgent with this interpreter")  # fmt: skip
    p.add_argument("--seconds", type=float, default=20.0, help="POGEMA's timing budget per size")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="an extra vorl-eval override for every pipeline")  # fmt: skip
    args = p.parse_args()
    results = []
    load = os.getloadavg()
    for size in args.sizes:
        ref = None
        if args.pogema_python:
            _, robots, t_max = SETTINGS[size]
            ref = bench_pogema_astar(args.pogema_python, size, robots, t_max, args.seconds)
            results.append(ref)
            print(json.dumps(ref), flush=True)
        for name in args.pipelines:
            r = bench_pipeline(name, size, args.runs, args.set)
            if ref is not None:
                r["x_pogema_astar"] = round(r["agent_steps_per_s"] / ref["agent_steps_per_s"], 2)
            results.append(r)
            print(json.dumps(r), flush=True)
    print(json.dumps({"results": results, "loadavg_before": [round(x, 2) for x in load],
                      "loadavg_after": [round(x, 2) for x in os.getloadavg()]}))  # fmt: skip


if __name__ == "__main__":
    main()
