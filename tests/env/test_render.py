"""`ExplorationEnv.render`: one RGB frame per world, for TorchRL's video recording (env/render.py)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.record import PixelRenderTransform, VideoRecorder
from torchrl.record.loggers.csv import CSVLogger

from vorl_trl.env import make_env
from vorl_trl.env.render import (
    DYNAMIC_RGB,
    FREE_RGB,
    FRONTIER_RGB,
    OBSTACLE_RGB,
    ROBOT_KINDS,
    UNKNOWN_RGB,
    draw_frames,
    layout,
)

ROBOT_RGB = ROBOT_KINDS[0][1]


def _env(**kw):
    return make_env(size=10, robots=3, dynamic_obstacles=3, batch_size=3, seed=4, **kw)


def _pixel(frame, at, x0, r, c, cell, dy=1, dx=1):
    return tuple(frame[at["y0"] + r * cell + dy, x0 + c * cell + dx].tolist())


def test_render__one_rgb_frame_per_world_with_the_state_drawn_in_each():
    env = _env()
    env.reset()
    assert env.n_agents == 3
    cell = 12
    frames = env.render(cell=cell)
    w = env.world
    at = layout(w.H, w.W, cell)
    assert frames.shape == (3, at["height"], at["width"], 3) and frames.dtype == torch.uint8
    for b in range(3):
        f = frames[b]
        for r, c in w.robot_pos[b].tolist():  # robots on both panels
            assert _pixel(f, at, at["x_world"], r, c, cell) == ROBOT_RGB
            assert _pixel(f, at, at["x_map"], r, c, cell) == ROBOT_RGB
        occupied = {tuple(p) for p in w.robot_pos[b].tolist()} | {
            tuple(p) for p in w.dyn_pos[b].tolist()
        }
        goals = {tuple(p) for p in w.goals[b].tolist()}
        for r in range(w.H):
            for c in range(w.W):
                if (r, c) in occupied or (r, c) in goals:
                    continue
                centre = cell // 2
                true = _pixel(f, at, at["x_world"], r, c, cell, centre, centre)
                assert true == (OBSTACLE_RGB if w.static[b, r, c] else FREE_RGB)
                seen = _pixel(f, at, at["x_map"], r, c, cell, centre, centre)
                if int(w.known[b, r, c]) == 0:
                    assert seen == UNKNOWN_RGB
                elif bool(w.frontier[b, r, c]):
                    assert seen == FRONTIER_RGB
        for r, c in w.dyn_pos[b].tolist():
            if [r, c] not in w.robot_pos[b].tolist():
                assert _pixel(f, at, at["x_world"], r, c, cell, 6, 6) == DYNAMIC_RGB
    assert not torch.equal(frames[0], frames[1])  # each world its own frame
    with pytest.raises(ValueError, match="rgb_array"):
        env.render(mode="human")


def test_render__the_legend_shows_every_cell_kind():
    env = _env()
    env.reset()
    frame = env.render(cell=12)[0]
    at = layout(env.world.H, env.world.W, 12)
    legend = frame[at["y_legend"] :].reshape(-1, 3)
    colours = {tuple(p) for p in legend.unique(dim=0).tolist()}
    for rgb in (FREE_RGB, OBSTACLE_RGB, DYNAMIC_RGB, UNKNOWN_RGB, FRONTIER_RGB, ROBOT_RGB):
        assert rgb in colours


def test_render__batched_frames_equal_frames_drawn_one_world_at_a_time():
    env = _env()
    td = env.reset()
    env.render()
    for _ in range(5):
        td = env.step_and_maybe_reset(env.rand_action(td))[1]
    w = env.world
    frames = env.render(cell=8)
    trails = torch.stack(list(env._trail), 1)
    for b in range(3):
        one = draw_frames(
            w.static[b : b + 1], w.known[b : b + 1], w.robot_pos[b : b + 1], w.dyn_pos[b : b + 1],
            w.goals[b : b + 1], collisions=env._collision[b : b + 1], trails=trails[b : b + 1],
            t=w.t[b : b + 1], title=f"{w.H}x{w.W}, N = {w.N}, D = {w.D}", cell=8,
        )  # fmt: skip
        assert torch.equal(frames[b : b + 1], one)
    # the trail: a robot's previous cell is tinted, not free
    at = layout(w.H, w.W, 8)
    prev, now = trails[0, -1], w.robot_pos[0]
    moved = [i for i in range(3) if not (now == prev[i]).all(1).any()]
    for i in moved:
        r, c = prev[i].tolist()
        assert _pixel(frames[0], at, at["x_world"], r, c, 8, 4, 4) != FREE_RGB


def test_render__feeds_torchrls_pixel_render_transform_and_video_recorder(tmp_path):
    logger = CSVLogger("vid", log_dir=str(tmp_path), video_format="pt")
    env = TransformedEnv(_env(), PixelRenderTransform(cell=6))
    env.append_transform(VideoRecorder(logger, tag="rollout", skip=1))
    td = env.rollout(5)
    pixels = td["next", "pixels"]  # [B, T, h, w, 3]
    assert pixels.shape[:2] == (3, 5) and pixels.shape[-1] == 3 and pixels.dtype == torch.uint8
    env.transform[-1].dump()
    files = list((tmp_path / "vid" / "videos").glob("*.pt"))
    assert len(files) == 1
    video = torch.load(files[0], weights_only=True)  # [1, T, 3, h', w']: the worlds in a grid
    assert video.shape[:3] == (1, 6, 3) and video.dtype == torch.uint8  # the reset and 5 steps
    assert video.shape[3] >= pixels.shape[2] and video.shape[4] >= pixels.shape[3]
