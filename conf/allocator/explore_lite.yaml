# m-explore: 8-connected frontier clusters, cost = potential_scale * dist - gain_scale * size
# (docs/spec.md section 3).
# Its values: the defaults of ExploreLiteAllocatorConfig (vorl_trl/allocation/allocators.py); any field can be overridden.
defaults:
  - explore_lite_schema
  - _self_
