# No gate: for executors without one (astar, rl, rule, random).
defaults:
  - gate_schema
  - _self_

name: none
