# Gate initialisation cold, online adaptation false (Table II of the paper).
# Its values: the defaults of ColdStaticGate (vorl_trl/execution/gate.py); any field can be overridden.
defaults:
  - cold_static_schema
  - _self_
