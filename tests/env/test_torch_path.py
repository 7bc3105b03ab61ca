"""The device-agnostic (CUDA) path: what runs when the device is not the CPU, checked on the CPU."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from vorl_trl.env import ConfigError, make_env
from vorl_trl.env.goals import nearest_frontier
from vorl_trl.env.kernels import nearest_frontier_kernel
from vorl_trl.env.world import resolve_backend

KERNELS = (("vorl_trl.env.world", "step_kernel"), ("vorl_trl.env.world", "action_mask_kernel"),
           ("vorl_trl.env.observation", "observation_kernel"),
           ("vorl_trl.env.goals", "nearest_frontier_kernel"), ("vorl_trl.env.goals", "due_kernel"))  # fmt: skip


def test_backend__cuda_takes_the_tensor_functions():
    cuda = torch.device("cuda")  # a device object needs no GPU
    assert resolve_backend("auto", cuda) == "torch"
    assert resolve_backend("auto", torch.device("cpu")) == "numba"
    with pytest.raises(ConfigError, match="CPU only"):
        resolve_backend("numba", cuda)


def test_torch_path__steps_without_any_numba_kernel(monkeypatch):
    # the backend a CUDA env gets, forced on the CPU: every numba kernel the env could call raises
    import importlib

    def forbidden(*args):
        raise AssertionError("a numba kernel ran on the torch path")

    for module, name in KERNELS:
        monkeypatch.setattr(importlib.import_module(module), name, forbidden)
    for extras in (False, True):
        env = make_env(size=12, robots=3, dynamic_obstacles=4, batch_size=4, seed=1,
                       backend="torch", obs_extras=extras, max_steps=20)  # fmt: skip
        assert env.world.backend == "torch"
        td = env.reset()
        for _ in range(25):  # past max_steps: autoreset included
            td = env.rand_action(td)
            _, td = env.step_and_maybe_reset(td)
    with pytest.raises(AssertionError, match="numba kernel"):  # the CPU default does use them
        make_env(size=12, robots=3, dynamic_obstacles=4, batch_size=4).rand_step()


@settings(max_examples=60, deadline=None)
@given(H=st.integers(2, 14), W=st.integers(2, 14), p=st.floats(0.0, 0.3), seed=st.integers(0, 10**6))
def test_nearest_frontier__tensor_path_equals_the_kernel(H, W, p, seed):
    g = torch.Generator().manual_seed(seed)
    B, N = 3, 3
    frontier = torch.rand(B, H, W, generator=g) < p
    pos = torch.stack((torch.randint(0, H, (B, N), generator=g),
                       torch.randint(0, W, (B, N), generator=g)), -1)  # fmt: skip
    goals = torch.randint(-1, 3, (B, N, 2), generator=g)
    need = torch.rand(B, N, generator=g) < 0.7
    want = goals.clone()
    nearest_frontier_kernel(frontier.numpy(), pos.numpy(), need.numpy(), want.numpy())
    assert torch.equal(nearest_frontier(frontier, pos, goals, need), want)
