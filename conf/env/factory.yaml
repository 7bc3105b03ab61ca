# Factory scene (SPEC 6): the built-in warehouse layout, 4 robots, 2 patrolling pedestrians.
defaults:
  - env_schema
  - _self_

map: factory
size: 40
robots: 4
dynamic_obstacles: 2
pattern: patrol
