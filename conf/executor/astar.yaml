# The planner branch alone (SPEC 4): BFS shortest path on the known-free cells of M_t to the goal.
defaults:
  - astar_schema
  - _self_

avoid_robots: false  # also block teammates within R_s of the robot
priority: true       # a robot aiming at the cell a lower-index teammate aims at waits
