"""Command-line entry points (the only package that imports Hydra).

Importing this package sets no thread state and no environment variable. The numba kernels
choose their own pool when they first run (`vorl_trl.env.threads`: numba's workqueue layer,
whose idle workers sleep, one worker per core this process may use); torch keeps its own
OpenMP pool and libgomp's default wait policy. An OMP_WAIT_POLICY, NUMBA_THREADING_LAYER or
NUMBA_NUM_THREADS set in the environment wins.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# console script -> module of vorl_trl.cli (pyproject.toml's [project.scripts])
COMMANDS = {
    "vorl-eval": "evaluate",
    "vorl-train": "train",
    "vorl-train-dhc": "train_dhc",
    "vorl-pretrain-gate": "pretrain_gate",
    "vorl-bench": "bench",
    "vorl-report": "report",
    "vorl-animate": "animate",
    "vorl-probe": "probe",
    "vorl-results": "results",
}
# one line each, for `python -m vorl_trl` (the Hydra commands' --help headers say the same)
DESCRIPTIONS = {
    "vorl-eval": "evaluate exploration methods on batched worlds (one setting, a sweep, or +experiment=NAME)",
    "vorl-train": "train the reactive exploration policy with TorchRL PPO",
    "vorl-train-dhc": "train the DHC or PICO executor with TorchRL DQN (algo=dhc|pico)",
    "vorl-pretrain-gate": "fit the warm-start gate on self-supervised rollouts",
    "vorl-bench": "time the env, one allocation round / planner step, or PPO training",
    "vorl-report": "summarise a sweep directory (vorl-eval -m ...) into summary.csv / summary.md",
    "vorl-animate": "render recorded episodes (vorl-eval ... record=K) as GIFs",
    "vorl-probe": "which branch is better for a robot, and how well the gate's feature sets predict it",
    "vorl-results": "publish a preset run into results/ and generate the docs' result pages from it",
}


def early_threads(argv: list[str]) -> None:
    """OMP/numba thread counts must be fixed before torch and numba load: oneDNN convolutions
    keep a 2-thread OpenMP team even after torch.set_num_threads(1) once the pool exists, and
    under a shared CPU every barrier of that team stalls. Reads `threads=` from the command line
    (conf/train.yaml's default is 1); an explicit OMP_NUM_THREADS in the environment wins."""
    value = "1"
    for token in argv:
        if token.startswith("threads="):
            value = token.split("=", 1)[1]
    if value.isdigit() and int(value) > 0:
        os.environ.setdefault("OMP_NUM_THREADS", value)
        os.environ.setdefault("NUMBA_NUM_THREADS", value)


def running_command(argv: list[str] | None = None) -> str | None:
    """The command this process runs: its console script (`vorl-eval`), `python -m
    vorl_trl.cli.evaluate`, `python -m vorl_trl eval` or `python .../cli/evaluate.py`; None
    when another program imports the package. `argv`: the interpreter's command line (default
    `sys.orig_argv`, whose first entry is the interpreter)."""
    argv = list(getattr(sys, "orig_argv", ["python", *sys.argv]) if argv is None else argv)
    by_module = {module: command for command, module in COMMANDS.items()}
    rest = iter(argv[1:])
    for token in rest:
        if token == "-m":
            module, after = next(rest, ""), next(rest, "")
            if module == "vorl_trl":
                name = after if after.startswith("vorl-") else "vorl-" + after
                return name if name in COMMANDS else None
            package, _, name = module.rpartition(".")
            return by_module.get(name) if package == "vorl_trl.cli" else None
        if token in ("-X", "-W", "--check-hash-based-pycs"):  # options that take a value
            next(rest, None)
        elif token == "-c" or not token.startswith("-"):
            script = Path(token)
            if script.name in COMMANDS:
                return script.name
            if script.suffix == ".py" and script.parent.name == "cli":
                return by_module.get(script.stem)
            return None
    return None
