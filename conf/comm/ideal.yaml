# The paper's "ideal shared-state communication": one synchronized map M_t (docs/spec.md section 1),
# every robot reads it. The default; results are those of a run without the comm group.
# Its values: the defaults of CommConfig (vorl_trl/env/comm.py); any field can be overridden.
defaults:
  - ideal_schema
  - _self_
