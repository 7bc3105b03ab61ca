# @package _global_
# A quick demo of the experiment machinery with the executor and allocator every checkout has:
#   vorl-eval +experiment=smoke            (2 x 2 settings on a 16x16 map, 8 runs each)
defaults:
  - override /env: tiny

runs: 8
env:
  size: 16
  max_steps: 60

experiment:
  name: smoke
  title: "Smoke: random executor, nearest-frontier goals"
  axes:
    - name: D
      levels:
        - {label: "2", value: 2, overrides: [env.dynamic_obstacles=2]}
        - {label: "6", value: 6, overrides: [env.dynamic_obstacles=6]}
    - name: robots
      levels:
        - {label: "2 robots", overrides: [env.robots=2]}
        - {label: "3 robots", overrides: [env.robots=3]}
  metrics: [sr, el, el_all, overlap, final_coverage]
  plots:
    - {name: curves, kind: curves, metrics: [sr, final_coverage], x: D, series: robots}
    - {name: bars, kind: bars, metrics: [overlap], band: std}
    - {name: coverage, kind: coverage}

hydra:
  run:
    dir: outputs/experiment/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
