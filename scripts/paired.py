"""Paired comparison of methods over the same worlds (dev tool for design choices).

    python scripts/paired.py --common env.dynamic_obstacles=64 runs=500 seed=20000 \
        --method A*="executor=astar allocator=coupled" --method H="executor=hybrid ..." [--ref A*]

Prints each method's SR (95 % CI) and, for every method, the paired SR difference against the
reference(s) (`--ref`, the better of several refs per world is NOT taken: each ref separately,
plus `max` of the refs' mean SR when several are given), with a 95 % CI (Student t).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from vorl_trl.cli.config import register_configs
from vorl_trl.evaluation.aggregate import summarize
from vorl_trl.evaluation.runner import run_setting

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def run(overrides: list[str], out: Path) -> dict[str, np.ndarray]:
    with initialize_config_dir(CONF, version_base="1.3"):
        cfg = OmegaConf.to_object(compose("eval", overrides=overrides + ["progress=false"]))
    tic = time.perf_counter()
    res = run_setting(cfg, out)
    eps = res.entry["episodes"]
    return {
        "success": np.array([e["success"] for e in eps], dtype=float),
        "el_all": np.array([e["el_all"] for e in eps], dtype=float),
        "planner_share": np.array([e.get("planner_share", np.nan) for e in eps], dtype=float),
        "wall": time.perf_counter() - tic,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--common", nargs="*", default=[])
    p.add_argument("--method", action="append", default=[], help="LABEL=overrides")
    p.add_argument("--ref", action="append", default=[])
    p.add_argument("--json", default=None)
    p.add_argument("--load", action="append", default=[], help="JSON of an earlier run: its methods join")
    a = p.parse_args()
    register_configs()
    results = {}
    for path in a.load:
        old = json.loads(Path(path).read_text())
        for label, succ in old["success"].items():
            results[label] = {"success": np.array(succ), "el_all": np.full(len(succ), np.nan),
                              "planner_share": np.full(len(succ), np.nan), "wall": 0.0}
    for m in a.method:
        label, ov = m.split("=", 1)
        r = run(a.common + shlex.split(ov), Path(tempfile.gettempdir()) / "paired" / label)
        results[label] = r
        s = summarize(r["success"])
        print(f"{label:>16}: SR {s['mean']:.3f} +- {s['ci95']:.3f}  EL_all {r['el_all'].mean():.1f}"
              f"  pi_plan {np.nanmean(r['planner_share']):.2f}  ({r['wall']:.0f}s)", flush=True)
        if a.json:  # after every method: a killed run keeps what it finished
            Path(a.json).write_text(json.dumps({"success": {k: v["success"].tolist() for k, v in results.items()}}))
    refs = a.ref or []
    rows = {}
    for label, r in results.items():
        for ref in refs:
            if ref == label:
                continue
            d = summarize(r["success"] - results[ref]["success"])
            rows[f"{label}-{ref}"] = d
            print(f"  {label} - {ref}: {d['mean']:+.3f} [{d['mean'] - d['ci95']:+.3f}, {d['mean'] + d['ci95']:+.3f}]")
    if a.json:
        Path(a.json).write_text(json.dumps({
            "common": a.common, "methods": a.method,
            "sr": {k: summarize(v["success"]) for k, v in results.items()},
            "paired": rows,
            "success": {k: v["success"].tolist() for k, v in results.items()},
        }, indent=1))


if __name__ == "__main__":
    sys.exit(main())
