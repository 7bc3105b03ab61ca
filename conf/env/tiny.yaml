# A tiny world for smoke tests: 12x12, 2 robots, 2 dynamic obstacles, 40 steps.
# Its values: the defaults of TinyEnv (vorl_trl/env/config.py); any field can be overridden.
defaults:
  - tiny_schema
  - _self_
