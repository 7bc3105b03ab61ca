# vorl-pretrain-gate: warm-start gate from self-supervised rollouts on the training distribution.
# Typed by PretrainGateConfig (vorl_trl/training/gate_pretrain.py): the other values (reactive
# rl, checkpoint, worlds 8, batches 2, seed 5000, output gate_warm.pt) are its defaults there,
# each written once; `vorl-pretrain-gate --cfg job` prints the composed config.
defaults:
  - pretrain_gate_schema
  - env: train
  - gate: cold_static
  - allocator: greedy    # goals during the rollouts
  - _self_
  - override hydra/help: vorl  # --help lists conf/'s options only
  - override hydra/job_logging: vorl  # stdout: one line per run; the job's .log: all

gate:
  features: paper   # the paper's self-supervised fit (gate_warm.pt); the vorl set's warm gate comes from vorl-probe fit=vorl

hydra:
  help:
    app_name: vorl-pretrain-gate
    header: "vorl-pretrain-gate: fit the warm-start gate on self-supervised rollouts"
  run:
    dir: outputs/pretrain_gate/${now:%Y-%m-%d}/${now:%H-%M-%S}
