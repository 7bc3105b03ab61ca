# scipy linear_sum_assignment of the due robots to the free frontiers, cost = d - w * u (SPEC 3).
defaults:
  - hungarian_schema
  - _self_

utility_weight: 1.0          # steps one unknown cell in the sensing window is worth
approach_unreachable: true   # robots cut off from F_t go re-observe dynamic-obstacle marks
