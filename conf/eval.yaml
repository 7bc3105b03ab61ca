# vorl-eval: one setting = `runs` worlds rolled out as one batch (SPEC section 6).
# Typed by EvalConfig (vorl_trl/evaluation/config.py); groups: env, executor, allocator, gate.
# `+experiment=NAME` (conf/experiment/) runs every setting of a preset instead of one.
defaults:
  - eval_schema
  - env: default
  - executor: random
  - allocator: nearest
  - gate: auto
  - comm: ideal  # comm=limited: per-robot maps over a limited channel (issue 17)
  - _self_
  - override hydra/help: vorl  # --help lists conf/'s options only
  - override hydra/job_logging: vorl  # stdout: one line per run; the job's .log: all

runs: 100         # worlds of the setting, one batch
seed: 10000       # evaluation seeds start at 10 000 (SPEC 6)
record: 0         # episodes to save as SPEC 7 records
animate: 0        # of those, episodes to render as GIFs too (implies record >= animate)
tensorboard: false  # eval/<setting>/... scalars in <run dir>/tensorboard
device: cpu
progress: true    # tqdm bar on stderr (only when it is a terminal)

hydra:
  help:
    app_name: vorl-eval
    header: "vorl-eval: evaluate exploration methods on batched worlds (one setting, a sweep, or +experiment=NAME)"
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
