# The planner branch alone (docs/spec.md section 4): BFS shortest path on the known-free cells of
# M_t to the goal.
# Its values: the defaults of AstarExecutorConfig (vorl_trl/execution/astar.py); any field can be overridden.
defaults:
  - astar_schema
  - _self_
