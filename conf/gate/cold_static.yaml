# Gate initialisation cold, online adaptation false (Table II of the paper).
defaults:
  - gate_schema
  - _self_

name: cold_static
init: cold
online: false
