"""The TorchRL environment: specs, partial reset, observation, goal flow."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from vorl_trl.env import EnvConfig, ExplorationEnv, GoalProvider, World, make_env
from vorl_trl.env.observation import local_observation
from vorl_trl.errors import ConfigError


def test_env__check_env_specs():
    check_env_specs(make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=2))


def test_env__keys_and_shapes():
    env = make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=2)
    td = env.rollout(5)
    assert td.batch_size == (2, 5)
    assert td["agents", "observation"].shape == (2, 5, 3, 5, 7, 7)  # the SPEC's 5 channels
    extra = make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=2, obs_extras=True)
    assert extra.reset()["agents", "observation"].shape == (2, 3, 7, 7, 7)
    check_env_specs(extra)
    trail = make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=2, obs_extras=True, obs_trail=True)
    assert trail.reset()["agents", "observation"].shape == (2, 3, 8, 7, 7)
    check_env_specs(trail)
    with pytest.raises(ConfigError, match="obs_trail"):
        make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=2, obs_trail=True)
    assert td["next", "agents", "reward"].shape == (2, 5, 3, 1)
    assert td["next", "done"].shape == (2, 5, 1)
    assert td["agents", "action_mask"][..., 0].all()


def test_env__partial_reset_only_touches_masked_worlds():
    env = make_env(size=12, robots=2, dynamic_obstacles=2, batch_size=3, seed=4)
    td = env.reset()
    td["agents", "action"] = torch.zeros(3, 2, dtype=torch.long)
    env.step(td)
    static = env.world.static.clone()
    out = env.reset(
        TensorDict({"_reset": torch.tensor([[False], [True], [False]])}, batch_size=[3])
    )
    assert env.world.t.tolist() == [1, 0, 1]
    assert torch.equal(env.world.static[0], static[0]) and torch.equal(
        env.world.static[2], static[2]
    )
    assert not out["done"].any()


def test_env__observation_matches_world():
    env = make_env(size=12, robots=3, dynamic_obstacles=4, batch_size=2)
    td = env.reset()
    w = env.world
    window, goal_vec = local_observation(
        w.known, w.dyn_pos, w.robot_pos, w.goals, 3, w.visited, backend="torch", extras=False
    )
    assert torch.equal(td["agents", "observation"], window)
    assert torch.equal(td["agents", "goal_vec"], goal_vec)
    # the centre of the robots channel is the robot itself: always empty
    assert not td["agents", "observation"][:, :, 2, 3, 3].any()


def test_env__goal_channel_projects_far_goals_onto_the_border():
    cfg = EnvConfig(size=20, robots=1, dynamic_obstacles=0, map="empty")
    env = ExplorationEnv(cfg, 1)
    w = env.world
    w.place(robot_pos=[[[10, 10]]])
    w.goals[:] = torch.tensor([[[0, 11]]])  # 10 rows up, 1 column right
    window, goal_vec = local_observation(w.known, w.dyn_pos, w.robot_pos, w.goals, 3)
    assert window[0, 0, 4].nonzero().tolist() == [[0, 4]]
    assert goal_vec[0, 0].tolist() == pytest.approx([-0.5, 0.05])


def _field(rows: list[str], offset: tuple[int, int], goal: bool = True) -> torch.Tensor:
    from vorl_trl.env.observation import window_goal_distance

    obstacle = torch.tensor([[ch == "#" for ch in row] for row in rows]).unsqueeze(0)
    return window_goal_distance(obstacle, torch.tensor([offset]), torch.tensor([goal]))[0]


def test_env__goal_distance_channel_inside_the_window_is_bfs_from_the_goal():
    from vorl_trl.execution.policy import closer_moves

    rows = ["..#..", ".#.#.", ".#.#.", ".....", "##.##"]  # robot at the centre (2, 2)
    field = _field(rows, (-1, 0))  # goal (1, 2): one cell up, walled in but for its bottom
    d = ((field - 0.5) * 10).round().int() + 1  # back to path lengths (S = 5: 2S = 10)
    assert d[1, 2] == 0 and d[3, 2] == 2 and d[3, 0] == 4 and d[2, 0] == 5
    assert field[1, 1] == 1.0 and field[0, 2] == 1.0  # obstacles: no path
    assert closer_moves(field.unsqueeze(0)).tolist() == [[1.0, 0.0, 0.0, 0.0]]


def test_env__goal_distance_channel_outside_leaves_by_the_best_border_cell():
    from vorl_trl.execution.policy import closer_moves

    # goal 10 rows up, a one-cell wall right above the robot: around it, not back (d 12 vs 14)
    around = [".....", ".....", ".....", ".....", "....."]
    around[1] = "..#.."
    assert closer_moves(_field(around, (-10, 0)).unsqueeze(0)).tolist() == [[0.0, 0.0, 1.0, 1.0]]
    # a wider wall: leaving by the side borders ties with going back (optimistic Manhattan)
    wide = [".....", ".###.", ".....", ".....", "....."]
    assert closer_moves(_field(wide, (-10, 0)).unsqueeze(0)).tolist() == [[0.0, 1.0, 1.0, 1.0]]
    assert (_field(wide, (-10, 0), goal=False) == 1.0).all()  # no goal: no information
    # a goal in view but walled off from the robot inside the window: leave by the border too
    walled = ["G#...", "##...", ".....", ".....", "....."]
    assert closer_moves(_field(walled, (-2, -2)).unsqueeze(0)).tolist() == [[1.0, 0.0, 1.0, 0.0]]


def test_env__visited_channel_is_the_robots_own_trail():
    cfg = EnvConfig(size=9, robots=2, dynamic_obstacles=0, map="empty", sense_radius=2)
    w = World(cfg, 1, seed=0)
    w.place(robot_pos=[[[4, 4], [0, 0]]])
    w.step(torch.tensor([[4, 0]]))  # robot 0 right to (4, 5); robot 1 stays
    w.step(torch.tensor([[2, 0]]))  # down to (5, 5)
    window, _ = local_observation(w.known, w.dyn_pos, w.robot_pos, w.goals, 2, w.visited)
    trail = window[0, 0, 6]  # centre (2, 2) = (5, 5); (4, 4) is (1, 1), (4, 5) is (1, 2)
    assert trail.nonzero().tolist() == [[1, 1], [1, 2], [2, 2]]
    assert window[0, 1, 6].nonzero().tolist() == [[2, 2]]  # robot 1: only its own cell
    blank, _ = local_observation(w.known, w.dyn_pos, w.robot_pos, w.goals, 2)
    assert not blank[..., 6, :, :].any()


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_env__trail_channel_marks_where_each_obstacle_came_from(backend):
    cfg = EnvConfig(size=9, robots=1, dynamic_obstacles=2, map="empty", sense_radius=2,
                    speed=1.0, turn_prob=0.0)  # fmt: skip
    w = World(cfg, 1, seed=0, backend=backend)
    # obstacle 0 heads right along row 2; obstacle 1 sits in a corner it cannot leave
    w.place(robot_pos=[[[4, 4]]], dyn_pos=[[[2, 2], [8, 8]]], dyn_heading=[[3, 1]])
    assert torch.equal(w.dyn_last, w.dyn_pos)  # before any move: its own cell
    w.step(torch.tensor([[0]]))
    assert w.dyn_pos[0, 0].tolist() == [2, 3] and w.dyn_last[0, 0].tolist() == [2, 2]
    window, _, _ = w.observe(3, extras=True, trail=True)  # centre (3, 3) = (4, 4)
    assert window.shape[2] == 8
    assert window[0, 0, 1].nonzero().tolist() == [[1, 2]]  # now at (2, 3)
    assert window[0, 0, 7].nonzero().tolist() == [[1, 1]]  # came from (2, 2)
    w.step(torch.tensor([[0]]))
    assert w.dyn_last[0, 0].tolist() == [2, 3]
    assert w.observe(3, extras=True)[0].shape[2] == 7  # the channel only when asked


def test_env__goal_distance_channel_numba_equals_torch():
    gen = torch.Generator().manual_seed(0)
    cfg = EnvConfig(size=16, robots=6, dynamic_obstacles=6, p_occ=0.35)
    w = World(cfg, 8, seed=2)
    for _ in range(3):
        w.goals = torch.randint(-1, 16, (8, 6, 2), generator=gen)
        w.goals[..., 1] = torch.where(w.goals[..., 0] < 0, -1, w.goals[..., 1].clamp(min=0))
        for r in (1, 3, 5):
            for trail, extras, last in ((None, True, None), (w.visited, True, None),
                                        (w.visited, False, None), (w.visited, True, w.dyn_last)):  # fmt: skip
                args = (w.known, w.dyn_pos, w.robot_pos, w.goals, r, trail)
                ref = local_observation(*args, backend="torch", extras=extras, dyn_last=last)
                fast = local_observation(*args, backend="numba", extras=extras, dyn_last=last)
                assert torch.equal(ref[0], fast[0]) and torch.equal(ref[1], fast[1])
                assert ref[0].shape[2] == (5 if not extras else 7 if last is None else 8)
        w.step(torch.randint(0, 5, (8, 6), generator=gen))


class RecordingGoals(GoalProvider):
    """Remembers the fidelity it was given; sends every robot to its own cell."""

    def assign(self, world, need, fidelity):
        self.fidelity = fidelity.clone()
        return world.robot_pos.clone()


def test_env__fidelity_flows_to_the_goal_provider():
    provider = RecordingGoals(reassign_every=1)
    env = make_env(size=12, robots=2, dynamic_obstacles=0, batch_size=2, goal_provider=provider)
    td = env.reset()
    td["agents", "action"] = torch.zeros(2, 2, dtype=torch.long)
    td["agents", "fidelity"] = torch.tensor([[0.1, 0.2], [0.3, 0.4]])
    out = env.step(td)
    assert torch.allclose(provider.fidelity, td["agents", "fidelity"])
    # standing on one's goal is rewarded
    assert out["next", "agents", "reached"].all()
    assert (out["next", "agents", "reward"] > 0.9).all()


def test_env__rollout_with_autoreset_keeps_running():
    env = make_env(size=8, robots=2, dynamic_obstacles=1, batch_size=2, max_steps=5)
    td = env.rollout(12, break_when_any_done=False)
    assert td["next", "done"].any()
    assert (env.world.episode >= 1).all()


def test_env__reset_never_returns_an_explored_world():
    # 6x6 at high density: the free component is often sensed whole at t = 0
    env = make_env(size=6, robots=1, dynamic_obstacles=0, batch_size=16, p_occ=0.45, seed=3)
    td = env.reset()
    assert not td["done"].any()


def _infeasible_share(td) -> float:
    mask, action = td["agents", "action_mask"], td["agents", "action"]
    return (~mask.gather(-1, action.unsqueeze(-1))).float().mean().item()


def test_env__action_spec_carries_the_mask_so_random_actions_are_feasible():
    env = make_env(size=12, robots=4, dynamic_obstacles=4, batch_size=4, seed=1, max_steps=12)
    td = env.rollout(40, break_when_any_done=False)  # rand_action; episodes end and reset
    assert td["next", "done"].any()
    assert not td["agents", "action_mask"].all()  # some moves were infeasible to begin with
    assert _infeasible_share(td) == 0.0
    spec_mask = env.full_action_spec["agents", "action"].mask
    assert torch.equal(spec_mask, env.world.action_mask())  # the mask of the current state
    # a spec without the mask would draw infeasible moves (the check has teeth); the draws are
    # seeded here, so the check does not depend on the global RNG that earlier tests left
    mask = env.world.action_mask()
    assert not mask.all()
    env.full_action_spec["agents", "action"].update_mask(None)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        draws = [env.full_action_spec.rand()["agents", "action"] for _ in range(50)]
    assert any((~mask.gather(-1, a.unsqueeze(-1))).any() for a in draws)


def test_env__action_mask_transform_on_a_batched_env_across_partial_resets():
    from torchrl.envs import SerialEnv, TransformedEnv

    from vorl_trl.training import FeasibleActionMask

    make = lambda: make_env(size=12, robots=3, dynamic_obstacles=4, batch_size=2, seed=2)
    env = TransformedEnv(SerialEnv(2, make), FeasibleActionMask())
    # rand_action draws from torch's global generator; with this state one world of the
    # SerialEnv ends its episode at step 16 and is reset alone (a partial reset): TorchRL's
    # plain ActionMask then writes an all-False mask for the world beside it into the spec
    torch.manual_seed(6)
    td = env.rollout(20, break_when_any_done=False)
    assert td["next", "done"].any()  # the partial reset happened
    assert td.batch_size == (2, 2, 20) and _infeasible_share(td) == 0.0
    assert env.full_action_spec["agents", "action"].mask.any(-1).all()
    check_env_specs(env)
    # a TransformedEnv holds a copy of the spec: the transform keeps it current there too
    wrapped = TransformedEnv(make(), FeasibleActionMask())
    assert _infeasible_share(wrapped.rollout(20, break_when_any_done=False)) == 0.0


def test_env__group_map_and_per_agent_done_flags():
    env = make_env(size=12, robots=3, dynamic_obstacles=2, batch_size=3, seed=0, max_steps=6)
    assert env.group_map == {"agents": ["robot_0", "robot_1", "robot_2"]}
    assert ("agents", "done") in env.done_keys and "done" in env.done_keys
    td = env.rollout(14, break_when_any_done=False)
    for key in ("done", "terminated", "truncated"):
        root, robots = td["next", key], td["next", "agents", key]  # [B, T, 1], [B, T, N, 1]
        assert robots.shape == (3, 14, 3, 1)
        assert torch.equal(robots, root.unsqueeze(-2).expand_as(robots))
        assert td["agents", key].shape == (3, 14, 3, 1)  # and beside the root ones at t
    assert td["next", "agents", "truncated"].any()  # T_max = 6 within 14 steps
    # a robot-level partial reset resets its world
    td = env.reset()
    td["agents", "action"] = torch.zeros(3, 3, dtype=torch.long)
    env.step(td)
    out = env.reset(
        TensorDict(
            {"agents": TensorDict({"_reset": torch.tensor([[[True]] * 3, [[False]] * 3, [[False]] * 3])}, [3, 3])},
            batch_size=[3],
        )
    )  # fmt: skip
    assert env.world.t.tolist() == [0, 1, 1] and not out["agents", "done"].any()


def test_goals__due_kernel_equals_the_tensor_rule():
    # the numba world's `due` is one kernel; the torch world's the tensor rule it replaces
    from vorl_trl.env.goals import NearestFrontierGoals

    gen = torch.Generator().manual_seed(3)
    cfg = EnvConfig(size=12, robots=5, dynamic_obstacles=3)
    fast, ref = (World(cfg, 16, seed=4, backend=b) for b in ("numba", "torch"))
    provider = NearestFrontierGoals(reassign_every=3)
    mixed = 0
    for step in range(12):
        actions = torch.randint(0, 5, (16, 5), generator=gen)
        fast.step(actions)
        ref.step(actions)
        goals = torch.randint(-1, 12, (16, 5, 2), generator=gen)
        on_robot = torch.rand(16, 5, generator=gen) < 0.2
        goals = torch.where(on_robot.unsqueeze(2), fast.robot_pos, goals)  # some robots on their goal
        fast.goals, ref.goals = goals.clone(), goals.clone()
        due = provider.due(fast)
        assert torch.equal(due, provider.due(ref)), step
        mixed += bool(due.any() and not due.all())
    assert mixed >= 6  # steps where some robots are due and some are not


def test_env__new_cell_reward_pays_each_robots_first_seen_cells():
    """env.reward.new_cell: per robot, new_cell x the cells of its window (around its cell
    after the step) that the shared map held as unknown before the step; other terms off."""
    from vorl_trl.env.config import RewardConfig

    reward = RewardConfig(goal=0.0, step=0.0, no_move=0.0, collision=0.0, new_cell=0.5)
    env = make_env(size=16, robots=3, dynamic_obstacles=2, batch_size=2, seed=3, reward=reward)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    paid = 0.0
    for _ in range(6):
        w = env.world
        unknown = (w.known == 0).clone()  # [B, H, W] before the step
        active = ~w.done
        td["agents", "action"] = torch.randint(0, 5, (2, 3), generator=gen)
        td = env.step(td)
        R = w.cfg.sense_radius
        expect = torch.zeros(2, 3)
        for b in range(2):
            for i in range(3):
                r, c = w.robot_pos[b, i].tolist()
                expect[b, i] = unknown[b, max(r - R, 0) : r + R + 1, max(c - R, 0) : c + R + 1].sum()
        got = td["next", "agents", "reward"].squeeze(-1)
        assert torch.equal(got, 0.5 * expect * active.unsqueeze(1)), (got, expect)
        paid += float(got.sum())
        td = td["next"]
    assert paid > 0  # the windows met unknown cells, so the term was exercised
