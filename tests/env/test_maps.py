"""Map sources and start-up validation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vorl_trl.env import EnvConfig, World
from vorl_trl.env.config import resolve_device
from vorl_trl.env.layouts import factory_layout, fill_components
from vorl_trl.env.maps import load_movingai
from vorl_trl.errors import ConfigError


def test_maps__fill_components_keeps_the_largest():
    grid = np.array([[0, 1, 0, 0], [0, 1, 0, 0], [1, 1, 0, 0]], dtype=bool)
    filled = fill_components(grid)
    assert filled[:, 0].all() and not filled[:, 2:].any()


def test_maps__movingai_file(tmp_path):
    path = tmp_path / "tiny.map"
    path.write_text("type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n...T\n")
    grid = load_movingai(path)
    assert grid.shape == (3, 4) and grid[1, 1] and grid[2, 3] and not grid[0, 0]
    # sense_radius 1: at the default 3 every robot would see the whole 3x4 map at its start
    w = World(EnvConfig(map=str(path), robots=1, dynamic_obstacles=0, sense_radius=1), 2)
    assert w.H == 3 and w.W == 4 and w.T == 8 * 4
    assert torch.equal(w.static[0], torch.from_numpy(grid))


@pytest.mark.parametrize(
    "text, words",
    [
        ("type octile\nwidth 4\nmap\n....\n", "height"),
        ("type octile\nheight 3\nwidth 4\nmap\n....\n", "rows"),
    ],
)
def test_maps__malformed_movingai_fails_clearly(tmp_path, text, words):
    path = tmp_path / "bad.map"
    path.write_text(text)
    with pytest.raises(ConfigError, match=words):
        load_movingai(path)


def test_maps__factory_layout_has_aisles():
    grid = factory_layout(40, 40)
    assert 0.15 < grid.mean() < 0.5
    assert not grid[0].any() and not grid[:, 0].any()  # a free ring around the shelves
    w = World(EnvConfig(map="factory", robots=4, dynamic_obstacles=2, pattern="patrol"), 2)
    assert torch.equal(w.static[0], w.static[1])


def test_maps__given_bool_array():
    grid = np.zeros((6, 9), dtype=bool)
    grid[2, 1:8] = True
    w = World(EnvConfig(robots=2, dynamic_obstacles=1), 1, static_map=grid)
    assert w.H == 6 and w.W == 9 and torch.equal(w.static[0], torch.from_numpy(grid))


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(size=1), "at least 2x2"),
        (dict(p_occ=1.0), "p_occ"),
        (dict(p_occ=-0.1), "p_occ"),
        (dict(robots=0), "robots"),
        (dict(dynamic_obstacles=-1), "dynamic_obstacles"),
        (dict(size=4, robots=10, dynamic_obstacles=10), "do not fit"),
        (dict(map="nowhere.map"), "neither a built-in layout"),
        (dict(start="line"), "start"),
    ],
)
def test_config__invalid_settings_fail_with_one_line(kw, words):
    with pytest.raises(ConfigError, match=words) as err:
        EnvConfig(**kw).validate()
    assert "\n" not in str(err.value)


def test_config__unknown_device_fails_clearly():
    with pytest.raises(ConfigError, match="unknown device"):
        resolve_device("tpu:0")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="CUDA is not available"):
            resolve_device("cuda")


def test_config__t_max_rule():
    assert [EnvConfig(size=s).t_max for s in (40, 80, 64, 16)] == [320, 480, 512, 128]
    assert EnvConfig(size=40, max_steps=7).t_max == 7


@pytest.mark.parametrize(
    "fields",
    [
        dict(size=40, robots=4, dynamic_obstacles=8),
        dict(size=8, robots=2, dynamic_obstacles=3, p_occ=0.5),  # ties between components
        dict(size=5, robots=4, dynamic_obstacles=6, p_occ=0.6),  # maps redrawn: too few cells
        dict(size=24, robots=12, dynamic_obstacles=0, p_occ=0.15, p_occ_max=0.45),
        dict(size=30, robots=5, dynamic_obstacles=6, map="factory"),
        dict(size=20, robots=9, dynamic_obstacles=2, start="cluster"),
    ],
)
def test_generate_worlds__equals_generate_world_one_by_one(fields):
    from vorl_trl.env.generation import generate_worlds
    from vorl_trl.env.maps import fixed_map, generate_world

    cfg = EnvConfig(**fields).validate()
    base = fixed_map(cfg)
    worlds, episodes = list(range(60)), [w % 3 for w in range(60)]
    got = generate_worlds(cfg, 11, worlds, episodes, base)
    for k, (w, e) in enumerate(zip(worlds, episodes, strict=True)):
        want = generate_world(cfg, 11, w, e, base)
        assert set(got) == set(want)
        for key, value in want.items():
            assert got[key][k].dtype == value.dtype and np.array_equal(got[key][k], value), (k, key)
