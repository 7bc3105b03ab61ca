"""RGB frames of exploration worlds, drawn for a whole batch of frames at once (torch).

A frame shows two panels side by side: the true world (free cells, static obstacles, dynamic
obstacles) and the shared map M_t (unknown, known free, known occupied, frontier cells, and the
marks that dynamic obstacles left). The robots are drawn on both, in the colour of their kind
(the executor's branch in an episode record), with their id in the cell, their goal outlined,
a short trail of the cells they came from, and a frame round a robot that collided. Above the
panels a header (a title, t, the known fraction), below them a legend with every cell kind.
Colours are the colour-blind-safe Okabe-Ito palette.

`ExplorationEnv.render` draws one frame per world, `evaluation.animate` one per step of an
episode record (the GIFs). Cells and robots are drawn by tensor indexing, text from a glyph
atlas that Pillow rasterises once per font size: no Python loop over worlds, robots or frames.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from vorl_trl.env import dynamics as dyn
from vorl_trl.palette import OKABE_ITO

FREE_RGB = (255, 255, 255)
OBSTACLE_RGB = (70, 70, 70)
UNKNOWN_RGB = (196, 196, 196)
FRONTIER_RGB = OKABE_ITO["yellow"]
DYNAMIC_RGB = OKABE_ITO["orange"]
COLLISION_RGB = OKABE_ITO["black"]  # a ring: small vermillion looks like the obstacles' orange
ROBOT_KINDS: tuple[tuple[str, tuple[int, int, int]], ...] = (("robot", OKABE_ITO["blue"]),)
BRANCH_KINDS: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("reactive", OKABE_ITO["blue"]),
    ("planner", OKABE_ITO["bluish_green"]),
    ("recovery", OKABE_ITO["reddish_purple"]),
)  # the executor's branches 0, 1, 2 (episode records)

TEXT_PX = 13  # font size of the header and the legend
MIN_ID_CELL = 8  # px: smaller cells show no robot ids
MAX_CELL = 64  # px per cell
MAX_FRAME_SIDE = 4096  # px: viewers' and memory limits
_MARGIN = 4


def default_cell(H: int, W: int) -> int:
    """Pixels per cell for an H x W world: each panel about 400 px wide, 4 to 24 px a cell."""
    return max(4, min(24, 400 // max(H, W)))


def layout(H: int, W: int, cell: int, kinds=ROBOT_KINDS) -> dict[str, int]:
    """Where things are in a frame of an H x W world, in pixels: the panels' top `y0`, the
    world panel's left `x_world`, the shared map's `x_map`, the legend's top `y_legend`, the
    frame's `height` and `width`."""
    gap, gh = _gap(cell), _atlas(TEXT_PX)[2]
    width = 2 * _MARGIN + 2 * W * cell + gap
    y0 = _MARGIN + 2 * gh + 2
    y_legend = y0 + H * cell + _MARGIN
    return {
        "y0": y0, "x_world": _MARGIN, "x_map": _MARGIN + W * cell + gap, "y_legend": y_legend,
        "height": y_legend + _legend(width, tuple(kinds)).shape[0], "width": width,
    }  # fmt: skip


def check_cell(H: int, W: int, cell: int) -> None:
    """ValueError (one line) for a cell size outside 1..MAX_CELL or frames over MAX_FRAME_SIDE."""
    side = max(2 * W * cell + _gap(cell), H * cell)
    if not 1 <= cell <= MAX_CELL or side > MAX_FRAME_SIDE:
        top = max(1, min(MAX_CELL, (MAX_FRAME_SIDE - 4) // (2 * W + 1)))
        raise ValueError(
            f"a cell of {cell} px makes {side} px frames of a {H}x{W} world: use 1 to {top} px"
        )


def _gap(cell: int) -> int:
    return max(8, cell)


# ----------------------------------------------------------------------------- text
@lru_cache(maxsize=8)
def _atlas(size: int) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Printable ASCII at font size `size`: (alpha [95, gh, gw] float in 0..1, each glyph at
    the left of its box, advance [95] long (px), gh)."""
    from PIL import Image, ImageDraw, ImageFont

    try:
        font = ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):  # Pillow without FreeType: its bitmap font
        font = ImageFont.load_default()
    chars = [chr(c) for c in range(32, 127)]
    advance = [max(1, int(round(font.getlength(ch)))) for ch in chars]
    gw = max(max(font.getbbox(ch)[2] for ch in chars), max(advance))
    top = min(font.getbbox(ch)[1] for ch in chars if ch.strip())
    gh = max(font.getbbox(ch)[3] for ch in chars) - top + 1
    glyphs = np.zeros((len(chars), gh, gw), dtype=np.float32)
    for k, ch in enumerate(chars):  # once per font size
        im = Image.new("L", (gw, gh), 0)
        ImageDraw.Draw(im).text((0, -top), ch, fill=255, font=font)
        glyphs[k] = np.asarray(im, dtype=np.float32) / 255.0
    return torch.from_numpy(glyphs), torch.tensor(advance), gh


def text_width(text: str, size: int = TEXT_PX) -> int:
    """Pixels that `text` spans at font size `size`."""
    _, advance, _ = _atlas(size)
    return int(advance[_codes([text])].sum()) + 1


def _codes(strings: list[str]) -> torch.Tensor:
    L = max(1, max(len(s) for s in strings))
    return torch.tensor(
        [[min(max(ord(ch) - 32, 0), 94) for ch in s.ljust(L)] for s in strings], dtype=torch.long
    )  # [F, L]; padding is the space (code 0)


def text_alpha(strings: list[str], size: int = TEXT_PX) -> torch.Tensor:
    """Alpha masks [F, gh, w] in 0..1 of F strings, each glyph placed at the running sum of
    the advances before it (one scatter for every character of every string)."""
    glyphs, advance, gh = _atlas(size)
    gw = glyphs.shape[2]
    idx = _codes(strings)  # [F, L]
    F, L = idx.shape
    x = torch.cumsum(advance[idx], 1) - advance[idx]  # [F, L]: where each glyph starts
    out = torch.zeros(F, gh, int(x[:, -1].max()) + gw)
    f = torch.arange(F)[:, None, None, None].expand(F, L, gh, gw)
    rows = torch.arange(gh)[None, None, :, None].expand(F, L, gh, gw)
    cols = (x[:, :, None, None] + torch.arange(gw)).expand(F, L, gh, gw)
    out.index_put_((f, rows, cols), glyphs[idx], accumulate=True)
    return out.clamp_(0, 1)


def _stamp(img: torch.Tensor, alpha: torch.Tensor, y: int, x: int, colour) -> None:
    """Blend `colour` into img [F, h, w, 3] (uint8, in place) through alpha [F or 1, a, b] at
    (y, x), clipped to the image."""
    h, w = img.shape[1:3]
    a = alpha[:, : max(0, h - y), : max(0, w - x)]
    if a.numel() == 0:
        return
    region = img[:, y : y + a.shape[1], x : x + a.shape[2]].float()
    c = torch.as_tensor(colour, dtype=torch.float32).reshape(-1, 1, 1, 3)
    a = a.unsqueeze(-1)
    img[:, y : y + a.shape[1], x : x + a.shape[2]] = (
        (region * (1 - a) + c * a).round().to(torch.uint8)
    )


@lru_cache(maxsize=16)
def _legend(width: int, kinds: tuple) -> torch.Tensor:
    """The legend [lh, width, 3] uint8: a swatch and a label for every cell kind and robot kind,
    wrapped to `width`."""
    gh = _atlas(TEXT_PX)[2]
    s = gh - 2  # swatch side
    entries = [
        ("free", "fill", FREE_RGB),
        ("static obstacle", "fill", OBSTACLE_RGB),
        ("dynamic obstacle (map: its mark)", "fill", DYNAMIC_RGB),
        ("unknown", "fill", UNKNOWN_RGB),
        ("frontier", "fill", FRONTIER_RGB),
        *((f"{name} (id)", "fill", rgb) for name, rgb in kinds),
        ("goal", "ring", kinds[0][1]),
        ("trail", "inset", tint(kinds[0][1])),
        ("collision", "ring", COLLISION_RGB),
    ]
    rows: list[list[tuple[int, tuple]]] = [[]]
    x = _MARGIN
    for entry in entries:
        w = s + 4 + text_width(entry[0]) + 12
        if x + w > width - _MARGIN and rows[-1]:
            rows.append([])
            x = _MARGIN
        rows[-1].append((x, entry))
        x += w
    img = torch.full((1, len(rows) * (gh + 3) + 2, width, 3), 255, dtype=torch.uint8)
    for r, row in enumerate(rows):
        y = 1 + r * (gh + 3)
        for x, (label, style, rgb) in row:
            box = torch.zeros(1, s, s)
            if style == "fill":
                box[:] = 1
            elif style == "inset":
                box[:, s // 4 : s - s // 4, s // 4 : s - s // 4] = 1
            else:
                box[:] = 1
                box[:, 2:-2, 2:-2] = 0
            frame = torch.ones(1, s, s)
            frame[:, 1:-1, 1:-1] = 0
            _stamp(img, box, y + 1, x, rgb)
            _stamp(img, frame, y + 1, x, (120, 120, 120))  # the swatch's own border
            _stamp(img, text_alpha([label]), y, x + s + 4, (0, 0, 0))
    return img[0]


def tint(rgb, amount: float = 0.55) -> tuple[int, int, int]:
    """`rgb` moved `amount` of the way to white (the trails)."""
    return tuple(int(round(c + (255 - c) * amount)) for c in rgb)


# ----------------------------------------------------------------------------- cells
def _stencils(cell: int) -> dict[str, torch.Tensor]:
    """[cell, cell] bool masks within one cell."""
    ar = torch.arange(cell)
    edge = torch.minimum(ar, cell - 1 - ar)  # distance to the cell's border
    d = torch.minimum(edge[:, None], edge[None, :])
    gap = 1 if cell >= 6 else 0
    return {
        "robot": d >= gap,
        "trail": d >= max(1, cell // 3),
        "goal": d < max(1, cell // 8),
        "collision": d < max(2, cell // 5),
    }


def _paint(
    img: torch.Tensor, f: torch.Tensor, pos: torch.Tensor, rgb: torch.Tensor, stencil, cell: int,
    x0: int, y0: int,
) -> None:  # fmt: skip
    """Paint cells pos [M, 2] (row, col; row < 0: skipped) of frames f [M] with colours rgb
    [M, 3] through stencil [cell, cell] into img [F, h, w, 3] (panel origin (y0, x0))."""
    keep = pos[:, 0] >= 0
    f, pos, rgb = f[keep], pos[keep], rgb[keep]
    if f.numel() == 0:
        return
    dy, dx = stencil.nonzero(as_tuple=True)  # [P]
    rows = y0 + pos[:, 0:1] * cell + dy  # [M, P]
    cols = x0 + pos[:, 1:2] * cell + dx
    img[f[:, None].expand_as(rows), rows, cols] = rgb[:, None, :].expand(*rows.shape, 3)


@lru_cache(maxsize=8)
def _id_alpha(N: int, cell: int) -> torch.Tensor | None:
    """Alpha [N, cell, cell] of the robot ids 0..N-1 centred in a cell (None if they do not
    fit)."""
    if cell < MIN_ID_CELL:
        return None
    widest = str(N - 1)
    for size in range(cell, 5, -1):
        gh = _atlas(size)[2]
        if text_width(widest, size) <= cell - 2 and gh <= cell - 2:  # inside the robot's border
            break
    else:
        return None
    labels = [str(i) for i in range(N)]
    ids = text_alpha(labels, size)  # [N, gh, w]
    out = torch.zeros(N, cell, cell)
    lens = torch.tensor([len(label) for label in labels])
    for n_digits in lens.unique().tolist():  # at most a few widths
        sel = lens == n_digits
        w = min(text_width("0" * n_digits, size), ids.shape[2], cell)
        y, x = (cell - gh) // 2, (cell - w) // 2
        out[sel, y : y + gh, x : x + w] = ids[sel, :, :w]
    return out


def draw_frames(
    static,
    known,
    robot_pos,
    dynamic_pos,
    goals=None,
    *,
    kind=None,
    kinds: tuple = ROBOT_KINDS,
    collisions=None,
    trails=None,
    t=None,
    title: str = "",
    cell: int | None = None,
) -> torch.Tensor:
    """F frames, uint8 [F, h, w, 3] (see the module). Tensors or arrays, frames first:
    static [F, H, W] or [H, W] bool, known [F, H, W] (0 unknown, 1 free, 2 occupied), robot_pos
    [F, N, 2], dynamic_pos [F, D, 2], goals [F, N, 2] (-1: none), kind [F, N] (index into
    `kinds`, (name, rgb) pairs; default 0), collisions [F, N] bool, trails [F, K, N, 2] (the
    robots' previous cells, oldest first, -1: none), t [F]; `title` heads every frame."""
    known = _cpu(known, torch.int8)
    F, H, W = known.shape
    cpu = _cpu
    static = cpu(static, torch.bool).expand(F, H, W)
    robot_pos, dynamic_pos = cpu(robot_pos), cpu(dynamic_pos)
    N = robot_pos.shape[1]
    cell = cell or default_cell(H, W)
    check_cell(H, W, cell)
    at = layout(H, W, cell, kinds)
    y0, xl, xr, width = at["y0"], at["x_world"], at["x_map"], at["width"]
    gh = _atlas(TEXT_PX)[2]
    img = torch.full((F, at["height"], width, 3), 255, dtype=torch.uint8)

    # cell colours of both panels, [F, H, W] labels -> [F, H, W, 3] -> upscaled
    lut = torch.tensor(
        [FREE_RGB, OBSTACLE_RGB, DYNAMIC_RGB, UNKNOWN_RGB, FRONTIER_RGB], dtype=torch.uint8
    )
    f_all = torch.arange(F)
    true = static.long()  # 0 free, 1 static
    mapped = torch.full((F, H, W), 3, dtype=torch.long)  # unknown
    mapped[known == dyn.FREE] = 0
    mapped[(known == dyn.OCCUPIED) & static] = 1
    mapped[(known == dyn.OCCUPIED) & ~static] = 2  # a dynamic obstacle's mark
    mapped[dyn.frontiers(known)] = 4
    if dynamic_pos.shape[1]:
        d = dynamic_pos.reshape(-1, 2)
        fd = f_all.repeat_interleave(dynamic_pos.shape[1])
        ok = d[:, 0] >= 0
        true[fd[ok], d[ok, 0], d[ok, 1]] = 2
    for grid, x in ((true, xl), (mapped, xr)):
        px = lut[grid].repeat_interleave(cell, 1).repeat_interleave(cell, 2)
        img[:, y0 : y0 + H * cell, x : x + W * cell] = px

    # robots: trails, goals, bodies, collisions, ids; on both panels
    palette = torch.tensor([rgb for _, rgb in kinds], dtype=torch.uint8)
    kind = (
        torch.zeros(F, N, dtype=torch.long) if kind is None else cpu(kind).clamp(0, len(kinds) - 1)
    )
    colour = palette[kind]  # [F, N, 3]
    st = _stencils(cell)
    fr = f_all.repeat_interleave(N)  # [F*N]
    flat = lambda a: a.reshape(-1, *a.shape[2:])  # noqa: E731
    for x in (xl, xr):
        if trails is not None:
            tr = cpu(trails)  # [F, K, N, 2]
            K = tr.shape[1]
            faded = torch.tensor([tint(rgb) for _, rgb in kinds], dtype=torch.uint8)[kind]
            _paint(img, f_all.repeat_interleave(K * N), tr.reshape(-1, 2),
                   faded[:, None].expand(F, K, N, 3).reshape(-1, 3), st["trail"], cell, x, y0)  # fmt: skip
        if goals is not None:
            _paint(img, fr, flat(cpu(goals)), flat(colour), st["goal"], cell, x, y0)
        _paint(img, fr, flat(robot_pos), flat(colour), st["robot"], cell, x, y0)
        if collisions is not None:
            hit = cpu(collisions, torch.bool).reshape(-1)
            red = torch.tensor(COLLISION_RGB, dtype=torch.uint8).expand(int(hit.sum()), 3)
            _paint(img, fr[hit], flat(robot_pos)[hit], red, st["collision"], cell, x, y0)
        ids = _id_alpha(N, cell)
        if ids is not None:
            _stamp_ids(img, fr, flat(robot_pos), flat(colour), ids.repeat(F, 1, 1), cell, x, y0)

    # header: the title, then t and the known fraction of each frame
    if title:
        _stamp(img, text_alpha([title]), _MARGIN, xl, (0, 0, 0))
    cov = (known != dyn.UNKNOWN).float().mean((1, 2)) * 100  # [F]
    tt = [""] * F if t is None else [f"t = {int(v)}" for v in cpu(t).reshape(-1)]
    left = text_alpha([f"world  {s}" for s in tt])
    right = text_alpha([f"shared map  {c:.1f}% known" for c in cov.tolist()])
    _stamp(img, left, _MARGIN + gh + 1, xl, (0, 0, 0))
    _stamp(img, right, _MARGIN + gh + 1, xr, (0, 0, 0))
    img[:, at["y_legend"] :] = _legend(width, tuple(kinds))
    return img


def _cpu(a, dtype: torch.dtype = torch.long) -> torch.Tensor:
    return torch.as_tensor(a if torch.is_tensor(a) else np.asarray(a)).cpu().to(dtype)


def _stamp_ids(img, f, pos, colour, alpha, cell: int, x0: int, y0: int) -> None:
    """Each robot's id (alpha [M, cell, cell]) in its cell, white on dark colours, black on
    light ones."""
    keep = pos[:, 0] >= 0
    f, pos, colour, alpha = f[keep], pos[keep], colour[keep], alpha[keep]
    ar = torch.arange(cell)
    rows = (y0 + pos[:, 0] * cell)[:, None, None] + ar[None, :, None]  # [M, cell, 1]
    cols = (x0 + pos[:, 1] * cell)[:, None, None] + ar[None, None, :]  # [M, 1, cell]
    ff = f[:, None, None].expand(-1, cell, cell)
    rows, cols = rows.expand(-1, cell, cell), cols.expand(-1, cell, cell)
    lum = (colour.float() @ torch.tensor([0.299, 0.587, 0.114])) / 255  # [M]
    ink = torch.where(lum > 0.55, 0.0, 255.0)[:, None, None, None]
    a = alpha.unsqueeze(-1)
    cur = img[ff, rows, cols].float()
    img[ff, rows, cols] = (cur * (1 - a) + ink * a).round().to(torch.uint8)
