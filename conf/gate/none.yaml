# No gate: for executors without one (astar, rl, rule, random).
# Its values: the defaults of NoGate (vorl_trl/execution/gate.py); any field can be overridden.
defaults:
  - none_schema
  - _self_
