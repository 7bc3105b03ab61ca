"""Nothing lost, nothing silently wrong (`vorl-eval`): run dirs of earlier runs refused, locks,
notes, map metadata, sweeps checked job by job, and a preset killed half-way then resumed."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_main import run_main

from vorl_trl.cli import evaluate as cli
from vorl_trl.cli import report as report_cli
from vorl_trl.env import EnvConfig, NearestFrontierGoals, World
from vorl_trl.evaluation.rollout import rollout
from vorl_trl.execution.base import RandomExecutor
from vorl_trl.execution.gate import GATE_FEATURES, load_gate
from vorl_trl.training.gate_fit import save_gate

REPO = Path(__file__).resolve().parents[2]
TINY = ["env=tiny", "runs=2", "progress=false", "executor=random", "allocator=nearest"]


def _main(monkeypatch, capsys, *argv: str) -> tuple[int, str, str]:
    return run_main(monkeypatch, capsys, "vorl-eval", cli.main, *argv)


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def test_rundir__a_finished_run_dir_is_refused_unless_overwrite(monkeypatch, capsys, tmp_path):
    run = tmp_path / "run"
    assert _main(monkeypatch, capsys, *TINY, f"hydra.run.dir={run}")[0] == 0
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    code, _, err = _main(monkeypatch, capsys, *TINY, "seed=10001", f"hydra.run.dir={run}")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "already holds results.csv" in err and f"resume={run}" in err and "overwrite=true" in err
    after = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    assert before == after  # config.yaml, results and Hydra's files untouched
    code, _, err = _main(
        monkeypatch, capsys, *TINY, "seed=10001", "overwrite=true", f"hydra.run.dir={run}"
    )
    assert code == 0, err
    assert "seed: 10001" in (run / "config.yaml").read_text()


def test_rundir__a_second_process_into_a_locked_dir_fails_at_once(monkeypatch, capsys, tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from vorl_trl.cli import rundir; "
         f"rundir.claim(__import__('pathlib').Path({str(run)!r})); print('held', flush=True); "
         "time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, env=_env(),
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        start = time.perf_counter()
        code, _, err = _main(monkeypatch, capsys, *TINY, f"hydra.run.dir={run}")
        assert time.perf_counter() - start < 10
        assert code == 2 and len(err.strip().splitlines()) == 1
        assert "in use by another process" in err and f"pid {holder.pid}" in err
        assert sorted(p.name for p in run.iterdir()) == [".vorl.lock"]
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone (killed, no clean-up): its lock went with it
    assert _main(monkeypatch, capsys, *TINY, f"hydra.run.dir={run}")[0] == 0


def test_notes__record_beyond_runs_and_a_cold_gate_checkpoint_are_said(
    monkeypatch, capsys, tmp_path
):
    code, _, err = _main(monkeypatch, capsys, *TINY, "record=10", "env.max_steps=5",
                         f"hydra.run.dir={tmp_path / 'a'}")  # fmt: skip
    assert code == 0 and "note: record=10 but runs=2: 2 episodes recorded" in err
    gate = tmp_path / "gate.pt"
    save_gate(gate, torch.zeros(len(GATE_FEATURES)), torch.zeros(()), {})
    code, _, err = _main(monkeypatch, capsys, *TINY, "executor=hybrid", "gate=cold_static",
                         f"gate.checkpoint={gate}", "env.max_steps=5", f"hydra.run.dir={tmp_path / 'b'}")  # fmt: skip
    assert code == 0 and f"note: gate.checkpoint={gate} is ignored" in err


def test_maps__closed_cells_are_said_and_recorded_with_the_real_size(monkeypatch, capsys, tmp_path):
    path = tmp_path / "split.map"
    path.write_text(
        "type octile\nheight 8\nwidth 10\nmap\n.@........\n@@........\n" + "..........\n" * 6
    )
    run = tmp_path / "run"
    code, _, err = _main(monkeypatch, capsys, *TINY, f"env.map={path}", f"hydra.run.dir={run}")
    assert code == 0, err
    assert "1 free cells outside its largest connected component closed" in err
    entry = next(iter(json.loads((run / "metrics.json").read_text())["settings"].values()))
    assert entry["map"] == {"map": str(path), "height": 8, "width": 10, "closed_free_cells": 1}
    resolved = (run / "config.yaml").read_text()
    assert (
        "  size: 10\n" in resolved and "  height: 8\n" in resolved and "  width: 10\n" in resolved
    )


def test_random_executor__world_k_does_not_depend_on_the_batch():
    cfg = EnvConfig(size=12, robots=2, dynamic_obstacles=2, max_steps=30)
    one = World(cfg, batch_size=1, seed=10_000, world_offset=2)
    four = World(cfg, batch_size=4, seed=10_000)
    r1 = rollout(one, NearestFrontierGoals(), RandomExecutor(7), record=1, progress=False)
    r4 = rollout(four, NearestFrontierGoals(), RandomExecutor(7), record=3, progress=False)
    assert r1.steps[0] == r4.steps[2]
    for key in ("actions", "robot_pos", "known"):
        assert np.array_equal(r1.records[0][key], r4.records[2][key]), key
    other = World(cfg, batch_size=1, seed=10_000, world_offset=2)
    r_other = rollout(other, NearestFrontierGoals(), RandomExecutor(8), record=1, progress=False)
    assert not np.array_equal(r1.records[0]["actions"], r_other.records[0]["actions"])


def test_gate_file__atomic_with_a_digest_and_no_stray_temp_file(tmp_path):
    path = tmp_path / "gates" / "gate.pt"
    w = torch.linspace(-1, 1, len(GATE_FEATURES))
    save_gate(path, w, torch.tensor(0.25), {"note": "x"})
    save_gate(path, w * 2, torch.tensor(0.5), {"note": "y"})  # replaces it
    assert sorted(p.name for p in path.parent.iterdir()) == ["gate.pt"]
    w2, b2, meta = load_gate(path)
    assert torch.equal(w2, w * 2) and float(b2) == 0.5 and meta == {"note": "y"}
    raw = bytearray(path.read_bytes())
    at = bytes(raw).find((w * 2).numpy().tobytes())
    raw[at + 1] ^= 0x7F
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="digest"):
        load_gate(path)


def test_sweep__a_bad_point_fails_before_the_first_job_and_report_lists_every_job(
    monkeypatch, capsys, tmp_path
):
    sweep = tmp_path / "sweep"
    code, _, err = _main(monkeypatch, capsys, "-m", *TINY, "env.p_occ=0.3,1.5,0.2",
                         f"hydra.sweep.dir={sweep}")  # fmt: skip
    assert code == 2 and "job env.p_occ=1.5" in err and not sweep.exists()
    code, _, err = _main(monkeypatch, capsys, "-m", *TINY, "env.max_steps=5", "env.p_occ=0.3,0.2",
                         f"hydra.sweep.dir={sweep}")  # fmt: skip
    assert code == 0, err
    jobs = json.loads((sweep / "jobs.json").read_text())["jobs"]
    assert [j["overrides"][-1] for j in jobs] == ["env.p_occ=0.3", "env.p_occ=0.2"]
    # a job that never started (a sweep killed before it): listed by vorl-report all the same
    jobs.append({"job": "2", "overrides": [*jobs[1]["overrides"][:-1], "env.p_occ=0.1"]})
    (sweep / "jobs.json").write_text(json.dumps({"jobs": jobs}))
    monkeypatch.setattr(sys, "argv", ["vorl-report", str(sweep)])
    report_cli.main()
    assert "3 jobs: 2 ok, 0 damaged, 0 missing, 1 not started; 2 result rows" in capsys.readouterr().out
    with open(sweep / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["ok", "ok", "not started"]


# ------------------------------------------------------------------ a preset killed half-way
PRESET = ["+experiment=smoke", "runs=8", "env.max_steps=40", "progress=false"]


def _comparable(run: Path) -> tuple[list[dict], dict]:
    """results.csv rows and metrics.json without the wall-clock times (which no rerun repeats)."""
    with open(run / "results.csv") as fh:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]

    def strip(obj):
        if isinstance(obj, dict):
            return {k: strip(v) for k, v in obj.items() if "wall" not in k}
        if isinstance(obj, list):
            return [strip(v) for v in obj]
        return obj

    return rows, strip(json.loads((run / "metrics.json").read_text()))


def test_preset__killed_after_two_settings_resumes_to_the_uninterrupted_results(
    monkeypatch, capsys, tmp_path
):
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vorl_trl.cli.evaluate", *PRESET, f"hydra.run.dir={killed}"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=_env(),
    )  # fmt: skip
    for line in proc.stdout:
        if line.startswith("vorl-eval: [2/4]"):
            proc.send_signal(signal.SIGKILL)
            break
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = sorted(p.name for p in (killed / "settings").glob("*.json"))
    assert 2 <= len(done) < 4 and not (killed / "results.csv").exists()
    kept = {name: (killed / "settings" / name).read_bytes() for name in done}
    # a plain rerun into the dir is refused; resume= runs only the settings not done
    assert _main(monkeypatch, capsys, *PRESET, f"hydra.run.dir={killed}")[0] == 2
    code, out, err = _main(monkeypatch, capsys, *PRESET, f"resume={killed}")
    assert code == 0, err
    assert out.count("(kept from the earlier run)") == len(done)
    assert all((killed / "settings" / n).read_bytes() == b for n, b in kept.items())
    whole = tmp_path / "whole"
    assert _main(monkeypatch, capsys, *PRESET, f"hydra.run.dir={whole}")[0] == 0
    assert _comparable(killed) == _comparable(whole)
    episodes = sorted(p.relative_to(whole) for p in (whole / "episodes").rglob("*.npz"))
    assert episodes == sorted(p.relative_to(killed) for p in (killed / "episodes").rglob("*.npz"))


def test_preset__resume_with_another_config_is_refused(monkeypatch, capsys, tmp_path):
    run = tmp_path / "run"
    argv = ["+experiment=smoke", "runs=2", "env.max_steps=10", "progress=false"]
    assert _main(monkeypatch, capsys, *argv, f"hydra.run.dir={run}")[0] == 0
    code, _, err = _main(monkeypatch, capsys, *argv, "seed=10007", f"resume={run}")
    assert code == 2 and "was made with another config: seed (10000 -> 10007)" in err


def test_preset__disk_full_mid_run_is_one_line_and_keeps_the_finished_settings(
    monkeypatch, capsys, tmp_path
):
    import errno
    import importlib

    files = importlib.import_module("vorl_trl.evaluation.files")  # the module, not the function
    real, writes = files.atomic_write, []

    def full_on_the_second_setting(path, text):
        if Path(path).parent.name == "settings":
            writes.append(path)
            if len(writes) == 2:
                raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, text)

    run = tmp_path / "run"
    argv = ["+experiment=smoke", "runs=2", "env.max_steps=10", "progress=false"]
    monkeypatch.setattr(files, "atomic_write", full_on_the_second_setting)
    code, _, err = _main(monkeypatch, capsys, *argv, f"hydra.run.dir={run}")
    assert code == 1 and len(err.strip().splitlines()) == 1, err
    assert "No space left on device" in err and f"resume={run}" in err and "Traceback" not in err
    assert len(list((run / "settings").glob("*.json"))) == 1
    monkeypatch.setattr(files, "atomic_write", real)
    code, out, err = _main(monkeypatch, capsys, *argv, f"resume={run}")
    assert code == 0 and out.count("(kept from the earlier run)") == 1, err
