# Factory scene (docs/spec.md section 6): the built-in warehouse layout, 4 robots, 2 patrolling
# pedestrians.
# Its values: the defaults of FactoryEnv (vorl_trl/env/config.py); any field can be overridden.
defaults:
  - factory_schema
  - _self_
