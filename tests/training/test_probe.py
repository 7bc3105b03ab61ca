"""The branch-advantage probe: counterfactuals on a hand-made world, AUC on known data."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hand_worlds import Stay, hand_world

from vorl_trl.training.probe import (
    ALL_FEATURES,
    ProbePairs,
    auc,
    counterfactual_delta,
    cross_validated_auc,
)


def test_counterfactual__planner_walks_the_corridor_the_stay_policy_does_not():
    w = hand_world(["#######", "......?", "#######"], [(1, 0)], [(1, 5)])
    before = (w.robot_pos.clone(), w.known.clone(), w.t.clone())
    delta = counterfactual_delta(w, Stay(0), horizon=3, w_dist=2.0, worlds=torch.tensor([0]))
    # the planner moves 3 cells along the corridor (BFS progress 3, every cell was known): 2 x 3;
    # the stay policy makes no progress
    assert delta.tolist() == [[6.0]]
    assert torch.equal(w.robot_pos, before[0]) and torch.equal(w.known, before[1])
    assert torch.equal(w.t, before[2])  # the probe ran on copies


def test_counterfactual__new_cells_count_for_the_robot():
    w = hand_world(["???????", "...????", "???????"], [(1, 0)], [(1, 2)])
    delta = counterfactual_delta(w, Stay(0), horizon=2, w_dist=0.0, worlds=torch.tensor([0]))
    # radius 1, rows 0 and 2 unknown: the planner's robot at (1, 1) then (1, 2) observes the 6
    # unknown cells of columns 0..2 and then the 3 of column 3; the staying robot senses the 4
    # of columns 0..1 once
    assert delta.tolist() == [[9.0 - 4.0]]


def test_auc__ranks():
    assert auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1])) == pytest.approx(0.75)
    assert auc(np.array([1.0, 1.0]), np.array([0, 1])) == pytest.approx(0.5)
    assert np.isnan(auc(np.array([1.0, 2.0]), np.array([1, 1])))


def test_cross_validated_auc__finds_a_feature_that_carries_the_label():
    g = torch.Generator().manual_seed(0)
    M = 400
    z = torch.rand(M, len(ALL_FEATURES), generator=g)
    signal = z[:, ALL_FEATURES.index("dyn_density")]
    delta = torch.where(signal > 0.5, 1.0, -1.0)
    pairs = ProbePairs(z, delta, torch.arange(M) % 10, torch.zeros(M, dtype=torch.long))
    assert cross_validated_auc(pairs, ("dyn_density",)) > 0.95
    assert abs(cross_validated_auc(pairs, ("crowding",)) - 0.5) < 0.1
