# vorl-train-dhc: DHC (algo=dhc) or PICO (algo=pico, with net.priority=true) by double dueling DQN
# with TorchRL. Typed by DqnTrainConfig (vorl_trl/training/dqn_config.py): every value (algo,
# seed, env, allocator greedy, net, dqn, reward, curriculum, collector, logger) is its default
# there, each written once with its source (DHC: ZiyuanMa/DHC configs.py / worker.py /
# train.py; PICO: mail-ecnu/PICO); `vorl-train-dhc --cfg job` prints the composed config.
# Frames are agent-frames (robot-steps). The published network and replay (128 channels, 3
# residual blocks, hidden 256, 16-step sequences) cost ~30x this CPU's budget: the shipped
# checkpoints override them (vorl_trl/assets/dhc_policy.json: the exact command; README).
defaults:
  - dqn_train_schema
  - _self_
  - override hydra/help: vorl
  - override hydra/job_logging: vorl

hydra:
  help:
    app_name: vorl-train-dhc
    header: "vorl-train-dhc: train the DHC or PICO executor with TorchRL DQN"
  run:
    dir: outputs/train_dhc/${algo}/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/train_dhc/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
