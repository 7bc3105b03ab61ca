env:
  size: 40
  height: null
  width: null
  robots: 4
  dynamic_obstacles: 32
  p_occ: 0.15
  p_occ_max: 0.45
  map: null
  start: uniform
  pattern: random
  speed: 0.5
  turn_prob: 0.1
  sense_radius: 3
  obs_radius: 5
  obs_extras: false
  obs_trail: false
  max_steps: null
  reassign_every: 10
  stale_marks: auto
  map_components: largest
  reward:
    goal: 1.0
    step: -0.0001
    no_move: -0.01
    collision: -0.1
    new_cell: 0.0
policy:
  name: epom
  conv_channels:
  - 16
  - 32
  conv_strides:
  - 2
  - 1
  hidden: 128
  gru: false
  obs_radius: 5
  goal_distance: true
  visited: true
  dynamic_trail: false
  stale_marks: passable
allocator:
  name: coupled
  approach_unreachable: true
  repulsion_radius: 3
  sigma_x: 2.0
  sigma_g: 2.0
  beta: 1.0
  lambda0: 4.0
  lambda1: 4.0
  rho0: 1.0
  rho1: 2.0
collector:
  total_frames: 60000000
  frames_per_batch: 65536
  num_envs: 256
  workers: 1
  backend: local
  ray_address: null
  ray_cpus: 1
ppo:
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2
  epochs: 2
  minibatch_size: 1024
  entropy_coef: 0.01
  critic_coef: 0.5
  loss_critic_type: l2
  normalize_advantage: true
  lr: 0.0001
  max_grad_norm: 0.5
  anneal_lr: false
  critic_warmup_iterations: 0
shaping:
  progress: 0.05
  metric: bfs
  no_move: 0.0
eval:
  every_frames: 2000000
  num_envs: 64
  max_steps: null
  seed: 6000
  fixed_worlds: true
  dynamic_obstacles:
  - 64
  - 128
logger:
  tensorboard: true
  progress_bar: 'False'
  checkpoint_every_frames: 1000000
  keep_checkpoints: true
  keep_best: false
curriculum:
  dynamic_obstacles:
  - 2
  - 8
  - 16
  - 32
  - 64
  - 128
  - 192
  iterations_per_stage: 8
seed: 0
device: cpu
threads: 2
resume: null
overwrite: false
init_weights: /work/runs/rl_policy_v20/checkpoints/frames_41025536.pt
