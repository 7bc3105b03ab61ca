"""Tests for vorl_trl.evaluation.rollout on tiny worlds."""

from __future__ import annotations

import numpy as np
import torch

from vorl_trl.env import EnvConfig, NearestFrontierGoals, World
from vorl_trl.evaluation.rollout import rollout
from vorl_trl.execution.base import PLANNER, REACTIVE, RECOVERY, ExecOutput, RandomExecutor

TINY = dict(size=12, robots=2, dynamic_obstacles=2, max_steps=40)


def _world(runs: int = 3, seed: int = 10_000, **over) -> World:
    return World(EnvConfig(**{**TINY, **over}), batch_size=runs, seed=seed)


class ScriptedBranches(RandomExecutor):
    """Random actions, branch taken from a fixed per-step script (the same for every robot)."""

    def __init__(self, script: list[int], seed: int = 0):
        super().__init__(seed)
        self.script, self.calls = script, 0

    def act(self, world: World) -> ExecOutput:
        out = super().act(world)
        code = self.script[min(self.calls, len(self.script) - 1)]
        self.calls += 1
        return ExecOutput(out.actions, torch.full_like(out.branch, code))


def _stats_from_branches(branch: np.ndarray) -> tuple[int, int, int]:
    """(planner robot-steps, recovery activations, switches) of one [T, N] branch array."""
    planner = int((branch == PLANNER).sum())
    prev = np.vstack([np.full((1, branch.shape[1]), -1), branch[:-1]])
    recoveries = int(((branch == RECOVERY) & (prev != RECOVERY)).sum())
    switches = int(((prev >= 0) & (branch != prev)).sum())
    return planner, recoveries, switches


def test_rollout__runs_every_world_to_its_end():
    world = _world()
    res = rollout(world, NearestFrontierGoals(), RandomExecutor(0), progress=False)
    assert bool(world.done.all())
    assert res.steps.tolist() == world.t.tolist()
    assert res.step_wall.size == res.steps.max() <= world.T
    assert (res.robot_steps == res.steps * world.N).all()
    for b, cov in enumerate(res.coverage):
        assert cov.shape == (res.steps[b] + 1,)
        assert np.allclose(cov, world.coverage[b, : res.steps[b] + 1].numpy())
        assert (np.diff(cov) >= 0).all()  # the shared map never forgets a cell
    expected = world.episode_metrics()
    for key, value in expected.items():
        assert np.array_equal(res.metrics[key], value.numpy()), key
    assert res.planner_steps.sum() == res.recoveries.sum() == res.switches.sum() == 0
    assert np.isclose(res.episode_wall.max(), res.step_wall.sum())


def test_rollout__branch_statistics_follow_their_definitions():
    script = [PLANNER, PLANNER, RECOVERY, RECOVERY, REACTIVE, RECOVERY, PLANNER, PLANNER]
    world = _world(runs=2)
    res = rollout(world, NearestFrontierGoals(), ScriptedBranches(script), record=2, progress=False)
    N = world.N
    for b in range(2):
        T = int(res.steps[b])
        assert T >= len(script)
        branch = np.array([script[min(t, len(script) - 1)] for t in range(T)])
        planner = int((branch == PLANNER).sum()) * N
        assert res.planner_steps[b] == planner
        assert res.recoveries[b] == 2 * N  # two activations: t = 2 and t = 5
        assert res.switches[b] == 4 * N  # P->R, R->Re, Re->R, R->P
        assert (res.records[b]["branch"] == branch[:, None]).all()
        assert _stats_from_branches(res.records[b]["branch"]) == (
            res.planner_steps[b],
            res.recoveries[b],
            res.switches[b],
        )


def test_rollout__statistics_count_only_active_worlds():
    """A world that ends early stops accumulating while the others keep stepping."""
    world = _world(runs=3, size=6, robots=2, dynamic_obstacles=0, max_steps=60, p_occ=0.0)
    res = rollout(world, NearestFrontierGoals(), ScriptedBranches([PLANNER]), progress=False)
    assert len(set(res.steps.tolist())) > 1  # the worlds end at different steps
    assert (res.planner_steps == res.steps * world.N).all()
    assert (res.robot_steps == res.steps * world.N).all()


def test_rollout__is_reproducible_for_a_seed():
    a = rollout(_world(), NearestFrontierGoals(), RandomExecutor(1), record=1, progress=False)
    b = rollout(_world(), NearestFrontierGoals(), RandomExecutor(1), record=1, progress=False)
    assert np.array_equal(a.steps, b.steps)
    for key in a.records[0]:
        assert np.array_equal(a.records[0][key], b.records[0][key]), key
