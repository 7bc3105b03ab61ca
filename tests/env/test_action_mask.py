"""Random actions stay feasible through TorchRL's wrappers (env/action_mask.py)."""

from __future__ import annotations

from functools import partial

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.modules import RandomPolicy

from vorl_trl.env import action_mask, make_env
from vorl_trl.env.action_mask import LiveMaskCategorical, feasible_draw

# tiny dense worlds: many moves are blocked, episodes end (and worlds reset) within 50 steps
make = partial(
    make_env, size=10, robots=3, dynamic_obstacles=2, batch_size=3, seed=1, max_steps=15,
    p_occ=0.3,
)  # fmt: skip


def _infeasible(td) -> float:
    mask, action = td["agents", "action_mask"], td["agents", "action"]
    assert not mask.all()  # some moves were blocked: the check can fail
    return (~mask.gather(-1, action.unsqueeze(-1))).float().mean().item()


WRAPPERS = {
    "bare": make,
    "transformed": lambda: TransformedEnv(make(), StepCounter()),
    "serial": lambda: SerialEnv(2, make),
    "transformed_serial": lambda: TransformedEnv(SerialEnv(2, make), StepCounter()),
}


@pytest.mark.parametrize("wrapper", list(WRAPPERS))
def test_action_mask__rand_action_is_feasible_through_each_wrapper(wrapper):
    env = WRAPPERS[wrapper]()
    torch.manual_seed(0)
    td = env.rollout(50, break_when_any_done=False)  # rand_action at every step
    assert td["next", "done"].any()  # worlds reset on the way
    assert _infeasible(td) == 0.0
    # the user's own loop: rand_action(td), then step
    td, shares = env.reset(), []
    for _ in range(50):
        td = env.rand_action(td)
        shares.append(_infeasible(td))
        _, td = env.step_and_maybe_reset(td)
    assert max(shares) == 0.0
    env.close()


def test_action_mask__rand_action_is_feasible_in_a_parallel_env():
    # workers in other processes, the spec in this one (fork starts quicker than spawn)
    env = ParallelEnv(2, make, mp_start_method="fork")
    try:
        td = env.rollout(50, break_when_any_done=False)
        assert td["next", "done"].any()
        assert _infeasible(td) == 0.0
        outer = TransformedEnv(env, StepCounter())
        assert _infeasible(outer.rollout(50, break_when_any_done=False)) == 0.0
    finally:
        env.close()


@pytest.mark.parametrize("wrapper", ["bare", "serial"])
def test_action_mask__collector_without_a_policy_draws_feasible_moves(wrapper):
    torch.manual_seed(0)
    collector = Collector(WRAPPERS[wrapper](), policy=None, frames_per_batch=90, total_frames=450)
    shares = [_infeasible(batch) for batch in collector]
    collector.shutdown()
    assert len(shares) == 5 and max(shares) == 0.0


def test_action_mask__without_the_mask_the_same_draws_are_infeasible(monkeypatch):
    # the checks above have teeth: TorchRL's own draw from the batched env's spec, and a
    # clone of the env's spec that does not share the live mask, pick blocked moves
    monkeypatch.setattr(EnvBase, "rand_action", action_mask._base_rand_action)
    monkeypatch.setattr(RandomPolicy, "__call__", action_mask._base_random_policy_call)
    torch.manual_seed(0)
    assert _infeasible(SerialEnv(2, make).rollout(50, break_when_any_done=False)) > 0.05
    env = make()
    td = env.reset()
    stale = env.full_action_spec.clone()
    stale["agents", "action"]._holder = None  # a copy of the mask at reset, then it goes stale
    stale["agents", "action"].update_mask(torch.ones(3, 3, 5, dtype=torch.bool))
    td = env.rand_action(td)
    assert _infeasible(td) == 0.0
    td = RandomPolicy(stale)(td)
    assert _infeasible(td) > 0.0


def test_action_mask__clones_share_the_live_mask_and_expanded_copies_name_the_key():
    env = make()
    leaf = env.full_action_spec["agents", "action"]
    assert isinstance(leaf, LiveMaskCategorical) and leaf.is_live
    copy = env.full_action_spec.clone()["agents", "action"]
    env.reset()
    assert torch.equal(copy.mask, env.world.action_mask())  # updated after the clone was made
    wide = leaf.expand(2, *leaf.shape)
    assert not wide.is_live and wide.mask is None and wide.mask_key == ("agents", "action_mask")
    assert wide.shape == (2, 3, 3)


def test_action_mask__feasible_draw_keeps_to_the_mask_and_falls_back_on_empty_rows():
    mask = torch.tensor([[True, False, False], [False, False, True], [False, False, False]])
    fallback = torch.tensor([7, 7, 7])
    for _ in range(20):
        assert feasible_draw(mask, fallback).tolist() == [0, 2, 7]
