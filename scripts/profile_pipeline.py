"""CPU-time profile of one `vorl-eval` run (where the pipeline's time goes).

    taskset -c 1 python scripts/profile_pipeline.py executor=hybrid allocator=coupled runs=100 \
        env.dynamic_obstacles=32 [--out prof.pstats] [--top 40]

cProfile with `time.process_time` as its clock (CPU time: steadier on a shared machine; the
profiler's per-call overhead inflates many small Python calls, so time a suspect alone before
trusting it). Prints the `vorl_trl` functions by cumulative time; the run dir is a temporary one.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time

from vorl_trl.cli.evaluate import main as eval_main


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("overrides", nargs="*")
    p.add_argument("--out", default=None, help="write the raw pstats here")
    p.add_argument("--top", type=int, default=40)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sys.argv = ["vorl-eval", *a.overrides, "progress=false", f"hydra.run.dir={tmp}/run"]
        prof = cProfile.Profile(time.process_time)
        prof.enable()
        try:
            eval_main()
        except SystemExit as exit_:
            if exit_.code not in (0, None):
                raise
        prof.disable()
    stats = pstats.Stats(prof)
    if a.out:
        stats.dump_stats(a.out)
    stats.sort_stats("cumulative").print_stats("vorl_trl", a.top)


if __name__ == "__main__":
    main()
