# scipy linear_sum_assignment of the due robots to the free frontiers, cost = d - w * u
# (docs/spec.md section 3).
# Its values: the defaults of HungarianAllocatorConfig (vorl_trl/allocation/allocators.py); any field can be overridden.
defaults:
  - hungarian_schema
  - _self_
