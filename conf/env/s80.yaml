# Table I large setting: 80x80, 30 % static, 16 robots, 16 dynamic obstacles, T_max 480.
defaults:
  - env_schema
  - _self_

size: 80
robots: 16
dynamic_obstacles: 16
p_occ: 0.30
