"""The fidelity gate: eq. 7-8 hysteresis and eq. 9-12 online adaptation, by hand."""

from __future__ import annotations

import math

import pytest
import torch

from vorl_trl.execution.features import FEATURE_SETS
from vorl_trl.execution.gate import (
    GATE_FEATURES,
    GateConfig,
    WarmStaticGate,
    gate_probability,
    hysteresis_counters,
    load_gate,
    online_update,
    pseudo_label,
    surrogate_score,
    switch_state,
)
from vorl_trl.execution.hybrid import initial_gate
from vorl_trl.training.gate_fit import fit_gate, save_gate


def test_gate__probability_is_logistic():
    z = torch.tensor([[[1.0, 0, 0, 0, 0, 0, 0, 2.0]]])
    w = torch.tensor([[[0.5, 0, 0, 0, 0, 0, 0, -1.0]]])
    p = gate_probability(z, w, torch.tensor([[0.25]]))
    assert p.item() == pytest.approx(1 / (1 + math.exp(-(0.5 - 2.0 + 0.25))))


def test_hysteresis__scripted_sequence_by_hand():
    # tau_H = 0.6, tau_L = 0.4, K = 2; s starts at 1 (planner)
    ps = [0.5, 0.3, 0.35, 0.45, 0.2, 0.7, 0.8, 0.9, 0.1]
    want_high = [0, 0, 0, 0, 0, 1, 2, 3, 0]
    want_low = [0, 1, 2, 0, 1, 0, 0, 0, 1]
    want_s = [1, 1, 0, 0, 0, 0, 1, 1, 1]
    c_h = torch.zeros(1, 1, dtype=torch.long)
    c_l = torch.zeros(1, 1, dtype=torch.long)
    s = torch.ones(1, 1, dtype=torch.bool)
    for p, h, lo, sw in zip(ps, want_high, want_low, want_s, strict=True):
        c_h, c_l = hysteresis_counters(torch.tensor([[p]]), c_h, c_l, 0.6, 0.4)
        s = switch_state(s, c_h, c_l, dwell=2)
        assert (c_h.item(), c_l.item(), int(s.item())) == (h, lo, sw)


def test_online_update__equals_eq_11_12_by_hand():
    z = torch.tensor([[[0.2, 1.0, 0.5, 0.8, 0.0, 0.3, 0.25, 1.0]]])
    w = torch.full((1, 1, 8), 0.1)
    b = torch.tensor([[-0.2]])
    p = gate_probability(z, w, b)
    q = torch.tensor([[1.5]])
    y = pseudo_label(q)
    eta, lam = 0.05, 0.01
    w2, b2 = online_update(w, b, z, p, y, q, eta, lam, margin=0.5)
    pv = p.item()
    for k in range(8):
        expect = 0.1 - eta * ((pv - 1.0) * z[0, 0, k].item() + lam * 0.1)
        assert w2[0, 0, k].item() == pytest.approx(expect, rel=1e-6)
    assert b2.item() == pytest.approx(-0.2 - eta * (pv - 1.0), rel=1e-6)


def test_online_update__no_step_below_the_margin():
    z = torch.rand(2, 3, 8)
    w, b = torch.rand(2, 3, 8), torch.rand(2, 3)
    q = torch.full((2, 3), 0.49)
    q[1, 2] = -0.6  # only this one is past the margin
    p = gate_probability(z, w, b)
    w2, b2 = online_update(w, b, z, p, pseudo_label(q), q, 0.1, 0.01, margin=0.5)
    changed = (w2 != w).any(-1)
    assert changed.tolist() == [[False, False, False], [False, False, True]]
    assert (b2 != b).tolist() == changed.tolist()


def test_pseudo_label__paper_and_branch_aware():
    q = torch.tensor([[1.0, -1.0, 1.0, -1.0]])
    share = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    assert pseudo_label(q).tolist() == [[1, 0, 1, 0]]
    assert pseudo_label(q, share, branch_aware=True).tolist() == [[1, 0, 0, 1]]


def test_surrogate_score__weights():
    cfg = GateConfig(w_cov=0.1, w_dist=1.0, w_risk=2.0, w_stall=0.5)
    q = surrogate_score(torch.tensor([10.0]), torch.tensor([3.0]), torch.tensor([1.0]), torch.tensor([2.0]), cfg)
    assert q.item() == pytest.approx(1.0 + 3.0 - 2.0 - 1.0)


def test_fit_gate__recovers_a_separable_rule(tmp_path):
    g = torch.Generator().manual_seed(0)
    z = torch.rand(2000, 8, generator=g)
    y = (z[:, 7] > 0.5).float()  # planner feasible -> planner
    w, b, before, after = fit_gate(z, y, l2=1e-4)
    assert after < before and w[7] > 5 * w[:7].abs().max()
    save_gate(tmp_path / "gate.pt", w, b, {"pairs": 2000})
    w2, b2, meta = load_gate(tmp_path / "gate.pt")
    assert torch.equal(w2, w) and meta["pairs"] == 2000 and len(GATE_FEATURES) == 8


def test_load_gate__missing_or_corrupt_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.pt"):
        load_gate(tmp_path / "nothere.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt"):
        load_gate(bad)


def test_comparative_label__which_branch_is_better_in_the_regime():
    from vorl_trl.execution.gate import comparative_label

    q = torch.tensor([[3.0, -1.0, 0.2, 2.0]])
    ran = torch.tensor([[1, 1, 0, 0]])  # planner, planner, reactive, reactive windows
    baseline = torch.tensor([[[1.0, 0.0]] * 4])  # reactive windows score 1, planner ones 0 here
    count = torch.tensor([[[5.0, 5.0]] * 4])
    y, labelled = comparative_label(q, ran, baseline, count, margin=0.5)
    # planner 3 >= reactive's 1: planner better; planner -1 < 1: reactive better;
    # reactive 0.2 vs planner's 0: |0.2| < margin, unlabelled; reactive 2 >= 0: reactive better
    assert y.tolist() == [[1.0, 0.0, 0.0, 0.0]]
    assert labelled.tolist() == [[True, True, False, True]]
    none = torch.zeros(1, 4, 2)
    assert not comparative_label(q, ran, baseline, none, 0.5)[1].any()  # no baseline yet


def test_adapt__comparative_baselines_follow_a_scripted_sequence():
    from vorl_trl.execution.algorithm import adapt, initial_state, push

    g = GateConfig(labelling="comparative", online=True, window=2, margin=0.1, w_cov=1.0,
                   w_dist=0.0, w_risk=0.0, w_stall=0.0)
    st = initial_state(1, 2, torch.zeros(8), torch.tensor(0.0), 2, torch.device("cpu"))
    z = torch.ones(1, 2, 8)
    due = torch.ones(1, 2, dtype=torch.bool)
    # window 1: robot 0 on the planner sees 4 new cells, robot 1 reactive sees 0
    for t in range(2):
        push(st.hist, torch.tensor([t]), "plan", torch.tensor([[True, False]]))
        push(st.hist, torch.tensor([t]), "cov", torch.tensor([[2.0, 0.0]]))
    st, q, y, labelled = adapt(st, z, torch.full((1, 2), 0.5), due, g)
    assert q.tolist() == [[4.0, 0.0]] and not labelled.any()  # no baselines before this window
    assert st.baseline[0, 0].tolist() == [0.0, 4.0] and st.baseline_n[0, 0].tolist() == [0.5, 0.5]
    # window 2: the same outcomes are now labelled against the other branch's running score
    st, q, y, labelled = adapt(st, z, torch.full((1, 2), 0.5), due, g)
    assert labelled.all() and y.tolist() == [[1.0, 1.0]]  # the planner is better for both
    assert (st.w > 0).all()  # p moves towards the planner


def test_initial_gate__prior_shifts_the_fitted_bias_only():
    """gate.prior is added to b0 of a warm or cold gate (0.0 in every preset since the shipped
    policy's choice); frozen weights keep their own bias."""
    names = FEATURE_SETS["vorl"]
    assert WarmStaticGate().prior == 0.0
    w0, b0 = initial_gate(WarmStaticGate(), names)
    w1, b1 = initial_gate(WarmStaticGate(prior=0.7), names)
    assert torch.equal(w0, w1) and abs(float(b1 - b0) - 0.7) < 1e-6 and w0.abs().sum() > 0
    assert float(initial_gate(GateConfig(prior=-0.5), GATE_FEATURES)[1]) == -0.5
    frozen = GateConfig(weights=[0.0] * len(GATE_FEATURES), bias=0.25, prior=3.0)
    assert float(initial_gate(frozen, GATE_FEATURES)[1]) == 0.25
