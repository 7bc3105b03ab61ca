"""Episode records (docs/spec.md section 7): written, read back, exact keys/dtypes/shapes,
internally consistent."""

from __future__ import annotations

import numpy as np
import pytest

from vorl_trl.env import EnvConfig, NearestFrontierGoals, World
from vorl_trl.evaluation.aggregate import episode_metrics
from vorl_trl.evaluation.record import RECORD_SPEC, check_record, read_episode, write_episode
from vorl_trl.evaluation.rollout import rollout
from vorl_trl.execution.base import RandomExecutor

DELTAS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])  # stay, up, down, left, right
DTYPES = {
    "static_obstacles": np.bool_, "robot_pos": np.int16, "dynamic_pos": np.int16,
    "known": np.int8, "goals": np.int16, "actions": np.int8, "branch": np.int8,
    "collisions": np.bool_,
}  # fmt: skip


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 4-world rollout on an 8x8 map (episodes of different lengths), 3 worlds recorded."""
    cfg = EnvConfig(size=8, robots=2, dynamic_obstacles=2, p_occ=0.2, max_steps=60)
    world = World(cfg, batch_size=4, seed=10_000)
    # executor seed 3: its keyed draws give the first three episodes three lengths
    res = rollout(world, NearestFrontierGoals(), RandomExecutor(3), record=3, progress=False)
    episodes = episode_metrics(res)
    out = tmp_path_factory.mktemp("records")
    paths = [write_episode(out / f"episode_{k}.npz", res.records[k], episodes[k]) for k in range(3)]
    return world, res, episodes, paths


def test_record__has_exactly_the_spec_keys_dtypes_and_shapes(recorded):
    world, res, _, paths = recorded
    assert len(res.records) == 3
    N, D, H, W = world.N, world.D, world.H, world.W
    for k, path in enumerate(paths):
        with np.load(path) as data:
            assert set(data.files) == set(DTYPES) | {"metrics"}
            T = int(res.steps[k])
            shapes = {
                "static_obstacles": (H, W), "robot_pos": (T + 1, N, 2),
                "dynamic_pos": (T + 1, D, 2), "known": (T + 1, H, W), "goals": (T + 1, N, 2),
                "actions": (T, N), "branch": (T, N), "collisions": (T, N),
            }  # fmt: skip
            for key, dtype in DTYPES.items():
                assert data[key].dtype == dtype, key
                assert data[key].shape == shapes[key], key
            assert data["metrics"].dtype.kind == "U" and data["metrics"].shape == ()
    assert set(RECORD_SPEC) == set(DTYPES)


def test_record__reads_back_consistent_with_the_rollout(recorded):
    world, res, episodes, paths = recorded
    assert len(set(res.steps[:3].tolist())) > 1  # episodes of different lengths
    for k, path in enumerate(paths):
        arrays, metrics = read_episode(path)
        T = arrays["actions"].shape[0]
        assert T == res.steps[k] == metrics["steps"] == world.t[k]
        assert metrics == episodes[k]
        assert np.array_equal(arrays["static_obstacles"], world.static[k].numpy())
        assert np.array_equal(arrays["robot_pos"][-1], world.robot_pos[k].numpy())
        assert np.array_equal(arrays["known"][-1], world.known[k].numpy())
        assert np.allclose(metrics["coverage"], (arrays["known"] != 0).mean((1, 2)), atol=1e-6)

        pos = arrays["robot_pos"].astype(np.int64)
        assert np.array_equal(pos[1:] - pos[:-1], DELTAS[arrays["actions"]])  # executed moves
        assert not (arrays["actions"][arrays["collisions"]]).any()  # a collision undoes the move
        assert int(arrays["collisions"].sum()) == metrics["collisions"]
        dpos = arrays["dynamic_pos"].astype(np.int64)
        assert (np.abs(dpos[1:] - dpos[:-1]).sum(-1) <= 1).all()

        known = arrays["known"]
        assert not ((known[:-1] != 0) & (known[1:] == 0)).any()  # a known cell never reverts
        static = arrays["static_obstacles"]
        assert not (known[:, static] == 1).any()  # a static obstacle is never seen free
        rows, cols = pos[..., 0], pos[..., 1]
        assert not static[rows, cols].any()
        assert (known[np.arange(T + 1)[:, None], rows, cols] == 1).all()  # robots stand on free
        goals = arrays["goals"]
        none = (goals == -1).all(-1)
        assert ((goals >= 0).all(-1) | none).all()
        assert (arrays["branch"] == 0).all()  # the random executor is reactive


def test_check_record__rejects_a_wrong_dtype_or_a_missing_key(recorded):
    _, res, _, _ = recorded
    bad = dict(res.records[0])
    bad["robot_pos"] = bad["robot_pos"].astype(np.int64)
    with pytest.raises(ValueError, match="robot_pos"):
        check_record(bad)
    del bad["known"]
    with pytest.raises(ValueError, match="known"):
        check_record(bad)
