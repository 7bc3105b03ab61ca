"""Animated GIFs of docs/spec.md section 7 episode records: one frame per state t = 0..T.

The frames are `env.render`'s (vorl_trl/env/render.py): the true world beside the shared map,
each robot coloured by the branch of the step it takes from that state (reactive, planner,
recovery; the last frame repeats the last step's) with its id, its goal outlined, its last few
cells as a trail and a frame after a collision; a header with the run's title, t and the known
fraction; a legend of every cell kind; the Okabe-Ito palette. Frames are drawn in chunks
(tensor code, no loop over steps or robots) and written through a shared 256-colour palette.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vorl_trl.env.render import (
    BRANCH_KINDS,
    COLLISION_RGB,
    DYNAMIC_RGB,
    FREE_RGB,
    FRONTIER_RGB,
    MAX_CELL,
    MAX_FRAME_SIDE,
    OBSTACLE_RGB,
    ROBOT_KINDS,
    UNKNOWN_RGB,
    check_cell,
    default_cell,
    draw_frames,
    tint,
)
from vorl_trl.evaluation.record import read_episode
from vorl_trl.palette import OKABE_ITO

__all__ = [
    "BRANCH_COLOURS", "BRANCH_NAMES", "MAX_CELL", "MAX_FRAME_SIDE", "TRAIL", "animate_episode",
    "render_frames", "write_gif",
]  # fmt: skip

BRANCH_COLOURS = {b: rgb for b, (_, rgb) in enumerate(BRANCH_KINDS)}
BRANCH_NAMES = {b: name for b, (name, _) in enumerate(BRANCH_KINDS)}
TRAIL = 4  # previous cells drawn behind each robot
CHUNK = 64  # frames drawn at once (memory: CHUNK x h x w x 3 bytes)


def _trails(robot_pos: np.ndarray, k: int) -> np.ndarray:
    """[T+1, k, N, 2]: each state's k previous robot cells, oldest first (-1 before t = 0)."""
    T1, N = robot_pos.shape[:2]
    padded = np.concatenate([np.full((k, N, 2), -1, robot_pos.dtype), robot_pos])  # [k+T+1]
    idx = np.arange(T1)[:, None] + np.arange(k)[None, :]  # [T+1, k]: t-k .. t-1
    return padded[idx]


def render_frames(
    arrays: dict[str, np.ndarray], cell: int | None = None, title: str = ""
) -> list[np.ndarray]:
    """[T+1] RGB uint8 frames [h, w, 3] of a record's arrays (docs/spec.md section 7 keys)."""
    return [frame for chunk in _frame_chunks(arrays, cell, title) for frame in chunk]


def _frame_chunks(arrays: dict[str, np.ndarray], cell: int | None, title: str):
    """The frames of `render_frames`, CHUNK states at a time ([n, h, w, 3] arrays)."""
    static = arrays["static_obstacles"]
    H, W = static.shape
    cell = cell or default_cell(H, W)
    check_cell(H, W, cell)
    T = arrays["actions"].shape[0]
    N = arrays["robot_pos"].shape[1]
    if T:  # the branch of the step taken from each state; the last state repeats the last
        branch = np.concatenate([arrays["branch"], arrays["branch"][-1:]])
        hit = np.concatenate([np.zeros((1, N), bool), arrays["collisions"]])  # at arrival
    else:
        branch, hit = np.ones((1, N), np.int8), np.zeros((1, N), bool)
    trails = _trails(arrays["robot_pos"], TRAIL)
    for s in range(0, T + 1, CHUNK):
        sl = slice(s, min(T + 1, s + CHUNK))
        yield draw_frames(
            static, arrays["known"][sl], arrays["robot_pos"][sl], arrays["dynamic_pos"][sl],
            arrays["goals"][sl], kind=branch[sl], kinds=BRANCH_KINDS, collisions=hit[sl],
            trails=trails[sl], t=np.arange(sl.start, sl.stop), title=title, cell=cell,
        ).numpy()  # fmt: skip


def _palette():
    """A P-mode image holding the GIF palette: every colour the drawing uses exactly, a grey
    ramp and the blends of white and black ink over the robot colours (anti-aliased text)."""
    from PIL import Image

    base = [FREE_RGB, OBSTACLE_RGB, UNKNOWN_RGB, FRONTIER_RGB, DYNAMIC_RGB, COLLISION_RGB,
            (120, 120, 120), *OKABE_ITO.values()]  # fmt: skip
    kinds = [rgb for _, rgb in (*BRANCH_KINDS, *ROBOT_KINDS)]
    colours = list(dict.fromkeys([*base, *kinds, *(tint(rgb) for rgb in kinds)]))
    colours += [(g, g, g) for g in range(0, 256, 8)]
    for rgb in kinds:
        for a in np.linspace(0.125, 0.875, 7):
            for ink in (0, 255):
                colours.append(tuple(int(round(c * (1 - a) + ink * a)) for c in rgb))
    colours = list(dict.fromkeys(colours))[:256]
    flat = [v for rgb in colours for v in rgb]
    pal = Image.new("P", (1, 1))
    pal.putpalette(flat + flat[:3] * (256 - len(colours)))
    return pal


def write_gif(path: str | Path, frames, fps: float = 10.0) -> Path:
    """A looping GIF of `frames` (an iterable of [h, w, 3] frames or [n, h, w, 3] chunks), one
    frame each 1/fps s (every frame kept: each shows its own t), in a fixed palette that holds
    every colour of the drawing exactly."""
    from PIL import Image

    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.gif")
    palette = _palette()
    images: list[Image.Image] = []
    for block in frames:
        block = np.asarray(block)
        for frame in block if block.ndim == 4 else block[None]:
            rgb = Image.fromarray(np.ascontiguousarray(frame[..., :3]).astype(np.uint8))
            images.append(rgb.quantize(palette=palette, dither=Image.Dither.NONE))
    if not images:
        raise ValueError("write_gif: no frames")
    try:
        images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:],
            duration=int(round(1000.0 / fps)), loop=0, optimize=False, disposal=1,
        )  # fmt: skip
        tmp.replace(path)
    finally:  # a failed or interrupted write leaves no temporary file
        tmp.unlink(missing_ok=True)
    return path


def episode_title(episode: str | Path) -> str:
    """The setting a record belongs to (its folder under episodes/) and the episode."""
    p = Path(episode)
    setting = p.parent.name if p.parent.parent.name == "episodes" else ""
    return f"{setting}, {p.stem}" if setting else p.stem


def animate_episode(
    episode: str | Path,
    out: str | Path | None = None,
    fps: float = 10.0,
    cell: int | None = None,
    title: str | None = None,
) -> Path:
    """Render the record `episode` (.npz) to `out` (default: beside it, .gif); `title` heads
    every frame (default: the setting's name, the world's size, N and D)."""
    arrays, _ = read_episode(episode)
    out = Path(out) if out is not None else Path(episode).with_suffix(".gif")
    if title is None:
        H, W = arrays["static_obstacles"].shape
        N, D = arrays["robot_pos"].shape[1], arrays["dynamic_pos"].shape[1]
        title = f"{episode_title(episode)}  ({H}x{W}, N = {N}, D = {D})"
    return write_gif(out, _frame_chunks(arrays, cell, title), fps)
