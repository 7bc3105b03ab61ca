# Uniform over the feasible actions S_{i,t} (a baseline and a smoke test).
# Its values: the defaults of RandomExecutorConfig (vorl_trl/execution/base.py); any field can be overridden.
defaults:
  - random_schema
  - _self_
