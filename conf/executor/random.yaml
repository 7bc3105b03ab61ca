# Uniform over the feasible actions S_{i,t} (a baseline and a smoke test).
defaults:
  - random_schema
  - _self_
