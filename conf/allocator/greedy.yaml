# Each robot takes its BFS-nearest frontier (Yamauchi), uncoordinated (SPEC 3).
defaults:
  - greedy_schema
  - _self_

approach_unreachable: true   # robots cut off from F_t go re-observe dynamic-obstacle marks
