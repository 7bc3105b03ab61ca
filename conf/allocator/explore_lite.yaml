# m-explore: 8-connected frontier clusters, cost = potential_scale * dist - gain_scale * size (SPEC 3).
defaults:
  - explore_lite_schema
  - _self_

potential_scale: 3.0
gain_scale: 1.0
min_frontier_size: 1         # cells
approach_unreachable: true   # robots cut off from F_t go re-observe dynamic-obstacle marks
