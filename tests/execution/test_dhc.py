"""DHC / PICO executors (executor=dhc, executor=pico): observation, communication, masks."""

from __future__ import annotations

import pytest
import torch

from tests.hand_worlds import hand_world
from vorl_trl.env import EnvConfig, World
from vorl_trl.env.goals import NearestFrontierGoals
from vorl_trl.execution.base import EXECUTORS
from vorl_trl.execution.dhc import (
    DhcExecutor,
    DhcNet,
    DhcNetConfig,
    PicoExecutor,
    comm_mask,
    dhc_observation,
    goal_fields,
    heuristic_channels,
)

TINY = dict(cnn_channels=8, res_blocks=1, hidden=16, comm_dim=8)


def test_dhc__heuristic_channels_on_a_hand_made_world():
    # a wall with one gap; the goal (G) at (1, 5); the robot at (3, 1); (0, 6) unknown (a
    # frontier keeps the episode going; off the paths and outside the robot's window)
    rows = [
        "......?",
        ".....G.",
        "##.####",
        ".......",
    ]
    world = hand_world([r.replace("G", ".") for r in rows], robots=[(3, 1)], goals=[(1, 5)])
    assert not world.done.any()
    field = goal_fields(world)[0, 0]  # [H, W]
    assert field[1, 5] == 0 and field[2, 2] == 4 and field[3, 1] == 6
    h = heuristic_channels(goal_fields(world), world.robot_pos, radius=2)[0, 0]  # [4, 5, 5]
    up, down, left, right = h  # window rows 1..5 of the map around (3, 1) (rows 1..5, cols -1..3)
    # at the robot (window centre): only "right" gets closer (towards the gap at column 2)
    assert [bool(c[2, 2]) for c in h] == [False, False, False, True]
    # at the gap (2, 2) (window (1, 3)): "up" leads towards the goal
    assert [bool(c[1, 3]) for c in h] == [True, False, False, False]
    # at (3, 2) under the gap: "up" (into the gap) and nothing else
    assert [bool(c[2, 3]) for c in h] == [True, False, False, False]
    # walls and off-grid cells carry no heuristic
    assert not h[:, 1, 2].any() and not h[:, :, 0].any()
    obs = dhc_observation(world, radius=2)[0, 0]  # [6, 5, 5]
    assert obs.shape == (6, 5, 5) and obs.dtype == torch.uint8
    assert obs[0, 1, 2] == 1 and obs[0, 1, 3] == 0  # wall at (2, 1), gap at (2, 2)
    assert obs[0, :, 0].all()  # column -1 is off the grid: an obstacle
    assert torch.equal(obs[2:].bool(), h)


def test_dhc__other_robots_channel_and_unknown_cells():
    world = hand_world(["....", "..??", "...."], robots=[(0, 0), (2, 1)], goals=[(0, 3), (2, 3)])
    obs = dhc_observation(world, radius=2)
    assert obs[0, 0, 1, 4, 3] == 1 and obs[0, 0, 1].sum() == 1  # robot 1 at offset (+2, +1)
    assert obs[0, 0, 1, 2, 2] == 0  # not itself
    # unknown cells are neither obstacles nor on a known path
    assert obs[0, 0, 0, 3, 4] == 0 and not obs[0, 0, 2:, 3, 4].any()


def test_dhc__comm_mask_in_view_and_at_most_two_teammates():
    # robot 0 at the origin; 1, 2, 3 in its view (radius 4) at growing distance; 4 out of view
    pos = torch.tensor([[[0, 0], [1, 0], [0, 2], [3, 3], [0, 5]]])
    m = comm_mask(pos, radius=4, max_comm=3)[0]
    assert m[0].tolist() == [True, True, True, False, False]  # itself and the two nearest
    assert not m[0, 4] and not m[4, 0]  # out of view both ways
    assert (m.sum(-1) <= 3).all() and m.diagonal().all()
    # PICO: only teammates of higher priority (robot 0 the lowest: it reads 1 and 2)
    prio = torch.tensor([[0.0, 3.0, 2.0, 1.0, 4.0]])
    mp = comm_mask(pos, radius=4, max_comm=3, priority=prio)[0]
    assert mp[0].tolist() == [True, True, True, False, False]
    assert mp[1].tolist() == [False, True, False, False, False]  # the highest in its view: nobody
    assert mp[2].tolist() == [False, True, True, False, True]  # 1 and 4 (in view at 3)
    assert not (mp & mp.transpose(0, 1) & ~torch.eye(5, dtype=torch.bool)).any()  # one way only


@pytest.mark.parametrize("priority", [False, True])
def test_dhc__message_reaches_only_teammates_in_view(priority):
    """Changing robot 2's observation changes robot 0's Q when 2 is in view (and, for PICO,
    has the higher priority), never when it is out of view."""
    torch.manual_seed(0)
    net = DhcNet(DhcNetConfig(**TINY, priority=priority)).eval()
    if priority:  # make robot 2 the higher-priority one: the head reads the hidden state only
        torch.nn.init.zeros_(net.priority_head.weight)
        torch.nn.init.zeros_(net.priority_head.bias)  # equal priorities: the lower index leads
    obs = (torch.rand(1, 3, 6, 9, 9) < 0.3).to(torch.uint8)
    h = torch.zeros(1, 3, 16)
    other = obs.clone()
    other[0, 2] = 1 - other[0, 2]
    for pos2, seen in (((2, 2), True), ((0, 9), False)):
        pos = torch.tensor([[[0, 0], [20, 20], list(pos2)]])
        with torch.no_grad():
            q0 = net.step(obs, pos, h)[0][0, 0]
            q1 = net.step(other, pos, h)[0][0, 0]
        # PICO with equal priorities: robot 0 (lower index) is the higher one and reads nobody
        expect = seen and not priority
        assert (not torch.allclose(q0, q1)) == expect, (pos2, priority)
    if priority:  # robot 2 reads robot 0 (the higher priority) when in view
        pos = torch.tensor([[[0, 0], [20, 20], [2, 2]]])
        a = obs.clone()
        a[0, 0] = 1 - a[0, 0]
        with torch.no_grad():
            assert not torch.allclose(net.step(obs, pos, h)[0][0, 2], net.step(a, pos, h)[0][0, 2])


@pytest.mark.parametrize("cls", [DhcExecutor, PicoExecutor])
def test_dhc_executor__masked_actions_never_chosen(cls):
    torch.manual_seed(1)
    net = DhcNet(DhcNetConfig(**TINY, priority=cls is PicoExecutor))
    with torch.no_grad():  # a head that prefers moves everywhere, so the mask has work to do
        net.value.bias.fill_(0.0)
        net.adv.bias.copy_(torch.tensor([-5.0, 1.0, 2.0, 3.0, 4.0]))
    world = World(EnvConfig(size=16, robots=4, dynamic_obstacles=4, p_occ=0.35), 6, seed=3)
    goals = NearestFrontierGoals(5)
    goals.update(world)
    ex = cls(net=net)
    ex.reset(world)
    for _ in range(30):
        mask = world.action_mask()
        out = ex.act(world)
        assert mask.gather(2, out.actions.unsqueeze(2)).all()
        assert (ex.last_mask.sum(-1) <= 3).all()
        world.step(out.actions)
        goals.update(world)


def test_dhc_executor__registered_and_missing_checkpoint_is_one_line(tmp_path):
    assert EXECUTORS.cls("dhc") is DhcExecutor and EXECUTORS.cls("pico") is PicoExecutor
    from vorl_trl.errors import ConfigError

    with pytest.raises(ConfigError, match="no checkpoint"):
        DhcExecutor(checkpoint=tmp_path / "none.pt")


def test_dhc_net__config_rejects_invalid():
    from vorl_trl.errors import ConfigError

    with pytest.raises(ConfigError, match="net.hidden"):
        DhcNetConfig(hidden=0).validate()
    with pytest.raises(ConfigError, match="net.priority"):
        DhcNetConfig(priority=1).validate()
