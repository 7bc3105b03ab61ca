"""Start-up: `--help`, `--version` and a config error answer without importing torch, TorchRL or
numba; a cold numba cache says so in one line."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import textwrap

import pytest

HEAVY = ("torch", "torchrl", "numba", "tensordict")

# console script module -> a command line with a config error, and the start of its message
COMMANDS = {
    "evaluate": (["runs=0"], "vorl-eval: error: runs must be at least 1"),
    "train": (["env.robots=0"], "vorl-train: error: env.robots"),
    "train_dhc": (["dqn.gamma=2"], "vorl-train-dhc: error: dqn.gamma"),
    "pretrain_gate": (["batches=0"], "vorl-pretrain-gate: error: batches"),
    "probe": (["horizon=0"], "vorl-probe: error: horizon"),
    "bench": (["--size", "1"], "vorl-bench: error: --size"),
    "animate": (["x.npz", "--cell", "0"], "vorl-animate: error: --cell 0"),
    "report": (["--no-such-flag"], "error"),
}

_PROBE = textwrap.dedent(
    """
    import contextlib, io, json, sys
    from vorl_trl.cli import {module} as cli
    out = []
    for argv in {argvs!r}:
        sys.argv = ["prog", *argv]
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            try:
                cli.main()
                code = 0
            except SystemExit as exc:
                code = exc.code
        out.append([code, stdout.getvalue(), stderr.getvalue()])
    heavy = [m for m in {heavy!r} if m in sys.modules]
    print(json.dumps({{"runs": out, "heavy": heavy}}))
    """
)


def _run_fresh(module: str, argvs: list[list[str]], **env) -> dict:
    """`vorl_trl.cli.<module>.main()` with each command line, in a fresh interpreter (its own
    sys.modules); their exit codes and output, and the heavy modules loaded by then."""
    code = _PROBE.format(module=module, argvs=argvs, heavy=HEAVY)
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
        env={**os.environ, **env},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("module", list(COMMANDS))
def test_startup__help_version_and_config_errors_import_no_torch(module):
    bad, message = COMMANDS[module]
    got = _run_fresh(module, [["--help"], ["--version"], bad])
    (help_code, help_out, _), (version_code, version_out, _), (bad_code, _, bad_err) = got["runs"]
    assert help_code == 0 and ("usage" in help_out.lower() or "== Config ==" in help_out)
    assert version_code == 0 and "0." in version_out
    assert bad_code == 2 and message in bad_err
    assert got["heavy"] == [], f"{module}: --help/--version/a bad config imported {got['heavy']}"


def test_startup__help_is_the_text_hydra_prints():
    # the fast --help composes once; Hydra's own (`_run` with --help) lists the groups through
    # the whole config store: both print the same text
    argv = ["executor=astar", "env.size=24", "--help"]
    fast = _run_fresh("evaluate", [argv])["runs"][0]
    code = textwrap.dedent(
        f"""
        import sys
        from vorl_trl.cli import evaluate
        sys.argv = ["vorl-eval", *{argv!r}]
        evaluate._run()
        """
    )
    hydra = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert fast[0] == 0 and "size: 24" in fast[1] and "name: astar" in fast[1]
    assert fast[1] == hydra.stdout


def test_startup__config_modules_agree_with_the_classes_they_name():
    # the evaluator reads `gated` and `stale_marks` from the configs (no class imported): the
    # classes must say the same
    from vorl_trl.execution.config import EXECUTORS

    for name, config in EXECUTORS.items():
        cls = config.associated_class()
        assert getattr(config, "gated", False) == getattr(cls, "gated", False), name
        assert getattr(config, "stale_marks", "passable") == cls.stale_marks, name
    from vorl_trl.cli import animate
    from vorl_trl.env import render

    assert animate.MAX_CELL == render.MAX_CELL


def test_startup__a_cold_kernel_cache_says_so_once(tmp_path, monkeypatch, capsys):
    from vorl_trl.env import kernels

    (tmp_path / "fresh_kernels.py").write_text(
        "import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    fresh = importlib.import_module("fresh_kernels")
    assert kernels.cold_kernels(("fresh_kernels",)) == ["fresh_kernels"]  # nothing on disk
    assert fresh.twice(2) == 4  # compiled (and cached)
    assert kernels.cold_kernels(("fresh_kernels",)) == []
    monkeypatch.setattr(kernels, "_noted", False)
    monkeypatch.setattr(kernels, "cold_kernels", lambda modules: ["vorl_trl.env.kernels"])
    kernels.note_cold_compile()
    kernels.note_cold_compile()
    err = capsys.readouterr().err
    assert err.count("compiling kernels (first run") == 1
    # the world's own kernels, once a world ran in this process, are not cold
    from vorl_trl.env import make_env

    make_env(size=8, robots=1, dynamic_obstacles=0, batch_size=1).rollout(2)
    monkeypatch.undo()
    assert kernels.cold_kernels() == []
