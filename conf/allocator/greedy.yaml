# Each robot takes its BFS-nearest frontier (Yamauchi), uncoordinated (docs/spec.md section 3).
# Its values: the defaults of GreedyAllocatorConfig (vorl_trl/allocation/allocators.py); any field can be overridden.
defaults:
  - greedy_schema
  - _self_
