"""`vorl-train` under faults: killed after a checkpoint and resumed (frames, Adam step and
TensorBoard continue without duplicates), SIGTERM writes a checkpoint, a non-finite loss stops
the run keeping the last good checkpoint, a corrupted checkpoint is refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from cli_main import run_main

from vorl_trl.cli import train as cli
from vorl_trl.errors import ConfigError
from vorl_trl.integrity import CorruptFile
from vorl_trl.training import ppo
from vorl_trl.training.config import CollectorConfig, LoggerConfig, TrainConfig, check_resume

REPO = Path(__file__).resolve().parents[2]
TINY = [
    "env.size=16", "env.robots=4", "env.dynamic_obstacles=2", "collector.frames_per_batch=1024",
    "collector.num_envs=4", "eval.num_envs=1", "eval.max_steps=8", "logger.progress_bar=false",
]  # fmt: skip


def _tiny(run_dir: Path, **over) -> TrainConfig:
    cfg = TrainConfig()
    cfg.env.size, cfg.env.robots, cfg.env.dynamic_obstacles = 16, 4, 2
    cfg.collector = CollectorConfig(
        total_frames=over.pop("total", 3072), frames_per_batch=1024, num_envs=4
    )
    cfg.eval.num_envs, cfg.eval.max_steps = 1, 8
    cfg.logger = LoggerConfig(tensorboard=over.pop("tensorboard", False), progress_bar=False)
    for key, value in over.items():
        setattr(cfg, key, value)
    return cfg


def _scalars(run_dir: Path, tag: str) -> list[int]:
    """Steps of `tag` as TensorBoard shows them (purged points dropped)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"))
    acc.Reload()
    return [e.step for e in acc.Scalars(tag)]


def test_checkpoint_every__scales_with_the_run():
    cfg = TrainConfig()
    assert cfg.checkpoint_every() == 2_000_000  # 50M frames: 10 % is 5M, capped at 2M
    cfg.collector.total_frames = 10_000_000
    assert cfg.checkpoint_every() == 1_000_000
    cfg.collector.total_frames = 4 * cfg.collector.frames_per_batch
    assert cfg.checkpoint_every() == cfg.collector.frames_per_batch  # at least one batch
    cfg.logger.checkpoint_every_frames = 7
    assert cfg.checkpoint_every() == 7


def _cli(monkeypatch, capsys, *argv: str) -> tuple[int, str]:
    code, _, err = run_main(monkeypatch, capsys, "vorl-train", cli.main, *argv)
    return code, err


def test_train__sigkill_after_a_checkpoint_then_resume_continues_without_duplicates(
    tmp_path, monkeypatch, capsys
):
    run = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    args = [*TINY, "collector.total_frames=5120", "logger.checkpoint_every_frames=2048"]
    proc = subprocess.Popen([sys.executable, "-m", "vorl_trl.cli.train", *args, f"hydra.run.dir={run}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)  # fmt: skip
    ckpt, metrics, deadline = (
        run / "checkpoints" / "last.pt",
        run / "metrics.json",
        time.time() + 120,
    )
    while time.time() < deadline and proc.poll() is None:  # a checkpoint and a point logged past it
        if ckpt.is_file() and metrics.is_file():
            frames = json.loads(metrics.read_text())["summary"]["frames"]
            if frames > torch.load(ckpt, weights_only=True)["frames"]:
                break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    saved = torch.load(ckpt, weights_only=True)["frames"]
    logged = _scalars(run, "train/reward")
    assert saved < 5120 and max(logged) > saved  # the killed run logged past its checkpoint

    # a new run into the dir is refused; resume=DIR continues there (in this process)
    code, err = _cli(monkeypatch, capsys, *args, f"hydra.run.dir={run}")
    assert code == 2 and "already holds checkpoints/last.pt" in err, err
    code, err = _cli(monkeypatch, capsys, *args, f"resume={run}")
    assert code == 0, err[-2000:]
    last = torch.load(ckpt, weights_only=True)
    assert last["frames"] == 5120 and last["iteration"] == 5
    assert float(last["optimizer"]["state"][0]["step"]) == 5 * 2  # 2 epochs x 1 minibatch each
    history = json.loads(metrics.read_text())["history"]
    assert [h["frames"] for h in history] == [1024 * k for k in range(1, 6)]
    assert _scalars(run, "train/reward") == [1024 * k for k in range(1, 6)]


def test_train__sigterm_writes_a_checkpoint_after_the_iteration(tmp_path, monkeypatch, capsys):
    real, calls = ppo._write_metrics, []

    def write_then_signal(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGTERM)  # arrives while the first iteration logs
        return out

    monkeypatch.setattr(ppo, "_write_metrics", write_then_signal)
    summary = ppo.train(_tiny(tmp_path), tmp_path)
    assert summary["interrupted"] == "SIGTERM" and summary["signal"] == signal.SIGTERM
    ckpt = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["frames"] == summary["frames"] == 1024 < 3072
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is given back
    # the command: exit 143 (128 + SIGTERM) and a line saying how to continue
    calls.clear()
    run = tmp_path / "cli"
    code, err = _cli(
        monkeypatch, capsys, *TINY, "collector.total_frames=3072", f"hydra.run.dir={run}"
    )
    assert code == 128 + signal.SIGTERM, err
    assert f"SIGTERM at frames=1024: checkpoint {run}/checkpoints/last.pt; resume={run}" in err


def test_train__sigterm_inside_a_numba_call_still_writes_the_checkpoint(tmp_path, monkeypatch):
    """A signal that lands while a numba kernel runs reaches Python as a SystemError whose
    cause is the handler's _Stop (seen on a real run): it stops the run as _Stop does."""
    real = ppo.collect

    def collect_then_signal(*args, **kwargs):
        batches = real(*args, **kwargs)
        yield next(batches)
        try:
            os.kill(os.getpid(), signal.SIGTERM)  # collecting: the handler raises _Stop here
        except ppo._Stop as err:  # what numba's dispatcher makes of it
            raise SystemError("CPUDispatcher(...) returned a result with an exception set") from err
        yield from batches

    monkeypatch.setattr(ppo, "collect", collect_then_signal)
    summary = ppo.train(_tiny(tmp_path), tmp_path)
    assert summary["interrupted"] == "SIGTERM"
    ckpt = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["frames"] == summary["frames"] == 1024
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    # any other error while collecting still propagates
    signals = ppo._Signals()
    signals.received = signal.SIGTERM
    assert not signals.stopped(SystemError("a kernel's own error"))
    assert signals.stopped(ppo._Stop())


def test_train__non_finite_gradient_stops_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    real, calls = torch.nn.utils.clip_grad_norm_, []

    def nan_on_the_third(params, max_norm):
        calls.append(1)
        norm = real(params, max_norm)
        return norm * float("nan") if len(calls) == 3 else norm  # iteration 2, first minibatch

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", nan_on_the_third)
    cfg = _tiny(tmp_path)
    cfg.logger.checkpoint_every_frames = 1024
    with pytest.raises(ppo.TrainingDiverged, match="non-finite gradient at iteration 2") as err:
        ppo.train(cfg, tmp_path)
    assert "last good checkpoint" in str(err.value) and "\n" not in str(err.value)
    ckpt = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["frames"] == 1024 and ckpt["iteration"] == 1
    assert all(torch.isfinite(t).all() for t in ckpt["policy"].values())


def test_train__a_corrupted_checkpoint_is_refused(tmp_path, monkeypatch, capsys):
    cfg = _tiny(tmp_path, total=1024)
    ppo.train(cfg, tmp_path)
    path = tmp_path / "checkpoints" / "last.pt"
    good = torch.load(path, weights_only=True)
    raw = bytearray(path.read_bytes())
    weight = good["policy"][
        "head.weight" if "head.weight" in good["policy"] else next(iter(good["policy"]))
    ]
    at = bytes(raw).find(weight.contiguous().numpy().tobytes()[:32])
    assert at > 0
    raw[at + 1] ^= 0x20
    raw[at + 2] ^= 0x11
    path.write_bytes(bytes(raw))
    with pytest.raises(CorruptFile, match="digest"):
        ppo.load_checkpoint(path)
    with pytest.raises(ConfigError, match="digest"):
        check_resume(_tiny(tmp_path, resume=str(path)))
    argv = ["vorl-train", *TINY, f"resume={path}", f"hydra.run.dir={tmp_path / 'next'}"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as exc:
        cli.main()
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "digest" in err, err
    assert not (tmp_path / "next").exists()
