# @package _global_
# Recipe of the paper's warm-start gate (vorl_trl/assets/gate_warm.pt, `gate.features=paper`;
# docs/models/gate_warm.md), a `vorl-pretrain-gate` run: self-supervised pairs of cold-gate
# hybrid rollouts on the SPEC's training distribution (conf/pretrain_gate.yaml's defaults: 2
# batches of 8 worlds, seed 5000, greedy goals), the paper's 8 features.
#   vorl-pretrain-gate +recipe=gate_warm                     # a few seconds
#   vorl-pretrain-gate +recipe=gate_warm checkpoint=null     # with the shipped reactive policy
# `checkpoint` is the hybrid's reactive branch during the rollouts: the run of record used
# +recipe=rl_policy_stage1's selected checkpoint; with stage 2's (the shipped rl_policy.pt) the
# same command gives the same pairs, weights and bias. The cold gate never leaves the dead
# band, so the dwell does not act; it is pinned to the value the record holds. Writes
# gate_warm.pt in the run dir.
checkpoint: outputs/recipes/rl_policy_stage1/checkpoints/frames_41025536.pt
gate:
  dwell: 3

hydra:
  run:
    dir: outputs/recipes/gate_warm
