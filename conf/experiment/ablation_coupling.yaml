# @package _global_
# The coupling ablation of the paper (Fig. 5, docs/spec.md section 4 and 6): 40x40, 30 % static, 4
# robots, D = 32. Base = voronoi + rule, CA = coupled + rule, CP = voronoi + hybrid (warm_static
# gate), Full = coupled + hybrid (warm_static gate).
#   vorl-eval +experiment=ablation_coupling
#   vorl-eval +experiment=ablation_coupling runs=2 experiment.scale=0.3 env.max_steps=30
defaults:
  - override /env: default

env:
  robots: 4
  dynamic_obstacles: 32

experiment:
  name: ablation_coupling
  title: "Coupling ablation (40x40, 30 %, 4 robots, D = 32)"
  metrics: [sr, el, overlap, collisions, recoveries, planner_share]
  axes:
    - name: variant
      levels:
        - {label: Base, overrides: [allocator=voronoi, executor=rule, gate=none]}
        - {label: CA, overrides: [allocator=coupled, executor=rule, gate=none]}
        - {label: CP, overrides: [allocator=voronoi, executor=hybrid, gate=warm_static]}
        - {label: Full, overrides: [allocator=coupled, executor=hybrid, gate=warm_static]}
  plots:
    - {name: ablation_coupling, kind: bars, metrics: [sr, el, overlap], series: variant, band: std}
  note: "The paper gives this ablation as a figure only (Fig. 5): no paper figures beside ours."

hydra:
  run:
    dir: outputs/experiment/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
