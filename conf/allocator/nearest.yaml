# Each robot takes its Manhattan-nearest frontier (vorl_trl.env.NearestFrontierGoals).
defaults:
  - nearest_schema
  - _self_
