"""The "Train your own TorchRL algorithm on this env" block of docs/howto/own-algorithm.md runs
as written: plain TorchRL (MultiAgentConvNet, MultiAgentMLP, MaskedCategorical on ("agents",
"action_mask"), ClipPPOLoss, GAE, Collector) on the public env, for its two iterations."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import torch

README = Path(__file__).resolve().parents[2] / "docs" / "howto" / "own-algorithm.md"
MARKER = "<!-- tutorial: tests/training/test_tutorial.py executes the python block below -->"


def tutorial_code() -> str:
    text = README.read_text(encoding="utf-8")
    assert MARKER in text
    block = re.search(r"```python\n(.*?)```", text.split(MARKER, 1)[1], re.S)
    return block.group(1)


def test_tutorial__readme_block_trains_two_iterations_with_plain_torchrl():
    code = tutorial_code()
    for name in ("MultiAgentConvNet", "MultiAgentMLP", "MaskedCategorical", "ClipPPOLoss",
                 "GAE", "Collector", '("agents", "action_mask")'):  # fmt: skip
        assert name in code, name
    # nothing of the project but its public env (and the optional shaping transform)
    imports = {m for m in re.findall(r"^from (vorl_trl\S*) import", code, re.M)}
    assert imports <= {"vorl_trl.env", "vorl_trl.training"}
    assert "vorl_trl.training.ppo" not in code and "EpomPolicy" not in code
    torch.manual_seed(0)
    scope: dict = {"__name__": "tutorial"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), scope)
    lines = out.getvalue().splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["iteration 0", "iteration 1"]
    data = scope["data"]  # the last batch
    assert data.batch_size == (scope["B"], scope["T"])
    # the actor sampled feasible moves only; GAE gave one advantage per robot-step
    mask, action = data["agents", "action_mask"], data["agents", "action"]
    assert mask.gather(-1, action.unsqueeze(-1)).all()
    advantage = data["advantage"]
    assert advantage.shape == (scope["B"], scope["T"], scope["N"], 1)
    assert torch.isfinite(advantage).all() and advantage.abs().sum() > 0
