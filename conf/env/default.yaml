# Table I small setting: 40x40, 30 % static, 4 robots, 8 dynamic obstacles, T_max 320.
# Typed by vorl_trl.env.EnvConfig; every field can be overridden (env.size=80, env.p_occ=0.2, ...).
defaults:
  - env_schema
  - _self_

size: 40
robots: 4
dynamic_obstacles: 8
p_occ: 0.30
