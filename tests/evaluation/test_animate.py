"""Episode GIFs: one frame per state, both panels, and the `vorl-animate` entry point."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from vorl_trl.cli import animate as animate_cli
from vorl_trl.env import EnvConfig
from vorl_trl.env.render import BRANCH_KINDS, COLLISION_RGB, layout
from vorl_trl.evaluation import EvalConfig, evaluate, read_episode
from vorl_trl.evaluation.animate import BRANCH_COLOURS, render_frames


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    env = EnvConfig(size=12, robots=2, dynamic_obstacles=2, max_steps=17)
    row = evaluate(EvalConfig(runs=2, animate=1, progress=False, env=env), out)
    return out / "episodes" / row["setting"] / "episode_0.npz"


def test_eval__animate_implies_a_record_and_writes_its_gif(episode):
    assert EvalConfig(runs=4, animate=2).validate().record == 2
    arrays, _ = read_episode(episode)
    frames = iio.imread(episode.with_suffix(".gif"), index=None)
    assert frames.shape[0] == arrays["actions"].shape[0] + 1


def test_animate__one_frame_per_state_with_robots_in_branch_colours(episode):
    arrays, _ = read_episode(episode)
    cell = 9
    frames = render_frames(arrays, cell=cell)
    T = arrays["actions"].shape[0]
    assert len(frames) == T + 1 and frames[0].dtype == np.uint8
    H, W = arrays["static_obstacles"].shape
    at = layout(H, W, cell, BRANCH_KINDS)
    assert frames[0].shape == (at["height"], at["width"], 3)
    for t in (0, T // 2, T):
        branch = arrays["branch"][min(t, T - 1)]
        for i, (r, c) in enumerate(arrays["robot_pos"][t]):
            colour = BRANCH_COLOURS[int(branch[i])]
            for x0 in (at["x_world"], at["x_map"]):  # on both panels, a corner of the cell
                assert tuple(frames[t][at["y0"] + r * cell + 1, x0 + c * cell + 1]) in (
                    colour,
                    COLLISION_RGB,
                )


def test_animate__trails_follow_the_robots_previous_cells(episode):
    arrays, _ = read_episode(episode)
    cell = 9
    frames = render_frames(arrays, cell=cell)
    H, W = arrays["static_obstacles"].shape
    at = layout(H, W, cell, BRANCH_KINDS)
    pos = arrays["robot_pos"]
    t = next(t for t in range(2, len(pos)) if (pos[t - 1] != pos[t]).any(1).all())
    for i in range(pos.shape[1]):
        r, c = pos[t - 1, i]
        if (pos[t] == pos[t - 1, i]).all(1).any():
            continue  # a robot stands there now
        centre = frames[t][at["y0"] + r * cell + cell // 2, at["x_world"] + c * cell + cell // 2]
        assert tuple(centre) != (255, 255, 255)  # the trail's tint, not a free cell


def test_vorl_animate__cli_writes_a_gif_that_decodes_to_t_plus_1_frames(episode, tmp_path, capsys):
    out = tmp_path / "ep.gif"
    animate_cli.main([str(episode), "-o", str(out), "--fps", "4"])
    assert "->" in capsys.readouterr().out
    arrays, _ = read_episode(episode)
    assert iio.imread(out, index=None).shape[0] == arrays["actions"].shape[0] + 1
    assert iio.immeta(out, index=0)["duration"] == 250
    with pytest.raises(SystemExit):
        animate_cli.main([str(tmp_path / "missing.npz")])
    assert capsys.readouterr().err.startswith("vorl-animate: error:")
