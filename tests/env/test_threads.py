"""The kernels' thread pool: numba's workqueue layer, one worker per core the process may use."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# one parallel-sized step (PARALLEL_MIN worlds), then what the pool is
PROBE = """
import numba, torch
from vorl_trl.env import EnvConfig, World
from vorl_trl.env.kernels import PARALLEL_MIN
from vorl_trl.env.threads import kernel_threads
w = World(EnvConfig(size=8, robots=2, dynamic_obstacles=1), PARALLEL_MIN, seed=0)
w.step(torch.zeros(PARALLEL_MIN, 2, dtype=torch.long))
print(kernel_threads(), numba.threading_layer() if kernel_threads() > 1 else "serial")
"""


def probe(env: dict | None = None, cores: set[int] | None = None) -> list[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")} | (env or {})
    pin = (lambda: os.sched_setaffinity(0, cores)) if cores else None
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                         preexec_fn=pin, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores")
def test_threads__workqueue_layer_one_worker_per_allowed_core():
    assert probe() == [str(min(len(os.sched_getaffinity(0)), os.cpu_count())), "workqueue"]
    # pinned to one core (taskset -c N): one worker, the serial builds
    assert probe(cores={min(os.sched_getaffinity(0))}) == ["1", "serial"]


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores")
def test_threads__the_environment_wins():
    assert probe({"NUMBA_THREADING_LAYER": "omp", "NUMBA_NUM_THREADS": "2"}) == ["2", "omp"]


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores")
def test_threads__the_trainer_puts_the_kernels_on_torchs_omp_team():
    code = "from vorl_trl.training.ppo import _set_threads; _set_threads(2)\n" + PROBE
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2", "omp"]


# a tiny evaluation (`--version` and --help answer before the command sets any thread state)
EVAL_PROBE = """
import sys, tempfile, torch
from vorl_trl.cli import evaluate
sys.argv = ["vorl-eval", "env=tiny", "runs=1", "env.max_steps=2", "executor=random",
            "allocator=nearest", "progress=false", "hydra.run.dir=" + tempfile.mkdtemp()]
try:
    evaluate.main()
except SystemExit as exc:
    assert not exc.code, exc.code
print(torch.get_num_threads())
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs 2 cores to tell 1 thread from the default")
def test_evaluation_commands__run_one_torch_thread_unless_the_environment_says():
    def threads(extra: dict) -> str:
        env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"} | extra
        out = subprocess.run([sys.executable, "-c", EVAL_PROBE], env=env, capture_output=True,
                             text=True, timeout=300)  # fmt: skip
        assert out.returncode == 0, out.stderr
        return out.stdout.split()[-1]

    assert threads({}) == "1"
    assert threads({"OMP_NUM_THREADS": "2"}) == "2"
