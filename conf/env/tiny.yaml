# A tiny world for smoke tests: 12x12, 2 robots, 2 dynamic obstacles, 40 steps.
defaults:
  - env_schema
  - _self_

size: 12
robots: 2
dynamic_obstacles: 2
max_steps: 40
