# Table I small setting: 40x40, 30 % static, 4 robots, 8 dynamic obstacles, T_max 320.
# Its values: the defaults of EnvConfig (vorl_trl/env/config.py); any field can be overridden.
defaults:
  - default_schema
  - _self_
