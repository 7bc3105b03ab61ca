"""`vorl-train`: the smoke contract (train, then resume in the same run dir) and bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from vorl_trl.cli import train as cli

REPO = Path(__file__).resolve().parents[2]
CONTRACT = [
    "env.size=16", "env.robots=4", "env.dynamic_obstacles=2",
    "collector.total_frames=4096", "collector.frames_per_batch=1024",
]  # fmt: skip


def _run_cli(*overrides: str, run_dir: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "vorl_trl.cli.train", *overrides, f"hydra.run.dir={run_dir}"]
    return subprocess.run(
        cmd, capture_output=True, text=True, env=env, timeout=180, cwd=run_dir.parent
    )


def _scalar_tags(run_dir: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags: set[str] = set()
    for events in (run_dir / "tb").rglob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    return tags


def test_train_cli__smoke_contract_then_resume(tmp_path):
    run_dir = tmp_path / "run"
    proc = _run_cli(*CONTRACT, run_dir=run_dir)
    assert proc.returncode == 0, proc.stderr[-2000:]
    ckpt = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["frames"] == 4096 and ckpt["config"]["env"]["size"] == 16
    assert {"policy", "optimizer", "frames", "iteration", "config", "policy_config"} <= ckpt.keys()
    assert (run_dir / "config.yaml").is_file() and (run_dir / ".hydra" / "config.yaml").is_file()
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["summary"]["frames"] == 4096 and len(metrics["history"]) == 4
    tags = _scalar_tags(run_dir)
    for tag in ("train/approx_kl", "train/clip_fraction", "train/explained_variance",
                "train/reward", "train/goal_reach_rate", "eval/success_rate",
                "time/frames_per_s"):  # fmt: skip
        assert tag in tags, tag
    assert any(t.startswith("train/episode_reward") for t in tags) or "train/reward" in tags
    for tag in ("train/value_mean", "train/value_std", "train/advantage_mean",
                "train/advantage_std", "train/value_target_mean", "hparam/eval/success_rate"):
        assert tag in tags, tag  # fmt: skip
    if "train/episode_reward" in tags:
        assert "train/episode_length" in tags
    # stdout: the one summary line (no progress bar: stderr is not a terminal); the job's log
    assert proc.stdout.splitlines()[-1].startswith("vorl-train 0.1.0: frames=4096")
    assert "\r" not in proc.stderr and "frame/s" not in proc.stderr
    log = (run_dir / "train.log").read_text()
    assert "iteration 4: frames=4096" in log and "vorl-train 0.1.0: frames=4096" in log

    resume = run_dir / "checkpoints" / "last.pt"
    proc = _run_cli(*CONTRACT[:-2], "collector.total_frames=8192", "collector.frames_per_batch=1024",
                    f"resume={resume}", run_dir=run_dir)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    again = torch.load(resume, weights_only=True)
    assert again["frames"] == 8192 and again["iteration"] == 8
    step = lambda c: float(c["optimizer"]["state"][0]["step"])  # noqa: E731
    assert step(again) == 2 * step(ckpt)  # the same Adam state, continued
    history = json.loads((run_dir / "metrics.json").read_text())["history"]
    assert [h["frames"] for h in history] == [1024 * k for k in range(1, 9)]


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("collector.total_frame=5", "valid keys of collector"),
        ("policy.hiden=5", "valid keys of policy"),
        ("policy=nope", "policy=nope is not an option"),
        ("collector.frames_per_batch=1000", "frames_per_batch"),
    ],
)
def test_train_cli__bad_input_fails_with_one_line(
    monkeypatch, capsys, tmp_path, override, expected
):
    argv = ["vorl-train", override, f"hydra.run.dir={tmp_path / 'bad'}"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as exc:
        cli.main()
    err = capsys.readouterr().err
    assert exc.value.code == 2 and expected in err and err.count("\n") == 1, err


def test_bench_network__times_the_configured_network_and_bounds_training(capsys):
    from vorl_trl.cli.bench import main

    def run(hidden: int) -> dict:
        main(["--mode", "network", "--seconds", "0.1", "--set", f"policy.hidden={hidden}",
              "--set", "collector.num_envs=2", "--set", "ppo.minibatch_size=256",
              "--set", "ppo.epochs=3"])  # fmt: skip
        return json.loads(capsys.readouterr().out.strip().splitlines()[-1])

    small, large = run(16), run(64)
    assert small["parameters"] < large["parameters"]  # the overrides reach the network
    out = large
    assert (out["mode"], out["collect_step_robots"], out["minibatch"], out["epochs"]) == (
        "network", 2 * 64, 256, 3)  # fmt: skip
    per_frame_ms = out["forward_ms"] / 128 + 3 * out["forward_backward_ms"] / 256
    assert out["bound_agent_frames_per_s"] == pytest.approx(1e3 / per_frame_ms, rel=0.01)


def test_bench_train__reports_collection_and_update_throughput(capsys):
    from vorl_trl.cli.bench import main

    main(["--mode", "train", "--iterations", "2", "--set", "env.size=12", "--set", "env.robots=2",
          "--set", "env.dynamic_obstacles=1", "--set", "collector.frames_per_batch=256",
          "--set", "collector.num_envs=2"])  # fmt: skip
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["mode"] == "train" and out["iterations_timed"] == 1
    assert out["frames_per_iteration"] == 256
    total = 1 / (1 / out["collect_frames_per_s"] + 1 / out["update_frames_per_s"])
    assert out["agent_frames_per_s"] == pytest.approx(total, rel=0.05)
