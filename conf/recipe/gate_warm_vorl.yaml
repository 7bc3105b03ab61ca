# @package _global_
# Recipe of the `vorl` warm gate (vorl_trl/assets/gate_warm_vorl.pt, used by gate=warm_static and
# gate=warm_adapt; docs/models/gate_warm_vorl.md), a `vorl-probe` run: branch-advantage probe
# pairs on the SPEC's training maps (env=train, seed 5000, obstacle counts 32 / 128 / 256 / 448
# cycled over 8 batches of 6 worlds, a probe every 8 steps), and a logistic gate on the `vorl`
# features fitted on every decided pair.
#   vorl-probe +recipe=gate_warm_vorl                        # ~5 min on one core
#   vorl-probe +recipe=gate_warm_vorl checkpoint=null        # for the shipped reactive policy
# `checkpoint` is the reactive policy the gate is fitted for: the kept checkpoint of
# +recipe=rl_policy_stage2 that ships as rl_policy.pt. Writes gate_warm_vorl.pt in the run dir.
defaults:
  - override /env: train

worlds: 6
batches: 8
every: 8
dynamic_obstacles: [32, 128, 256, 448]
seed: 5000
fit: vorl
checkpoint: outputs/recipes/rl_policy_stage2/checkpoints/frames_5046272.pt

hydra:
  run:
    dir: outputs/recipes/gate_warm_vorl
