# @package _global_
# Recipe of MATS-LP's prior (vorl_trl/assets/mats_lp_prior.pt; docs/models/mats_lp_prior.md):
# PPO from random weights on the SPEC's training distribution (env=train: 64x64 maps, 64 robots,
# p_occ ~ U[0.15, 0.45], 32 dynamic obstacles), greedy goals, stale marks read as obstacles,
# conf/train.yaml's defaults otherwise; one stage.
#   vorl-train +recipe=mats_lp_prior                         # 26M frames, ~25 min on 2 cores
# The run of record was scheduled for 40M frames and stopped after its 26,017,792-frame
# checkpoint (the learning rate is constant, so nothing else depends on the total); it logged
# its periodic evaluation on the worlds of seed 5000 and kept a checkpoint every 2M frames, as
# pinned here.
threads: 2
collector:
  total_frames: 26_017_792
eval:
  every_frames: 2_000_000
  seed: 5000
logger:
  checkpoint_every_frames: 2_000_000
  progress_bar: "false"

hydra:
  run:
    dir: outputs/recipes/mats_lp_prior
