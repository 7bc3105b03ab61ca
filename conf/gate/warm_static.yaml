# Gate initialisation warm, online adaptation false (Table II of the paper).
# Its values: the defaults of WarmStaticGate (vorl_trl/execution/gate.py); any field can be overridden.
defaults:
  - warm_static_schema
  - _self_
