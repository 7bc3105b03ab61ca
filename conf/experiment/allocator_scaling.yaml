# @package _global_
# Allocator scaling (the paper's Fig. 4, docs/spec.md section 6): 80x80, 30 % static, D = 16, N in
# {4, 8, 16, 32, 64}; greedy, hungarian and auction with `experiment.params.baseline_executor`
# (astar: the decoupled pipelines the paper describes, frontier allocator + planner), against
# coupled with `experiment.params.coupled_executor` (hybrid with the warm_static gate:
# VORL-EXPLORE). `experiment.params.baseline_executor=hybrid` compares the allocators under one
# executor.
#   vorl-eval +experiment=allocator_scaling
#   vorl-eval +experiment=allocator_scaling runs=2 experiment.scale=0.3 env.max_steps=30
defaults:
  - override /env: s80

env:
  dynamic_obstacles: 16

experiment:
  name: allocator_scaling
  title: "Allocator scaling (80x80, 30 %, D = 16)"
  reference: paper_fig4_allocator_scaling.csv
  metrics: [sr, el, overlap]
  params:
    baseline_executor: astar
    coupled_executor: hybrid
  axes:
    - name: allocator
      levels:
        - {label: greedy, overrides: ["allocator=greedy", "executor=${experiment.params.baseline_executor}", gate=auto], paper: {allocator: greedy}}
        - {label: hungarian, overrides: ["allocator=hungarian", "executor=${experiment.params.baseline_executor}", gate=auto], paper: {allocator: hungarian}}
        - {label: auction, overrides: ["allocator=auction", "executor=${experiment.params.baseline_executor}", gate=auto], paper: {allocator: auction}}
        - {label: coupled, overrides: ["allocator=coupled", "executor=${experiment.params.coupled_executor}", gate=auto], paper: {allocator: coupled}}
    - name: N
      levels:
        - {label: "4", value: 4, overrides: [env.robots=4], paper: {agents: "4"}}
        - {label: "8", value: 8, overrides: [env.robots=8], paper: {agents: "8"}}
        - {label: "16", value: 16, overrides: [env.robots=16], paper: {agents: "16"}}
        - {label: "32", value: 32, overrides: [env.robots=32], paper: {agents: "32"}}
        - {label: "64", value: 64, overrides: [env.robots=64], paper: {agents: "64"}}
  plots:
    - {name: allocator_scaling, kind: curves, metrics: [sr, el], x: N, series: allocator, band: ci95}
  note: "gate=auto: warm_static for the hybrid executor, none otherwise. The paper states two numbers in its text only (at its largest team, size not given; shown at N = 64)."

hydra:
  run:
    dir: outputs/experiment/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
