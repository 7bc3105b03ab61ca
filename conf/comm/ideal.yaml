# The paper's "ideal shared-state communication": one synchronized map M_t (SPEC 1), every
# robot reads it. The default; results are those of a run without the comm group.
defaults:
  - comm_schema
  - _self_

name: ideal
