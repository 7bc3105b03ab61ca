# @package _global_
# Recipe of the PICO executor's weights (vorl_trl/assets/pico_policy.pt, executor=pico;
# docs/models/pico_policy.md), a `vorl-train-dhc` run from random weights: +recipe=dhc_policy's
# network and replay with PICO's priority head and its ICBS-labelled priorities (algo=pico).
#   vorl-train-dhc +recipe=pico_policy                       # ~60 min on one core
#   vorl-train-dhc +recipe=pico_policy collector.total_frames=600000000 max_wall_s=3600
# The budget of record was 60 minutes of one core (`max_wall_s=3600`), in which the run
# collected 1,205,504 agent-frames (18,056 gradient steps); the recipe stops at that frame
# count instead (the second command above is the wall-clock budget itself).
defaults:
  - dhc_policy

algo: pico
net:
  priority: true
collector:
  total_frames: 1_205_504

hydra:
  run:
    dir: outputs/recipes/pico_policy
