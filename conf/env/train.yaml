# The training distribution (SPEC 5): 64x64, 64 robots, p_occ ~ U[0.15, 0.45] per world, T_max 512.
defaults:
  - env_schema
  - _self_

size: 64
robots: 64
dynamic_obstacles: 32
p_occ: 0.15
p_occ_max: 0.45
obs_radius: 5      # EPOM's 11x11 window of the shared map (R_s stays 3; README: reactive policy)
reward:
  no_move: -0.01   # training only: a step without moving costs 1/5 of a cell of progress
