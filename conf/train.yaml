# vorl-train: PPO for the reactive policy (docs/spec.md section 5). Typed by TrainConfig
# (vorl_trl/training/config.py): every value (seed, threads, resume, init_weights, curriculum,
# collector, ppo, shaping, eval, logger) is its default there, each written once, with its
# reason; `vorl-train --cfg job` prints the composed config. Groups: env (default: the training
# distribution), policy, allocator. Frames are agent-frames (robot-steps); frames_per_batch
# must be a multiple of num_envs * workers * env.robots.
defaults:
  - train_schema
  - env: train
  - policy: epom
  - allocator: greedy    # BFS-nearest frontier (Yamauchi); allocator=nearest is the faster Manhattan one
  - _self_
  - override hydra/help: vorl  # --help lists conf/'s options only
  - override hydra/job_logging: vorl  # stdout: one line per run; the job's .log: all

hydra:
  help:
    app_name: vorl-train
    header: "vorl-train: train the reactive exploration policy with TorchRL PPO"
  run:
    dir: outputs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
