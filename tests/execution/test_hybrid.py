"""Gate features on hand-made states; the hybrid executor against its two branches; recovery."""

from __future__ import annotations

import pytest
import torch
from hand_worlds import Stay, hand_world

from vorl_trl.env import EnvConfig, NearestFrontierGoals, World
from vorl_trl.env.goals import GoalProvider
from vorl_trl.execution.astar import AstarExecutor
from vorl_trl.execution.base import PLANNER, REACTIVE, RECOVERY, RandomExecutor
from vorl_trl.execution.features import blockage, crowding, gate_features, unknown_ratio
from vorl_trl.execution.gate import GateConfig
from vorl_trl.execution.hybrid import (
    HybridExecutor,
    HybridExecutorConfig,
    RuleExecutor,
    RuleExecutorConfig,
)
from vorl_trl.execution.loop import advance, decide, run_step
from vorl_trl.planning.bfs import UNREACHABLE


def empty_world(robots: int, size: int = 12, **kw) -> World:
    cfg = EnvConfig(size=size, robots=robots, dynamic_obstacles=kw.pop("dynamic", 0), map="empty",
                    sense_radius=kw.pop("sense_radius", 1), **kw)
    return World(cfg, 1, seed=0)


def test_features__hand_made_state():
    w = empty_world(3)
    w.place(robot_pos=[[[0, 0], [0, 2], [5, 5]]], goals=[[[0, 3], [-1, -1], [5, 9]]])
    dist = torch.tensor([[3, UNREACHABLE, 4]], dtype=torch.int32)
    ok = torch.tensor([[True, False, True]])
    stuck = torch.tensor([[False, True, False]])
    z = gate_features(w, dist, ok, stuck, interaction_radius=2, unknown_radius=1)[0]
    # 1 crowding: robots 0 and 1 are 2 apart (Manhattan), robot 2 is alone; N - 1 = 2
    assert z[:, 0].tolist() == pytest.approx([0.5, 0.5, 0.0])
    assert z[:, 1].tolist() == [0.0, 1.0, 0.0]
    # 3 distance / (H + W), 1 without a goal
    assert z[:, 2].tolist() == pytest.approx([3 / 24, 1.0, 4 / 24])
    # 4 feasible ratio: the corner robot has stay, down, right
    assert z[0, 3].item() == pytest.approx(3 / 5) and z[2, 3].item() == 1.0
    # 5 unknown around the robot: just sensed, so none; 6 around the goal (0, 3): the
    # robot at (0, 2) saw columns 1..3 of rows 0..1, so column 4 is unknown: 2 of 6 cells
    assert z[:, 4].tolist() == [0.0, 0.0, 0.0]
    assert z[0, 5].item() == pytest.approx(2 / 6) and z[1, 5].item() == 1.0
    # 7 blockage: corner robot has 2 edges of 4 blocked; robot 1 at (0, 2) has the edge
    assert z[0, 6].item() == pytest.approx(0.5) and z[1, 6].item() == pytest.approx(0.25)
    assert z[:, 7].tolist() == [1.0, 0.0, 1.0]


def test_features__crowding_single_robot_is_zero():
    assert crowding(torch.tensor([[[3, 3]]]), 3).tolist() == [[0.0]]


def test_features__blockage_counts_teammates():
    w = empty_world(2)
    w.place(robot_pos=[[[4, 4], [4, 5]]])
    assert blockage(w)[0].tolist() == pytest.approx([0.25, 0.25])


def test_features__unknown_ratio_off_grid_cells_ignored():
    known = torch.zeros(1, 4, 4, dtype=torch.int8)
    known[0, :2, :2] = 1
    r = unknown_ratio(known, torch.tensor([[[0, 0]]]), 1)
    assert r.item() == 0.0  # the 4 on-grid cells of the window are known


def run(world: World, executor, steps: int | None = None):
    """The rollout's steps (`run_step`: fidelity -> goals -> act -> step -> observe) until the
    worlds are done or `steps`; returns the actions and branches, stacked [T, B, N]."""
    provider = NearestFrontierGoals(5)
    executor.reset(world)
    acts, branches = [], []
    n = 0
    while not world.done.all() and (steps is None or n < steps):
        out = run_step(world, provider, executor).out
        acts.append(out.actions)
        branches.append(out.branch)
        n += 1
    return torch.stack(acts), torch.stack(branches)


def frozen(bias: float, **kw) -> GateConfig:
    return GateConfig(weights=[0.0] * 8, bias=bias, **kw)


def test_hybrid__planner_gate_is_the_astar_executor():
    cfg = EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=80)
    a, _ = run(World(cfg, 3, seed=2), AstarExecutor())
    hyb = HybridExecutor(HybridExecutorConfig(recovery=False, no_path="stay"), frozen(20.0),
                         RandomExecutor(0))
    h, branch = run(World(cfg, 3, seed=2), hyb)
    assert torch.equal(a, h) and (branch == PLANNER).all()


def test_hybrid__reactive_gate_is_the_reactive_executor():
    cfg = EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=80)
    r, _ = run(World(cfg, 3, seed=2), RandomExecutor(5))
    hyb = HybridExecutor(HybridExecutorConfig(recovery=False), frozen(-20.0, dwell=1), RandomExecutor(5))
    h, branch = run(World(cfg, 3, seed=2), hyb)
    assert torch.equal(r, h) and (branch == REACTIVE).all()


def test_recovery__triggers_on_a_scripted_stall():
    w = empty_world(1, size=20)
    w.place(robot_pos=[[[10, 10]]])
    gate = frozen(-20.0, dwell=1, window=4)  # always reactive, and the reactive policy stays
    hyb = HybridExecutor(HybridExecutorConfig(recovery_steps=2), gate, Stay(0))
    _, branch = run(w, hyb, steps=8)
    seq = branch[:, 0, 0].tolist()
    # 4 steps without progress (no BFS progress, no new cells) -> 2 recovery steps
    assert seq[:4] == [REACTIVE] * 4 and seq[4:6] == [RECOVERY] * 2
    assert hyb.recoveries.item() >= 1


class Alternating(GoalProvider):
    """A scripted allocator: every robot is reassigned every step, to goals[t % 2] ([2, N, 2])
    (through the allocator interface: `due` and `assign`)."""

    def __init__(self, goals: list[list[tuple[int, int]]]):
        super().__init__()
        self.goals = torch.tensor(goals, dtype=torch.long)

    def due(self, world: World) -> torch.Tensor:
        return ~world.done.unsqueeze(1).expand(world.B, world.N)

    def assign(self, world: World, need: torch.Tensor, fidelity: torch.Tensor) -> torch.Tensor:
        return self.goals[world.t % 2]


def _oscillating(oscillation_from: str, steps: int = 8) -> tuple[list[list[int]], list[int]]:
    """Robot 0 is sent to (0, 0) and (0, 7) in turn: it steps left and right, its goal distance
    goes 0, 6, 0, ... and the gate (only a weight on goal_distance, dwell 1) flips every step,
    while its executed branch (switch rule: the planner while it has a path) stays the planner.
    Robot 1 is sent to (1, 7) and behind the wall in turn: its branch flips with the path
    (planner, reactive, ...), its goal distance stays >= 0.25 and its gate state stays put.
    Returns the branches [step][robot] and the recovery activations per robot."""
    world = hand_world(["........", "........", "########", "?......."], [(0, 1), (1, 1)])
    gate = GateConfig(weights=[0, 0, -40, 0, 0, 0, 0, 0], bias=6.0, dwell=1)  # paper features
    cfg = HybridExecutorConfig(switch="rule", recovery_on=["oscillation"], oscillation_from=oscillation_from,
                               recovery_mode="reactive", recovery_steps=20)  # fmt: skip
    hyb = HybridExecutor(cfg, gate, Stay(0))
    hyb.reset(world)
    goals = Alternating([[(0, 0), (1, 7)], [(0, 7), (3, 4)]])  # hand worlds start at t = 0
    branches = []
    for _ in range(steps):
        out = decide(world, goals, hyb)
        branches.append(out.branch[0].tolist())
        advance(world, hyb, out)
    return branches, hyb.recoveries[0].tolist()


def _recovering_from(branch: list[int]) -> int | None:
    """The step from which a robot's branch is RECOVERY to the end (None: it never recovers)."""
    if RECOVERY not in branch:
        return None
    first = branch.index(RECOVERY)
    assert branch[first:] == [RECOVERY] * (len(branch) - first), branch
    return first


def test_recovery__triggers_on_gate_flips_not_on_branch_flips():
    # oscillation_from gate: robot 0's gate flips (one per step) start its recovery once
    # three of them are in the window; robot 1's branch flips do not count
    branches, recoveries = _oscillating("gate")
    r0, r1 = [b[0] for b in branches], [b[1] for b in branches]
    assert _recovering_from(r0) in (2, 3) and r0[:2] == [PLANNER] * 2
    assert _recovering_from(r1) is None and r1[:4] == [PLANNER, REACTIVE, PLANNER, REACTIVE]
    # one activation: its gate keeps flipping while it recovers, which starts no new one
    assert recoveries == [1, 0]
    # oscillation_from branch: robot 1's branch flips (steps 1, 2, 3, ...) count, not robot 0's gate
    branches, recoveries = _oscillating("branch")
    r0, r1 = [b[0] for b in branches], [b[1] for b in branches]
    assert _recovering_from(r1) in (3, 4) and r1[:3] == [PLANNER, REACTIVE, PLANNER]
    assert r0 == [PLANNER] * len(r0) and recoveries == [0, 1]


def test_rule__planner_with_reactive_fallback():
    cfg = EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=60)
    rule = RuleExecutor(RuleExecutorConfig(), RandomExecutor(0))
    _, branch = run(World(cfg, 2, seed=1), rule)
    assert ((branch == PLANNER) | (branch == REACTIVE)).all() and (branch == PLANNER).any()
    # robot 0's goal is walled off (no path: the reactive branch, here a policy that stays),
    # robot 1's is the cell to its right (the planner moves it right)
    world = hand_world(["..#..", "..#.?"], [(0, 0), (1, 0)], [(0, 4), (1, 1)])  # (1,4): a frontier
    assert not world.done.any()
    rule = RuleExecutor(RuleExecutorConfig(), Stay(0))
    rule.reset(world)
    out = rule.act(world)
    assert out.branch.tolist() == [[REACTIVE, PLANNER]] and out.actions.tolist() == [[0, 4]]


def test_hybrid__bad_config_fails_clearly():
    with pytest.raises(ValueError, match="tau_high"):
        HybridExecutor(HybridExecutorConfig(), GateConfig(tau_high=0.3, tau_low=0.4), RandomExecutor(0))
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        HybridExecutor(HybridExecutorConfig(), GateConfig(init="warm", checkpoint="missing.pt"), RandomExecutor(0))


def test_rule__reports_the_warm_gate_fidelity_without_switching_on_it():
    cfg = EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=40)
    world = World(cfg, 2, seed=1)
    rule = RuleExecutor(RuleExecutorConfig(), RandomExecutor(0))
    rule.reset(world)
    p = rule.fidelity(world)
    assert p.shape == (2, 3) and ((p > 0) & (p < 1)).all()
    plain = RuleExecutor(RuleExecutorConfig(fidelity=False), RandomExecutor(0))
    plain.reset(world)
    assert plain.fidelity(world) is None


def corridor(**kw) -> World:
    """Row 1 is a corridor from (1, 0) to the unknown cell (1, 6); row 0 and 2 are walls."""
    from hand_worlds import hand_world

    return hand_world(["#######", "......?", "#######"], [(1, 0)], [(1, 5)], **kw)


def step(world: World, executor) -> tuple[int, int]:
    """One rollout step without an allocator (goals stay as set): (action, branch) of robot 0."""
    executor.fidelity(world)
    out = executor.act(world)
    executor.observe(world, out, world.step(out.actions))
    return int(out.actions[0, 0]), int(out.branch[0, 0])


def test_hybrid__no_path_stay_waits_out_a_two_step_dead_end():
    w = corridor(stale_marks="blocked")
    w.known[0, 1, 3] = 2  # a dynamic obstacle's mark cuts the only corridor (out of view)
    w.refresh()
    hyb = HybridExecutor(HybridExecutorConfig(no_path="stay"), frozen(20.0), Stay(0))
    hyb.reset(w)
    seq = [step(w, hyb), step(w, hyb)]
    assert seq == [(0, PLANNER), (0, PLANNER)]  # waits on the planner branch, goal kept
    w.known[0, 1, 3] = 1  # the corridor is seen free again
    w.refresh()
    assert step(w, hyb) == (4, PLANNER)  # moves on along the corridor
    assert hyb.recoveries.sum().item() == 0
    # the default, Algorithm 1 (no_path reactive), hands the dead-end step to the reactive branch
    w = corridor(stale_marks="blocked")
    w.known[0, 1, 3] = 2
    w.refresh()
    default = HybridExecutor(HybridExecutorConfig(), frozen(20.0), Stay(0))
    default.reset(w)
    assert step(w, default)[1] == REACTIVE


def test_hybrid__planner_robots_keep_the_priority_rule():
    from hand_worlds import hand_world

    w = hand_world(["?.....?", "......."], [(0, 1), (0, 3)], [(0, 2), (0, 2)])
    hyb = HybridExecutor(HybridExecutorConfig(recovery=False), frozen(20.0), Stay(0))
    hyb.reset(w)
    hyb.fidelity(w)
    out = hyb.act(w)
    assert out.actions[0].tolist() == [4, 0]  # robot 1 waits for robot 0 (lower index)
    plain = HybridExecutor(HybridExecutorConfig(recovery=False, priority=False), frozen(20.0), Stay(0))
    plain.reset(w)
    plain.fidelity(w)
    assert plain.act(w).actions[0].tolist() == [4, 3]  # both aim at (0, 2): the world blocks both


def test_hybrid__reset_with_a_mask_clears_only_those_worlds():
    cfg = EnvConfig(size=16, robots=3, dynamic_obstacles=4, max_steps=40)
    world = World(cfg, 3, seed=1)
    hyb = HybridExecutor(HybridExecutorConfig(), frozen(-20.0, dwell=1), RandomExecutor(0))
    run(world, hyb, steps=6)  # p ~ 0: every robot has switched to the reactive branch
    assert not hyb.state.s.any() and (hyb.state.c_low > 0).all()
    hyb.reset(world, torch.tensor([True, False, True]))
    assert hyb.state.s.tolist() == [[True] * 3, [False] * 3, [True] * 3]
    assert (hyb.state.c_low[[0, 2]] == 0).all() and (hyb.state.c_low[1] > 0).all()
