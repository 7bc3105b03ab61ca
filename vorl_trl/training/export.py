"""Ship a `vorl-train` run as the package's default policy (vorl_trl/assets/).

    python -m vorl_trl.training.export RUN_DIR --command "vorl-train ..." [--acceptance FILE.json]
        [--checkpoint RUN_DIR/checkpoints/frames_<F>.pt]   # a kept checkpoint, not last.pt
    python -m vorl_trl.training.export RUN_DIR --command "vorl-train-dhc ..." --algo dhc

writes rl_policy.pt (weights, policy config, train config, frame counter; no optimizer state),
rl_policy.json (the command, frames, wall time, final training/eval metrics, config) and
rl_policy_curve.png (training curve from RUN_DIR/metrics.json).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vorl_trl.execution.policy import default_checkpoint
from vorl_trl.integrity import load_verified, save_atomic
from vorl_trl.training.curves import plot_training_curve


def sitting_walls(history: list[dict]) -> list[float]:
    """The wall seconds of each sitting of a run (`time/wall_s` restarts at every resume)."""
    return [h["time/wall_s"] for i, h in enumerate(history)
            if i + 1 == len(history) or history[i + 1]["time/wall_s"] < h["time/wall_s"]]  # fmt: skip


def export_run(run_dir: str | Path, command: str, out_dir: str | Path | None = None,
               acceptance: dict | None = None, checkpoint: str | Path | None = None) -> Path:  # fmt: skip
    """Write the three asset files from run_dir's checkpoints/last.pt, or from `checkpoint` (a
    kept `frames_<F>.pt` of the run: the record then reads the history up to its frames, and the
    curve marks them); returns the .pt path."""
    run_dir = Path(run_dir)
    out_pt = Path(out_dir) / "rl_policy.pt" if out_dir else default_checkpoint()
    out_pt.parent.mkdir(parents=True, exist_ok=True)
    ckpt = load_verified(Path(checkpoint) if checkpoint else run_dir / "checkpoints" / "last.pt")
    slim = {k: ckpt[k] for k in ("policy", "policy_config", "config", "frames", "iteration")}
    save_atomic(slim, out_pt)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    history = [h for h in metrics["history"] if h["frames"] <= ckpt["frames"]]
    sittings = sitting_walls(history)
    last_eval = next((h for h in reversed(history) if "eval/success_rate" in h), {})
    info = {
        "command": command,
        "frames": ckpt["frames"],
        "frames_unit": "agent-frames (robot-steps)",
        "iterations": ckpt["iteration"],
        "train_wall_s": round(sum(sittings), 1),
        "sittings": len(sittings),
        "last": history[-1] if history else {},
        "last_eval": {k: v for k, v in last_eval.items() if k.startswith("eval/")},
        "acceptance": acceptance or {},
        "config": ckpt["config"],
    }
    out_pt.with_suffix(".json").write_text(json.dumps(info, indent=1) + "\n")
    plot_training_curve(run_dir / "metrics.json", out_pt.with_name("rl_policy_curve.png"),
                        title=f"shipped reactive policy: {ckpt['frames'] / 1e6:.1f}M agent-frames",
                        mark_frames=ckpt["frames"] if checkpoint else None)  # fmt: skip
    return out_pt


def export_dqn_run(run_dir: str | Path, command: str, algo: str,
                   out_dir: str | Path | None = None) -> Path:  # fmt: skip
    """A `vorl-train-dhc` run as the shipped `executor=<algo>` checkpoint: <algo>_policy.pt
    (weights, net config, train config, counters; no optimizer, target net or buffer), .json
    (the command, frames, updates, wall time over all sittings, curriculum stages, last row) and
    _curve.png."""
    from vorl_trl.execution.dhc import default_checkpoint as dhc_checkpoint
    from vorl_trl.training.curves import DQN_PANELS

    run_dir = Path(run_dir)
    out_pt = Path(out_dir) / f"{algo}_policy.pt" if out_dir else dhc_checkpoint(algo)
    out_pt.parent.mkdir(parents=True, exist_ok=True)
    ckpt = load_verified(run_dir / "checkpoints" / "last.pt")
    if ckpt.get("algo") != algo:
        raise ValueError(f"{run_dir} trained algo={ckpt.get('algo')!r}, not {algo!r}")
    state = ckpt["state"]
    save_atomic({"policy": ckpt["policy"], "net_config": ckpt["net_config"], "config": ckpt["config"],
                 "algo": algo, "frames": state["frames"], "updates": state["updates"]}, out_pt)  # fmt: skip
    metrics = json.loads((run_dir / "metrics.json").read_text())
    history = metrics["history"]
    sittings = sitting_walls(history)
    info = {
        "command": command,
        "algo": algo,
        "frames": state["frames"],
        "frames_unit": "agent-frames (robot-steps)",
        "updates": state["updates"],
        "batches": state["batches"],
        "episodes": state["episodes"],
        "curriculum_stage": state["stage"],
        "curriculum_log": state["stage_log"],
        "train_wall_s": round(sum(sittings), 1),
        "sittings": len(sittings),
        "last": history[-1] if history else {},
        "config": ckpt["config"],
    }
    out_pt.with_suffix(".json").write_text(json.dumps(info, indent=1) + "\n")
    plot_training_curve(run_dir / "metrics.json", out_pt.with_name(f"{algo}_policy_curve.png"),
                        title=f"shipped {algo.upper()} executor: {state['frames'] / 1e6:.2f}M agent-frames, "
                        f"{state['updates']} updates", panels=DQN_PANELS)  # fmt: skip
    return out_pt


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("run_dir")
    p.add_argument("--command", required=True, help="the exact vorl-train command(s) of the run")
    p.add_argument("--out-dir", default=None, help="default: vorl_trl/assets/")
    p.add_argument("--acceptance", default=None, help="a JSON file of acceptance results to embed")
    p.add_argument("--algo", default=None, choices=["dhc", "pico"], help="a vorl-train-dhc run")
    p.add_argument(
        "--checkpoint",
        default=None,
        help="a kept checkpoint of the run to ship (default: its checkpoints/last.pt)",
    )
    a = p.parse_args(argv)
    if a.algo:
        print(export_dqn_run(a.run_dir, a.command, a.algo, a.out_dir))
        return
    acc = json.loads(Path(a.acceptance).read_text()) if a.acceptance else None
    print(export_run(a.run_dir, a.command, a.out_dir, acc, a.checkpoint))


if __name__ == "__main__":
    main()
