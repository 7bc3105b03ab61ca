"""`vorl-eval`: smoke test on a tiny world, and one-line failures for bad input."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from vorl_trl.cli import evaluate as cli
from vorl_trl.env import EnvConfig
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation import RESULTS_COLUMNS, EvalConfig, prepare, read_episode
from vorl_trl.evaluation.components import ALLOCATORS, EXECUTORS

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "conf"
TINY = ["env=tiny", "runs=3", "progress=false", "executor=random", "allocator=nearest"]


def _run_cli(*overrides: str, run_dir: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "vorl_trl.cli.evaluate", *overrides, f"hydra.run.dir={run_dir}"]
    return subprocess.run(
        cmd, capture_output=True, text=True, env=env, timeout=120, cwd=run_dir.parent
    )


def _main_in_process(monkeypatch, capsys, *argv: str) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["vorl-eval", *argv])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    return exc.value.code, capsys.readouterr().err


def test_evaluate__smoke_writes_every_output_file(tmp_path):
    run_dir = tmp_path / "run"
    proc = _run_cli(*TINY, "record=2", run_dir=run_dir)
    assert proc.returncode == 0, proc.stderr
    with open(run_dir / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and tuple(rows[0]) == RESULTS_COLUMNS
    row = rows[0]
    assert row["setting"] == "s12_n2_d2_nearest_random"
    assert (row["map_size"], row["robots"], row["dynamic_obstacles"], row["runs"]) == (
        "12",
        "2",
        "2",
        "3",
    )
    assert (row["allocator"], row["executor"], row["gate"], row["device"]) == (
        "nearest",
        "random",
        "none",
        "cpu",
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert len(metrics["settings"][row["setting"]]["episodes"]) == 3
    resolved = OmegaConf.load(run_dir / "config.yaml")
    assert resolved.env.size == 12 and resolved.env.max_steps == 40 and resolved.seed == 10_000
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    assert "vorl-trl" in (run_dir / "version.txt").read_text()
    # one line on stdout, the same in the job's log (with its time)
    (line,) = proc.stdout.splitlines()
    assert line.startswith("vorl-eval 0.1.0: s12_n2_d2_nearest_random runs=3")
    assert line in (run_dir / "evaluate.log").read_text()
    for k in range(2):
        arrays, m = read_episode(run_dir / "episodes" / row["setting"] / f"episode_{k}.npz")
        assert arrays["actions"].shape[0] == m["steps"] <= 40
        assert arrays["robot_pos"].dtype == np.int16


def test_evaluate__invalid_value_fails_with_one_line_and_exit_2(tmp_path):
    proc = _run_cli(*TINY, "env.p_occ=1.5", run_dir=tmp_path / "bad")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vorl-eval: error:") and "p_occ" in lines[0]
    assert not (tmp_path / "bad" / "results.csv").exists()


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        (
            "env.sizee=3",
            ["'env.sizee'", "size", "robots", "dynamic_obstacles", "p_occ", "max_steps"],
        ),
        ("runz=3", ["'runz'", "runs", "seed", "record", "device"]),
        ("env.reward.goall=1", ["goal", "collision"]),
        ("+env.foo=1", ["'env.foo'", "size"]),
        ("executor.foo=1", ["'executor.foo'", "name"]),
        ("env.size=abc", ["env.size", "abc"]),
    ],
)
def test_evaluate__typo_fails_at_start_up_listing_valid_keys(
    monkeypatch, capsys, override, expected
):
    code, err = _main_in_process(monkeypatch, capsys, *TINY, override)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("vorl-eval: error:")
    for word in expected:
        assert word in err, (word, err)


def test_evaluate__unknown_group_option_lists_the_valid_ones(monkeypatch, capsys):
    code, err = _main_in_process(monkeypatch, capsys, *TINY, "executor=foo")
    assert code == 2 and "executor=foo" in err and "random" in err and "_schema" not in err


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_evaluate__unavailable_device_fails_cleanly(monkeypatch, capsys, tmp_path):
    with pytest.raises(ConfigError, match="CUDA"):
        prepare(EvalConfig(runs=1, device="cuda", env=EnvConfig(size=12, robots=2)))
    code, err = _main_in_process(
        monkeypatch, capsys, *TINY, "device=cuda", f"hydra.run.dir={tmp_path}"
    )
    assert code == 2 and err.strip().splitlines() == [err.strip()] and "cuda" in err


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


@pytest.mark.parametrize(
    ("group", "option"),
    [(g, o) for g in ("env", "executor", "allocator") for o in _options(g)],
)
def test_config__every_group_option_composes_into_a_valid_typed_config(group, option):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("eval", overrides=[f"{group}={option}"])
    typed = OmegaConf.to_object(cfg)
    assert isinstance(typed, EvalConfig) and isinstance(typed.env, EnvConfig)
    typed.validate()
    assert typed.executor.name in EXECUTORS
    assert typed.allocator.name in ALLOCATORS
    if group != "env":
        assert getattr(typed, group).name == option  # yaml name <-> registry key


def test_evaluate__gate_on_an_ungated_executor_fails_at_start_up(monkeypatch, capsys):
    code, err = _main_in_process(monkeypatch, capsys, *TINY, "gate=warm_adapt")
    assert code == 2 and "gate=warm_adapt needs a gated executor" in err


@pytest.mark.parametrize("option", _options("gate"))
def test_config__every_gate_option_composes(option):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("eval", overrides=[f"gate={option}"])
    typed = OmegaConf.to_object(cfg)
    assert typed.gate.name == option
