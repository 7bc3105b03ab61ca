# @package _global_
# The factory scene (in place of the paper's Gazebo study, docs/spec.md section 6): the built-in
# warehouse layout, 4 robots, 2 pedestrians patrolling at constant velocity. VORL-EXPLORE (coupled +
# hybrid, warm_static gate) against explore_lite with `experiment.params.baseline_executor` (astar:
# m-explore's frontier rule followed by a planner, as ROS explore_lite + move_base). The paper's
# Gazebo study compares the allocators; `experiment.params.baseline_executor=hybrid` isolates the
# allocator. Plot: normalised new coverage over time, mean and 95 % CI.
#   vorl-eval +experiment=factory
#   vorl-eval +experiment=factory runs=2 experiment.scale=0.5 env.max_steps=30
defaults:
  - override /env: factory

experiment:
  name: factory
  title: "Factory scene (4 robots, 2 patrolling pedestrians)"
  metrics: [sr, el, el_all, overlap, collisions, final_coverage]
  params:
    baseline_executor: astar
  axes:
    - name: method
      levels:
        - {label: VORL-EXPLORE, overrides: [allocator=coupled, executor=hybrid, gate=warm_static]}
        - {label: explore_lite, overrides: ["allocator=explore_lite", "executor=${experiment.params.baseline_executor}", gate=auto]}
  plots:
    - {name: factory_coverage, kind: coverage, series: method}
  note: "The paper shows this scene as a coverage curve only: no paper figures beside ours."

hydra:
  run:
    dir: outputs/experiment/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
