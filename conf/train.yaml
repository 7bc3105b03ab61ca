# vorl-train: PPO for the reactive policy (SPEC section 5). Typed by TrainConfig
# (vorl_trl/training/config.py); groups: env (default: the training distribution), policy, allocator.
# Frames are agent-frames (robot-steps); frames_per_batch must be a multiple of
# num_envs * workers * env.robots.
defaults:
  - train_schema
  - env: train
  - policy: epom
  - allocator: greedy    # BFS-nearest frontier (Yamauchi); allocator=nearest is the faster Manhattan one
  - _self_
  - override hydra/help: vorl  # --help lists conf/'s options only
  - override hydra/job_logging: vorl  # stdout: one line per run; the job's .log: all

seed: 0           # training seeds < 10 000 (evaluation uses >= 10 000)
device: cpu
threads: 1        # torch + numba threads (1 is robust on a shared small CPU)
resume: null      # path to a checkpoints/last.pt to continue from (same optimizer state)
init_weights: null  # policy weights to start from (a checkpoint or vorl_trl/assets/rl_policy.pt); fresh optimizer

curriculum:
  dynamic_obstacles: []      # e.g. [32, 128, 256, 448]: the worlds cycle through these counts
  iterations_per_stage: 8    # collector iterations per stage (8 x 64 steps = one 512-step horizon)

collector:
  total_frames: 50_000_000
  frames_per_batch: 65_536   # 16 worlds x 64 robots x 64 steps
  num_envs: 16               # worlds per collector worker (B)
  workers: 1                 # > 1: MultiSyncCollector over worker processes
  backend: local             # ray: TorchRL's RayCollector, `workers` Ray workers (pip install vorl-trl[ray])
  ray_address: null          # backend=ray: null starts a local Ray; auto / ray://HOST:10001 joins a cluster
  ray_cpus: 1                # backend=ray: CPUs per worker

ppo:
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2
  epochs: 2
  minibatch_size: 1_024      # robot-steps per gradient step (capped at frames_per_batch)
  entropy_coef: 0.01
  critic_coef: 0.5
  loss_critic_type: l2
  normalize_advantage: true
  lr: 1.0e-4
  max_grad_norm: 0.5
  anneal_lr: false

shaping:
  progress: 0.05             # reward per cell of progress to the goal held before the step
  metric: bfs                # bfs: shortest-path distance on the known map (manhattan: |dx| + |dy|)
  no_move: 0.0               # extra per step without moving (env.reward.no_move is the env's own)

eval:
  every_frames: 2_000_000    # deterministic rollouts on fresh worlds (and at the end)
  num_envs: 4
  max_steps: null            # null: full episodes (T_max)
  seed: 6000                 # PPO's own evaluation stream (vorl_trl/seeds.py: TRAIN_EVAL_SEED)

logger:
  tensorboard: true
  progress_bar: auto         # tqdm on stderr: auto (a terminal only), true, false
  checkpoint_every_frames: null  # null: every 10 % of total_frames, at most 2M (and at SIGTERM / Ctrl-C)

hydra:
  help:
    app_name: vorl-train
    header: "vorl-train: train the reactive exploration policy with TorchRL PPO"
  run:
    dir: outputs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
