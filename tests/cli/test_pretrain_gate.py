"""Smoke test of `vorl-pretrain-gate` on a tiny config."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from vorl_trl.execution.gate import GATE_FEATURES, load_gate

ROOT = Path(__file__).resolve().parents[2]


def test_pretrain_gate__writes_a_loadable_checkpoint(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "vorl_trl.cli.pretrain_gate", "reactive=random", "worlds=3",
         "batches=1", "env.size=24", "env.robots=6", "env.dynamic_obstacles=16", "env.max_steps=120",
         f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    w, b, meta = load_gate(tmp_path / "gate_warm.pt")
    assert w.shape == (len(GATE_FEATURES),) and meta["pairs"] > 0
    assert meta["loss_after"] <= meta["loss_before"]
    summary = json.loads((tmp_path / "metrics.json").read_text())
    assert summary["pairs"] == meta["pairs"] and 0 < summary["positives"] < summary["pairs"]
