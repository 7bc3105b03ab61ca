"""`vorl-animate EPISODE.npz`: render a recorded episode (docs/spec.md section 7, `vorl-eval ...
record=K`) to an animated GIF: the true world and the shared map side by side, one frame per step.

    vorl-animate outputs/eval/.../episodes/<setting>/episode_0.npz --fps 12 -o ep0.gif
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from vorl_trl import __version__
from vorl_trl.cli.signals import run_interruptible

PROG = "vorl-animate"
MIN_FPS, MAX_FPS = 0.01, 50.0
MAX_CELL = 64  # px per cell (vorl_trl.env.render.MAX_CELL; here so --help needs no torch)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    parser.add_argument("episodes", type=Path, nargs="+", help="episode_<k>.npz record(s)")
    parser.add_argument(
        "-o", "--out", type=Path, help="output GIF (one episode only); default: beside the record"
    )
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    parser.add_argument("--cell", type=int, help="pixels per grid cell (default: fit ~320 px)")
    args = parser.parse_args(argv)
    if args.out is not None and len(args.episodes) > 1:
        parser.error("--out takes one episode")
    # a GIF's frame delay is a whole number of centiseconds (at most 65535), and viewers slow
    # down delays under 2 cs: frame rates outside [MIN_FPS, MAX_FPS] cannot be shown as asked
    if not (math.isfinite(args.fps) and MIN_FPS <= args.fps <= MAX_FPS):
        parser.error(f"--fps {args.fps:g}: a GIF shows {MIN_FPS:g} to {MAX_FPS:g} frames per second")
    if args.cell is not None and not 1 <= args.cell <= MAX_CELL:
        parser.error(f"--cell {args.cell}: use 1 to {MAX_CELL} pixels per grid cell")
    if args.out is not None and args.out.is_dir():
        parser.error(f"--out {args.out} is a directory; give the GIF's file name")

    def run() -> None:
        from vorl_trl.evaluation.animate import animate_episode

        for episode in args.episodes:
            try:
                path = animate_episode(episode, args.out, fps=args.fps, cell=args.cell)
            except (OSError, ValueError, KeyError) as err:
                print(f"{PROG}: error: {episode}: {str(err).splitlines()[0]}", file=sys.stderr)
                sys.exit(2)
            print(f"{PROG}: {episode} -> {path}")

    run_interruptible(PROG, run, lambda: None)  # a GIF is whole or not written


if __name__ == "__main__":
    main()
