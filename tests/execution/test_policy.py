"""The reactive policy network, its TorchRL actor and the `rl` executor."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from vorl_trl.env import EnvConfig, World, make_env
from vorl_trl.execution.base import EXECUTORS, REACTIVE
from vorl_trl.execution.policy import (
    ACTION,
    EpomPolicy,
    PolicyConfig,
    default_checkpoint,
    load_policy,
    make_actor_critic,
    policy_config_dict,
)
from vorl_trl.execution.rl_executor import RlExecutor

# the 7x7 window (R_obs = R_s = 3) and small convolutions these tests were written for
SMALL = {"obs_radius": 3, "conv_channels": [8, 16], "conv_strides": []}


def _random_inputs(B: int, N: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    obs = (torch.rand(B, N, 7, 7, 7, generator=g) < 0.3).float()
    goal_vec = torch.rand(B, N, 2, generator=g) * 2 - 1
    mask = torch.rand(B, N, 5, generator=g) < 0.4
    mask[..., 0] = True
    return obs, goal_vec, mask


def _biased_net(gru: bool = False) -> EpomPolicy:
    """A net whose unmasked choice would often be an infeasible move (large logit biases)."""
    net = EpomPolicy(PolicyConfig(**SMALL, gru=gru))
    with torch.no_grad():
        net.policy_head.bias.copy_(torch.tensor([-5.0, 5.0, 4.0, 3.0, 2.0]))
    return net


@pytest.mark.parametrize("gru", [False, True])
def test_policy__masked_actions_never_sampled(gru):
    torch.manual_seed(0)
    actor, _, _ = make_actor_critic(_biased_net(gru))
    obs, goal_vec, mask = _random_inputs(4, 64)
    agents = {"observation": obs, "goal_vec": goal_vec, "action_mask": mask}
    if gru:
        agents["rnn_h"] = torch.zeros(4, 64, 128)
    td = TensorDict({"agents": TensorDict(agents, [4, 64])}, [4])
    for _ in range(5):
        action = actor(td.clone())[ACTION]  # [B, N]
        assert mask.gather(-1, action.unsqueeze(-1)).all()


def test_policy__argmax_never_picks_masked_action():
    net = _biased_net()
    obs, goal_vec, mask = _random_inputs(8, 32, seed=1)
    action, h = net.act(obs, goal_vec, mask)
    assert h is None and action.shape == (8, 32)
    assert mask.gather(-1, action.unsqueeze(-1)).all()
    logits, value, _ = net(obs, goal_vec, mask)
    assert torch.isinf(logits[~mask]).all() and value.shape == (8, 32, 1)


def test_policy__config_rejects_too_many_convolutions():
    from vorl_trl.errors import ConfigError

    with pytest.raises(ConfigError, match="conv_channels"):
        EpomPolicy(PolicyConfig(**SMALL | {"conv_channels": [4, 4, 4, 4]}))


def test_policy__stride_two_first_convolution_keeps_the_window_centred():
    from vorl_trl.errors import ConfigError

    cfg = PolicyConfig(obs_radius=5, conv_channels=[16, 32], conv_strides=[2, 1])
    assert cfg.feature_sides == [5, 3]
    net = EpomPolicy(cfg)
    conv = net.trunk.conv[0]
    assert conv.stride == (2, 2)
    # the centre output of the strided convolution reads exactly the robot's 3x3 neighbourhood
    x = torch.zeros(1, 7, 11, 11, requires_grad=True)
    conv(x)[0, :, 2, 2].sum().backward()
    touched = x.grad[0].abs().sum(0) > 0
    assert touched[4:7, 4:7].all() and touched.sum() == 9
    obs = (torch.rand(3, 4, 7, 11, 11) < 0.3).float()
    mask = torch.ones(3, 4, 5, dtype=torch.bool)
    logits, value, _ = net(obs, torch.rand(3, 4, 2), mask)
    assert logits.shape == (3, 4, 5) and value.shape == (3, 4, 1)
    with pytest.raises(ConfigError, match="conv_strides"):
        PolicyConfig(obs_radius=5, conv_channels=[16, 32], conv_strides=[2]).validate()
    with pytest.raises(ConfigError, match="tile"):  # stride 3 leaves 2 of 11 columns unread
        PolicyConfig(obs_radius=5, conv_channels=[16], conv_strides=[3]).validate()


def test_rl_executor__observation_matches_env():
    env = make_env(size=16, robots=4, dynamic_obstacles=3, batch_size=3, seed=2, obs_extras=True)
    td = env.reset()
    executor = RlExecutor(net=EpomPolicy(PolicyConfig(**SMALL)))
    for _ in range(6):
        window, goal_vec, mask = executor.observation(env.world)
        assert torch.equal(window, td["agents", "observation"])
        assert torch.equal(goal_vec, td["agents", "goal_vec"])
        assert torch.equal(mask, td["agents", "action_mask"])
        td["agents", "action"] = executor.act(env.world).actions
        td = env.step(td)["next"]


@pytest.mark.parametrize("gru", [False, True])
def test_rl_executor__loads_a_checkpoint_and_acts_feasibly(tmp_path, gru):
    net = _biased_net(gru)
    path = tmp_path / "policy.pt"
    torch.save({"policy": net.state_dict(), "policy_config": policy_config_dict(net.cfg)}, path)
    loaded = load_policy(path)
    for a, b in zip(net.state_dict().values(), loaded.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    world = World(EnvConfig(size=12, robots=3, dynamic_obstacles=2), 2, seed=1)
    executor = EXECUTORS.cls("rl")(checkpoint=str(path))
    executor.reset(world)
    for _ in range(5):
        out = executor.act(world)
        assert out.actions.shape == (2, 3) and (out.branch == REACTIVE).all()
        assert world.action_mask().gather(-1, out.actions.unsqueeze(-1)).all()
        world.step(out.actions)


def test_policy__checkpoint_without_goal_distance_key_reads_five_channels(tmp_path):
    cfg = PolicyConfig(**SMALL, goal_distance=False, visited=False)
    net = EpomPolicy(cfg)
    new = ("goal_distance", "visited")
    legacy = {k: v for k, v in policy_config_dict(cfg).items() if k not in new}
    torch.save({"policy": net.state_dict(), "policy_config": legacy}, tmp_path / "old.pt")
    loaded = load_policy(tmp_path / "old.pt")
    assert loaded.cfg.channels == 5
    obs, goal_vec, mask = _random_inputs(2, 3)  # 7 channels: the last two are ignored
    assert torch.equal(loaded.act(obs, goal_vec, mask)[0], net.act(obs, goal_vec, mask)[0])


def test_policy__closer_moves_read_the_goal_distance_channel():
    from vorl_trl.execution.policy import closer_moves

    d = torch.full((1, 3, 3), 0.5)
    d[0, 0, 1], d[0, 2, 1], d[0, 1, 0], d[0, 1, 2] = 0.4, 0.6, 1.0, 0.4  # up, down, left, right
    assert closer_moves(d).tolist() == [[1.0, 0.0, 0.0, 1.0]]


@pytest.mark.skipif(not default_checkpoint().is_file(), reason="no shipped checkpoint yet")
def test_rl_executor__default_is_the_shipped_checkpoint():
    import json

    executor = RlExecutor()
    shipped = json.loads(default_checkpoint().with_suffix(".json").read_text())
    assert executor.net.cfg.obs_radius == shipped["config"]["policy"]["obs_radius"]
    world = World(EnvConfig(size=12, robots=2, dynamic_obstacles=2), 1, seed=0)
    assert executor.act(world).actions.shape == (1, 2)
