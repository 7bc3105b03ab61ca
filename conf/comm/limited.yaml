# Per-robot maps exchanged over a limited, delayed and lossy channel (vorl_trl/env/comm.py).
# Allocation and execution read each robot's own map; frontiers and `done` stay on the union.
# comm.range_metric: chebyshev (default) or hops (BFS steps on the team's known-free cells).
# Its values: the defaults of LimitedComm (vorl_trl/env/comm.py); any field can be overridden.
defaults:
  - limited_schema
  - _self_
