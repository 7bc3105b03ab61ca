# @package _global_
# Recipe, stage 2 of 2 of the shipped reactive policy (vorl_trl/assets/rl_policy.pt;
# docs/models/rl_policy.md): stage 1's command (+recipe=rl_policy_stage1, whose values this
# recipe takes through its defaults list) continued from stage 1's kept 41,025,536-frame
# checkpoint (fresh optimizer and counters) with the low densities added to the curriculum,
# D = 2, 8, 16, 32, 64, 128 and 192 (0.2-18 % of a 40x40 map's free cells: every evaluation
# density of both Table I maps).
#   vorl-train +recipe=rl_policy_stage1      # first: writes outputs/recipes/rl_policy_stage1
#   vorl-train +recipe=rl_policy_stage2      # ~11M frames, ~17 min on 2 cores
#   vorl-train +recipe=rl_policy_stage2 init_weights=OTHER_STAGE1_DIR/checkpoints/frames_F.pt
# The run of record was stopped after its 11,010,048-frame checkpoint; the shipped weights are
# its kept checkpoint checkpoints/frames_5046272.pt, chosen by a screen of the kept checkpoints
# (docs/experiments/reactive-policy.md), then exported with
#   python -m vorl_trl.training.export outputs/recipes/rl_policy_stage2 \
#     --checkpoint outputs/recipes/rl_policy_stage2/checkpoints/frames_5046272.pt \
#     --command "vorl-train +recipe=rl_policy_stage2"
defaults:
  - rl_policy_stage1

init_weights: outputs/recipes/rl_policy_stage1/checkpoints/frames_41025536.pt
collector:
  total_frames: 11_010_048
curriculum:
  dynamic_obstacles: [2, 8, 16, 32, 64, 128, 192]

hydra:
  run:
    dir: outputs/recipes/rl_policy_stage2
