# Gate initialisation warm, online adaptation false (Table II of the paper).
defaults:
  - gate_schema
  - _self_

name: warm_static
init: warm
online: false
