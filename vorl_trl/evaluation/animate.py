"""Animated GIFs of SPEC 7 episode records: one frame per state t = 0..T, two panels side by side.

Left, the true world: static obstacles (dark), free cells (white), dynamic obstacles (orange).
Right, the shared map M_t: unknown (grey), known free (white), known occupied (dark), frontier
cells (light yellow). On both, each robot is a square coloured by the branch of the step it takes
from that state (blue reactive, green planner, red recovery; the last frame repeats the last
step's), with a thin outline of the same colour on its goal, and a collision marked by a magenta
frame. A header says t, the coverage and the branch colours. Pixels are drawn with NumPy (a few
ms a frame), text with Pillow.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
from PIL import Image, ImageDraw

from vorl_trl.evaluation.record import read_episode

BRANCH_COLOURS = {
    0: (40, 110, 230),
    1: (30, 160, 60),
    2: (220, 40, 40),
}  # reactive, planner, recovery
BRANCH_NAMES = {0: "reactive", 1: "planner", 2: "recovery"}
_OBSTACLE, _FREE, _UNKNOWN = (45, 45, 55), (250, 250, 250), (170, 170, 175)
_DYNAMIC, _FRONTIER, _COLLISION = (245, 150, 30), (255, 240, 150), (230, 0, 230)
_HEADER = 30  # px: two lines of text


def _frontier(known: np.ndarray) -> np.ndarray:
    """[H, W] bool: known-free cells with an unknown 4-neighbour (SPEC 1)."""
    unknown = known == 0
    near = np.zeros_like(unknown)
    near[1:] |= unknown[:-1]
    near[:-1] |= unknown[1:]
    near[:, 1:] |= unknown[:, :-1]
    near[:, :-1] |= unknown[:, 1:]
    return (known == 1) & near


def _upscale(rgb: np.ndarray, cell: int) -> np.ndarray:
    return np.repeat(np.repeat(rgb, cell, 0), cell, 1)


def _paint_cells(img: np.ndarray, cells: np.ndarray, colour, cell: int, inset: int = 0) -> None:
    for r, c in cells:
        if r < 0:
            continue
        img[
            r * cell + inset : (r + 1) * cell - inset, c * cell + inset : (c + 1) * cell - inset
        ] = colour


def _outline(img: np.ndarray, r: int, c: int, colour, cell: int, width: int = 1) -> None:
    if r < 0:
        return
    r0, r1, c0, c1 = r * cell, (r + 1) * cell, c * cell, (c + 1) * cell
    img[r0 : r0 + width, c0:c1] = colour
    img[r1 - width : r1, c0:c1] = colour
    img[r0:r1, c0 : c0 + width] = colour
    img[r0:r1, c1 - width : c1] = colour


def render_frames(arrays: dict[str, np.ndarray], cell: int | None = None) -> list[np.ndarray]:
    """[T+1] RGB uint8 frames [h, w, 3] of a record's arrays (SPEC 7 keys)."""
    static = arrays["static_obstacles"]
    H, W = static.shape
    cell = cell or max(3, min(12, 320 // max(H, W)))
    T = arrays["actions"].shape[0]
    base = np.where(static[..., None], _OBSTACLE, _FREE).astype(np.uint8)  # [H, W, 3]
    gap = max(4, cell)
    frames = []
    for t in range(T + 1):
        known = arrays["known"][t]
        true = base.copy()
        _paint_cells_grid(true, arrays["dynamic_pos"][t], _DYNAMIC)
        kmap = np.empty((H, W, 3), dtype=np.uint8)
        kmap[known == 0], kmap[known == 1], kmap[known == 2] = _UNKNOWN, _FREE, _OBSTACLE
        kmap[_frontier(known)] = _FRONTIER
        left, right = _upscale(true, cell), _upscale(kmap, cell)
        step = min(t, T - 1)
        branch = arrays["branch"][step] if T else np.ones(arrays["robot_pos"].shape[1], np.int8)
        hit = arrays["collisions"][t - 1] if t > 0 else np.zeros_like(branch, dtype=bool)
        for i, (r, c) in enumerate(arrays["robot_pos"][t]):
            colour = BRANCH_COLOURS.get(int(branch[i]), (0, 0, 0))
            for img in (left, right):
                gr, gc = arrays["goals"][t][i]
                _outline(img, int(gr), int(gc), colour, cell)
                _paint_cells(img, [(int(r), int(c))], colour, cell, inset=0)
                if hit[i]:
                    _outline(img, int(r), int(c), _COLLISION, cell, width=max(1, cell // 4))
        body = np.full((H * cell, 2 * W * cell + gap, 3), 255, dtype=np.uint8)
        body[:, : W * cell], body[:, W * cell + gap :] = left, right
        frames.append(_with_header(body, t, known, W * cell + gap))
    return frames


def _paint_cells_grid(img: np.ndarray, cells: np.ndarray, colour) -> None:
    for r, c in cells:
        if r >= 0:
            img[int(r), int(c)] = colour


def _with_header(body: np.ndarray, t: int, known: np.ndarray, right: int) -> np.ndarray:
    frame = Image.new("RGB", (body.shape[1], body.shape[0] + _HEADER), (255, 255, 255))
    frame.paste(Image.fromarray(body), (0, _HEADER))
    draw = ImageDraw.Draw(frame)
    cov = float((known != 0).mean())
    draw.text((2, 3), f"t={t}  world", fill=(0, 0, 0))
    draw.text((right + 2, 3), f"shared map, {100 * cov:.1f}% known", fill=(0, 0, 0))
    x = 2
    for b, name in BRANCH_NAMES.items():
        draw.rectangle((x, 18, x + 8, 26), fill=BRANCH_COLOURS[b])
        draw.text((x + 11, 16), name, fill=(0, 0, 0))
        x += 66
    return np.asarray(frame)


def write_gif(path: str | Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """A looping GIF, one frame each 1/fps s (every frame kept: each shows its own t)."""
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.gif")
    iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    tmp.replace(path)
    return path


def animate_episode(
    episode: str | Path, out: str | Path | None = None, fps: float = 10.0, cell: int | None = None
) -> Path:
    """Render the record `episode` (.npz) to `out` (default: beside it, .gif)."""
    arrays, _ = read_episode(episode)
    out = Path(out) if out is not None else Path(episode).with_suffix(".gif")
    return write_gif(out, render_frames(arrays, cell), fps)
