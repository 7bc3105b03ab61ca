# vorl-train-dhc: DHC (algo=dhc) or PICO (algo=pico, with net.priority=true) by double dueling DQN
# with TorchRL. Typed by DqnTrainConfig (vorl_trl/training/dqn_config.py), where every default
# has its source (DHC: ZiyuanMa/DHC configs.py / worker.py / train.py; PICO: mail-ecnu/PICO).
# Frames are agent-frames (robot-steps). The published network and replay (128 channels, 3
# residual blocks, hidden 256, 16-step sequences) cost ~30x this CPU's budget: the shipped
# checkpoints override them (vorl_trl/assets/dhc_policy.json: the exact command; README).
defaults:
  - dqn_train_schema
  - _self_
  - override hydra/help: vorl
  - override hydra/job_logging: vorl

algo: dhc
seed: 0           # training seeds < 10 000 (evaluation uses >= 10 000)
device: cpu
threads: 1
resume: null
overwrite: false
max_wall_s: null  # end this sitting (with a checkpoint) after this many seconds
allocator: greedy # the allocator that hands out frontier goals during training

env:              # everything but size / robots / dynamic obstacles (the curriculum's)
  p_occ: 0.15     # static density ~ U[0.15, 0.45] per world (SPEC 5's training range; DHC: triangular(0, .33, .5))
  p_occ_max: 0.45

net:
  obs_radius: 4
  cnn_channels: 128
  res_blocks: 3
  latent_channels: 16
  hidden: 256
  comm_dim: 64
  comm_heads: 2
  comm_layers: 2
  max_comm: 3
  priority: false # true for algo=pico

dqn:
  gamma: 0.99
  n_step: 2
  seq_len: 16
  batch_size: 192
  lr: 1.0e-4
  lr_milestones: [200000, 400000]
  lr_decay: 0.5
  target_update: 2000
  grad_clip: 40.0
  alpha: 0.6
  beta: 0.4
  buffer_transitions: 524288
  learning_starts: 50000
  updates_per_batch: 4
  eps_base: 0.4
  eps_alpha: 7.0
  priority_coef: 0.5

curriculum:
  sizes: [10, 15, 15, 20, 20, 25, 25, 30, 35, 40]
  robots: [1, 1, 2, 2, 3, 3, 4, 4, 4, 4]
  pass_rate: 0.9
  window: 200
  dynamic_density: 0.01
  stat_share: 0.4   # DHC counts its 8 least-exploring actors of 20 in the pass rates

collector:
  total_frames: 600000000
  num_envs: 16
  steps_per_batch: 16

logger:
  tensorboard: true
  checkpoint_every_updates: 2000
  log_every: 1

hydra:
  help:
    app_name: vorl-train-dhc
    header: "vorl-train-dhc: train the DHC or PICO executor with TorchRL DQN"
  run:
    dir: outputs/train_dhc/${algo}/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/train_dhc/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
