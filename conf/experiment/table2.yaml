# @package _global_
# Table II of the paper (docs/spec.md section 6): severe traffic, 40x40, 30 % static, D = 128, 4
# robots; the hybrid executor with the coupled allocator and the four gate variants (cold|warm x
# static|adapt).
#   vorl-eval +experiment=table2
#   vorl-eval +experiment=table2 runs=2 experiment.scale=0.3 env.max_steps=30   # smoke run
defaults:
  - override /env: default
  - override /executor: hybrid
  - override /allocator: coupled

env:
  robots: 4
  dynamic_obstacles: 128

experiment:
  name: table2
  title: "Table II: gate initialisation and online updates, severe traffic (40x40, 30 %, D = 128, 4 robots)"
  reference: paper_table2_gate_severe_traffic.csv
  metrics: [sr, el, recoveries, planner_share]
  axes:
    - name: variant
      levels:
        - {label: "VORL_Static (Cold)", overrides: [gate=cold_static], paper: {variant: "VORL_Static (Cold)"}}
        - {label: "VORL_Static (Warm)", overrides: [gate=warm_static], paper: {variant: "VORL_Static (Warm)"}}
        - {label: "VORL_Adapt (Cold)", overrides: [gate=cold_adapt], paper: {variant: "VORL_Adapt (Cold)"}}
        - {label: "VORL-EXPLORE (Warm+Adapt)", overrides: [gate=warm_adapt], paper: {variant: "VORL-EXPLORE (Warm+Adapt)"}}
  plots:
    - {name: table2, kind: bars, metrics: [sr, el, recoveries, planner_share], series: variant, band: std}
  note: "Recoveries: recovery activations per episode, summed over the robots; π_plan: share of robot-steps run by the planner branch."

hydra:
  run:
    dir: outputs/experiment/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
