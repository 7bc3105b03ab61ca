# @package _global_
# Recipe of the DHC executor's weights (vorl_trl/assets/dhc_policy.pt, executor=dhc;
# docs/models/dhc_policy.md), a `vorl-train-dhc` run from random weights: DHC's learning setup
# (conf/train_dhc.yaml's defaults, each with its source) with a narrower network (32 channels,
# 1 residual block, hidden 128, messages of 32) and 1-step replay of a stored GRU state, so that
# an update fits the budget of one CPU core.
#   vorl-train-dhc +recipe=dhc_policy                        # ~60 min on one core
#   vorl-train-dhc +recipe=dhc_policy collector.total_frames=600000000 max_wall_s=3600
# The budget of record was 60 minutes of one core (`max_wall_s=3600`), in which the run
# collected 1,282,560 agent-frames (19,260 gradient steps); the recipe stops at that frame count
# instead, so that a rebuild does the same work on any machine. The second command above is
# the wall-clock budget itself.
net:
  cnn_channels: 32
  res_blocks: 1
  hidden: 128
  comm_dim: 32
dqn:
  seq_len: 1
  buffer_transitions: 131_072
collector:
  total_frames: 1_282_560

hydra:
  run:
    dir: outputs/recipes/dhc_policy
