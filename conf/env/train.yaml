# The training distribution (docs/spec.md section 5): 64x64, 64 robots, p_occ ~ U[0.15, 0.45] per
# world, T_max 512.
# Its values: the defaults of TrainEnv (vorl_trl/env/config.py); any field can be overridden.
defaults:
  - train_schema
  - _self_
