# Table I large setting: 80x80, 30 % static, 16 robots, 16 dynamic obstacles, T_max 480.
# Its values: the defaults of S80Env (vorl_trl/env/config.py); any field can be overridden.
defaults:
  - s80_schema
  - _self_
