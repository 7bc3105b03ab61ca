"""`python -m vorl_trl`, `--version` and `--help` of every command, the OpenMP policy's scope."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from vorl_trl import __version__
from vorl_trl.__main__ import main as package_main
from vorl_trl.cli import COMMANDS, DESCRIPTIONS, running_command


def test_package_main__lists_every_command(capsys):
    package_main([])
    out = capsys.readouterr().out
    lines = out.splitlines()
    for command in COMMANDS:
        assert any(ln.split() and ln.split()[0] == command and ln.endswith(DESCRIPTIONS[command])
                   for ln in lines), command  # fmt: skip
    with pytest.raises(SystemExit) as exit_:
        package_main(["nope"])
    assert exit_.value.code == 2


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_commands__version_prints_the_package_version(command, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [command, "--version"])
    with pytest.raises(SystemExit) as exit_:
        package_main([command, "--version"])
    assert exit_.value.code in (0, None)
    assert capsys.readouterr().out.strip() == f"{command} {__version__}"


def _check_help(command: str, out: str) -> None:
    assert out.splitlines()[0] == f"{command}: {DESCRIPTIONS[command]}"
    assert "_schema" not in out and "allocator: auction, coupled" in out
    assert ("+experiment: " in out) == (command == "vorl-eval")


@pytest.mark.parametrize("command", ["vorl-eval", "vorl-train", "vorl-pretrain-gate", "vorl-probe"])
def test_hydra_commands__help_has_a_description_and_no_schema_options(command, monkeypatch, capsys):
    # in this process (a subprocess per command costs the imports each time); the entry path
    # through `python -m vorl_trl` is the subprocess test below
    monkeypatch.setattr(sys, "argv", [command, "--help"])
    with pytest.raises(SystemExit) as exit_:
        package_main([command, "--help"])
    assert exit_.value.code in (0, None)
    _check_help(command, capsys.readouterr().out)


def test_package_main__runs_a_hydra_command_in_a_fresh_interpreter():
    proc = subprocess.run(
        [sys.executable, "-m", "vorl_trl", "eval", "--help"], capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    _check_help("vorl-eval", proc.stdout)


def test_running_command__only_the_commands_themselves():
    py = sys.executable
    assert running_command([py, "/venv/bin/vorl-eval", "runs=4"]) == "vorl-eval"
    assert running_command([py, "-m", "vorl_trl.cli.train", "x=1"]) == "vorl-train"
    assert running_command([py, "-m", "vorl_trl", "bench"]) == "vorl-bench"
    assert running_command([py, "-u", "/x/vorl_trl/cli/pretrain_gate.py"]) == "vorl-pretrain-gate"
    assert running_command([py, "-m", "pytest"]) is None
    assert running_command([py, "my_trainer.py"]) is None
    assert running_command([py, "-c", "import vorl_trl"]) is None


def test_import__sets_no_thread_environment(tmp_path):
    # neither `import vorl_trl` nor a command sets OMP / numba variables (env.threads picks
    # numba's pool in code when a kernel first runs)
    keys = ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "NUMBA_THREADING_LAYER", "NUMBA_NUM_THREADS")
    env = {k: v for k, v in os.environ.items() if k not in keys}
    show = f"import os, vorl_trl.cli; print([os.environ.get(k) for k in {keys!r}])"
    code = "import vorl_trl, vorl_trl.cli.evaluate; " + show
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "[None, None, None, None]", out.stderr
    (tmp_path / "cli").mkdir()
    for name in ("evaluate", "bench", "mine"):
        script = tmp_path / "cli" / f"{name}.py"
        script.write_text(show + "\n")
        out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True)
        assert out.stdout.strip() == "[None, None, None, None]", (name, out.stderr)
