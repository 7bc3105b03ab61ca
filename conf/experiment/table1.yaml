# @package _global_
# Table I of the paper (docs/spec.md section 6): the executors with the coupled allocator, 30 %
# static obstacles, 40x40 / 4 robots and 80x80 / 16 robots, D in {8, 16, 32, 64}: 56 settings.
#   vorl-eval +experiment=table1                                   # 100 runs each
#   vorl-eval +experiment=table1 experiment.select=[VORL-EXPLORE]          # 8 settings
#   vorl-eval +experiment=table1 experiment.select=[MATS-LP] experiment.params.mats_lp_expansions=50
#   vorl-eval +experiment=table1 runs=2 experiment.scale=0.3 env.max_steps=30   # smoke run
# VORL-A* = astar + coupled, VORL-RL = rl + coupled, VORL-EXPLORE = hybrid + coupled + warm_static
# (frozen gate, docs/spec.md section 6); the baselines MATS-LP = mats_lp + coupled and ICBS = icbs +
# coupled (same goals, same filter), DHC = dhc + coupled and PICO = pico + coupled (trained here,
# vorl-train-dhc; README).
experiment:
  name: table1
  title: "Table I: executor comparison (30 % static obstacles)"
  reference: paper_table1_executors.csv
  metrics: [sr, el, overlap]
  params:
    mats_lp_expansions: 250   # MATS-LP's published expansions per decision (see the README's cost)
  axes:
    - name: map
      levels:
        - label: "40x40, 4 robots"
          overrides: [env=default, env.robots=4]
          paper: {map_size: "40", agents: "4"}
        - label: "80x80, 16 robots"
          overrides: [env=s80, env.robots=16]
          paper: {map_size: "80", agents: "16"}
    - name: method
      levels:
        - label: VORL-A*
          overrides: [executor=astar, allocator=coupled, gate=none]
          paper: {method: VORL-A*}
        - label: VORL-RL
          overrides: [executor=rl, allocator=coupled, gate=none]
          paper: {method: VORL-RL}
        - label: VORL-EXPLORE
          overrides: [executor=hybrid, allocator=coupled, gate=warm_static]
          paper: {method: VORL-EXPLORE}
        - label: MATS-LP
          overrides: [executor=mats_lp, "executor.expansions=${experiment.params.mats_lp_expansions}", allocator=coupled, gate=none]
          paper: {method: MATS-LP}
        - label: ICBS
          overrides: [executor=icbs, allocator=coupled, gate=none]
          paper: {method: ICBS}
        - label: DHC
          overrides: [executor=dhc, allocator=coupled, gate=none]
          paper: {method: DHC}
        - label: PICO
          overrides: [executor=pico, allocator=coupled, gate=none]
          paper: {method: PICO}
    - name: D
      levels:
        - {label: "8", value: 8, overrides: [env.dynamic_obstacles=8], paper: {dynamic_obstacles: "8"}}
        - {label: "16", value: 16, overrides: [env.dynamic_obstacles=16], paper: {dynamic_obstacles: "16"}}
        - {label: "32", value: 32, overrides: [env.dynamic_obstacles=32], paper: {dynamic_obstacles: "32"}}
        - {label: "64", value: 64, overrides: [env.dynamic_obstacles=64], paper: {dynamic_obstacles: "64"}}
  plots:
    - {name: table1, kind: curves, metrics: [sr, el, overlap], x: D, series: method, facet: map}

hydra:
  run:
    dir: outputs/experiment/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
