# Gate initialisation warm, online adaptation true (Table II of the paper).
# Its values: the defaults of WarmAdaptGate (vorl_trl/execution/gate.py); any field can be overridden.
defaults:
  - warm_adapt_schema
  - _self_
