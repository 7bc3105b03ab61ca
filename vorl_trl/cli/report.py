"""`vorl-report DIR`: summarise a sweep directory (`vorl-eval -m ...`, `vorl-train -m ...`) into
DIR/summary.csv and DIR/summary.md: every job listed as ok, damaged (the file and why), missing
or not started; an evaluation job's rows from its results.csv (one per setting), a training
job's final evaluation from its metrics.json. Jobs that differ only in their seed are aggregated
in DIR/seeds.csv (mean with a 95 % CI over the seeds; `--iqm`: the interquartile mean with a
stratified-bootstrap interval too). When DIR is an experiment's run dir (it holds
experiment.json), its tables and plots are rebuilt too.

    vorl-eval -m allocator=greedy,coupled env.dynamic_obstacles=8,32
    vorl-report multirun/eval/2026-01-01/12-00-00
    vorl-report multirun/train/2026-01-01/12-00-00 --iqm      # a sweep over seed=0,1,2,3,4

Exit code 0 when the files are written (each damaged job also said on stderr in one line), 2
when DIR cannot be summarised, 130 / 143 when interrupted (nothing written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vorl_trl import __version__

PROG = "vorl-report"


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 100 <= value <= 1_000_000:
        raise argparse.ArgumentTypeError(f"{value} is not in [100, 1000000]")
    return value


def _run(args: argparse.Namespace) -> None:
    from vorl_trl.evaluation.experiment import EXPERIMENT_FILE
    from vorl_trl.evaluation.report import ReportError, write_summary

    try:
        written, report = write_summary(args.dir, use_iqm=args.iqm, reps=args.bootstrap,
                                        seed_key=args.seed_key)  # fmt: skip
        if (args.dir / EXPERIMENT_FILE).is_file():
            from vorl_trl.evaluation.plots import render_plots
            from vorl_trl.evaluation.tables import render_tables

            written += render_tables(args.dir) + render_plots(args.dir)
    except (ReportError, ValueError, OSError) as err:
        print(f"{PROG}: error: {str(err).splitlines()[0]}", file=sys.stderr)
        sys.exit(2)
    for note in report.notes:
        print(f"{PROG}: note: {note}", file=sys.stderr)
    for r in report.damaged():
        print(f"{PROG}: damaged: job {r['job']}: {r['why']}", file=sys.stderr)
    counts = report.counts()
    rows = sum(r["status"] == "ok" for r in report.rows)
    print(f"{PROG}: {sum(counts.values())} jobs: " + ", ".join(f"{n} {s}" for s, n in counts.items())
          + f"; {rows} result rows -> " + ", ".join(str(p) for p in written))  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    from vorl_trl.cli.signals import run_interruptible

    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    parser.add_argument("dir", type=Path, help="a sweep dir (multirun/...) or a run dir")
    parser.add_argument(
        "--iqm",
        action="store_true",
        help="across seeds: also the IQM with a stratified-bootstrap 95%% interval",
    )
    parser.add_argument(
        "--bootstrap",
        type=_positive,
        default=2000,
        metavar="N",
        help="bootstrap resamples for --iqm (default 2000)",
    )
    parser.add_argument(
        "--seed-key",
        default="seed",
        metavar="KEY",
        help="the override that names a job's seed (default: seed)",
    )
    args = parser.parse_args(argv)
    run_interruptible(PROG, lambda: _run(args), lambda: None)


if __name__ == "__main__":
    main()
