"""Training curve of a `vorl-train` run from its metrics.json (matplotlib, no event logs).

python -m vorl_trl.training.curves RUN_DIR/metrics.json OUT.png
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

PANELS = (
    ("train/reward", "reward per robot-step"),
    ("train/entropy", "policy entropy"),
    ("train/explained_variance", "explained variance"),
    ("eval/coverage", "eval coverage (deterministic)"),
    ("eval/success_rate", "eval success rate"),
    ("time/frames_per_s", "agent-frames / s"),
)


# vorl-train-dhc (DHC / PICO by DQN)
DQN_PANELS = (
    ("train/reward", "reward per robot-step (DHC's)"),
    ("train/loss_td", "TD loss (Huber)"),
    ("train/stage", "curriculum stage"),
    ("train/stage_pass_rate", "stage pass rate (episode SR)"),
    ("train/priority_accuracy", "PICO: priority accuracy"),
    ("time/frames_per_s", "agent-frames / s"),
)


def plot_training_curve(metrics: str | Path, out: str | Path, title: str | None = None,
                        panels: tuple = PANELS, mark_frames: int | None = None) -> Path:  # fmt: skip
    """A 2x3 grid of the `panels` keys against agent-frames (a dashed line at `mark_frames`,
    the shipped checkpoint, when given); returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    history = json.loads(Path(metrics).read_text())["history"]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), constrained_layout=True)
    for ax, (key, label) in zip(axes.flat, panels, strict=True):
        rows = [h for h in history if key in h]
        ax.plot([h["frames"] / 1e6 for h in rows], [h[key] for h in rows],
                marker="o" if key.startswith("eval/") else None, lw=1)  # fmt: skip
        if mark_frames is not None:
            ax.axvline(mark_frames / 1e6, color="k", ls="--", lw=0.8)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("agent-frames (M)")
        ax.grid(alpha=0.3)
    fig.suptitle(title or "vorl-train: PPO, reactive policy")
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    plot_training_curve(sys.argv[1], sys.argv[2], *sys.argv[3:4])
