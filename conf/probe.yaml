# vorl-probe: which branch is better for a robot, and can the gate's features tell.
# Typed by ProbeConfig (vorl_trl/cli/probe.py): every value (worlds 30, batches, seed 20 000,
# horizon, every, w_dist, outcome, folds, checkpoint, fit, ...) is its default there, each
# written once; `vorl-probe --cfg job` prints the composed config.
defaults:
  - probe_schema
  - env: default        # 40x40, 4 robots (set env.dynamic_obstacles)
  - allocator: coupled  # goals of the base rollout
  - _self_
  - override hydra/help: vorl  # --help lists conf/'s options only
  - override hydra/job_logging: vorl  # stdout: one line per run; the job's .log: all

hydra:
  help:
    app_name: vorl-probe
    header: "vorl-probe: which branch is better for a robot, and how well the gate's feature sets predict it"
  run:
    dir: outputs/probe/${now:%Y-%m-%d}/${now:%H-%M-%S}
