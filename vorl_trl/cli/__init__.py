"""Command-line entry points (the only package that imports Hydra).

Importing this package sets the OpenMP wait policy when, and only when, this process runs one
of the commands below; a program that imports `vorl_trl` keeps its own. Idle OpenMP threads of
torch and numba spin for a while by default. That is fastest for a process that has the cores
to itself, and 5x slower for two processes sharing 2 cores (measured: two evaluations side by
side). Evaluations run beside other work, so their threads sleep when idle (PASSIVE);
`vorl-train` (a job that owns its `threads=` cores) keeps libgomp's default: passive threads
cost it 40 % of its frames/s. An OMP_WAIT_POLICY set in the environment wins. It must be set
before torch is imported, hence here, before any command module loads.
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
}
USER_OMP_WAIT_POLICY = os.environ.get("OMP_WAIT_POLICY")  # None: the commands' own choice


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


def set_omp_wait_policy(command: str | None) -> None:
    """PASSIVE for every command but `vorl-train`, unless the environment sets a policy."""
    if command is not None and command != "vorl-train":
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


set_omp_wait_policy(running_command())
