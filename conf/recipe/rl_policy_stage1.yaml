# @package _global_
# Recipe, stage 1 of 2 of the shipped reactive policy (vorl_trl/assets/rl_policy.pt;
# docs/models/rl_policy.md): PPO from random weights in the evaluation's setting (40x40 maps,
# 4 robots, the coupled allocator's goals, stale marks read as free), a density curriculum over
# D = 32, 64, 128 and 192 dynamic obstacles, a checkpoint kept every 1M agent-frames.
#   vorl-train +recipe=rl_policy_stage1                      # ~48M frames, ~70 min on 2 cores
#   vorl-train +recipe=rl_policy_stage1 collector.total_frames=65536 hydra.run.dir=DIR  # a try
# The run of record was scheduled for 60M frames and stopped after its 48,037,888-frame
# checkpoint (nothing in the schedule depends on the total: the learning rate is constant), so
# the recipe stops there. Stage 2 (+recipe=rl_policy_stage2) starts from the kept checkpoint
# checkpoints/frames_41025536.pt, chosen by a screen of the kept checkpoints
# (docs/experiments/reactive-policy.md). Every value a field's default already holds is left to
# it; `vorl-train +recipe=rl_policy_stage1 --cfg job` prints the composed config.
defaults:
  - override /allocator: coupled

threads: 2
policy:
  stale_marks: passable
env:
  size: 40
  robots: 4
collector:
  num_envs: 256
  total_frames: 48_037_888
curriculum:
  dynamic_obstacles: [32, 64, 128, 192]
  iterations_per_stage: 8
eval:
  every_frames: 2_000_000
  num_envs: 64
  fixed_worlds: true
  dynamic_obstacles: [64, 128]
logger:
  keep_checkpoints: true
  checkpoint_every_frames: 1_000_000
  progress_bar: "false"

hydra:
  run:
    dir: outputs/recipes/rl_policy_stage1
