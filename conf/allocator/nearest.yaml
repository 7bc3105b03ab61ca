# Each robot takes its Manhattan-nearest frontier (vorl_trl.env.NearestFrontierGoals).
# Its values: the defaults of NearestAllocatorConfig (vorl_trl/env/goals.py); any field can be overridden.
defaults:
  - nearest_schema
  - _self_
