# vorl-eval: one setting = `runs` worlds rolled out as one batch (docs/spec.md section 6).
# With no overrides it runs the paper's method (VORL-EXPLORE); `executor=random allocator=nearest`
# is the uniform baseline.
# Typed by EvalConfig (vorl_trl/evaluation/config.py): every value (runs 100, seed 10 000,
# world_offset 0: the first world's index, to split a setting's runs into parts; record,
# animate, tensorboard, device, progress, resume, overwrite) is its default there, each written
# once; `vorl-eval --cfg job` prints the composed config. Groups: env, executor,
# allocator, gate, comm. `+experiment=NAME` (conf/experiment/) runs every setting of a preset.
defaults:
  - eval_schema
  - env: default
  - executor: hybrid  # the paper's method: hybrid + coupled + the frozen warm gate
  - allocator: coupled
  - gate: auto  # warm_static for a gated executor (executor=hybrid), none otherwise
  - comm: ideal  # comm=limited: per-robot maps over a limited, delayed, lossy channel
  - _self_
  - override hydra/help: vorl  # --help lists conf/'s options only
  - override hydra/job_logging: vorl  # stdout: one line per run; the job's .log: all

hydra:
  help:
    app_name: vorl-eval
    header: "vorl-eval: evaluate exploration methods on batched worlds (one setting, a sweep, or +experiment=NAME)"
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
