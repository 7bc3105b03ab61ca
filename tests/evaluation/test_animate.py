"""Episode GIFs: one frame per state, both panels, and the `vorl-animate` entry point."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from vorl_trl.cli import animate as animate_cli
from vorl_trl.env import EnvConfig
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
    frames = render_frames(arrays, cell=5)
    T = arrays["actions"].shape[0]
    assert len(frames) == T + 1 and frames[0].dtype == np.uint8
    H, W = arrays["static_obstacles"].shape
    assert frames[0].shape[1] == 2 * W * 5 + 5  # two panels and a gap
    r, c = arrays["robot_pos"][0][0]
    colour = BRANCH_COLOURS[int(arrays["branch"][0][0])]
    header = frames[0].shape[0] - H * 5
    assert tuple(frames[0][header + r * 5 + 2, c * 5 + 2]) == colour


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
