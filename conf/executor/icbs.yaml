# Windowed online ICBS (Boyarski et al. 2015), centralised: CBS + conflict prioritisation from
# MDDs + bypass + meta-agents (merge and restart, bound B), space-time A* low level; planner
# fallback when a call runs out of its budgets (branch PLANNER, so pi_plan = fallback share).
# time_limit_ms (per world's call, then the same fallback, counted as icbs_timeouts in
# metrics.json) is null = off: a wall-clock limit makes results depend on the machine and its
# load; the deterministic budgets (max_expansions, max_nodes) already bound every call.
# Its values: the defaults of IcbsExecutorConfig (vorl_trl/execution/icbs.py); any field can be overridden.
defaults:
  - icbs_schema
  - _self_
