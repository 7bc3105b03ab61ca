# Gate initialisation cold, online adaptation true (Table II of the paper).
# Its values: the defaults of ColdAdaptGate (vorl_trl/execution/gate.py); any field can be overridden.
defaults:
  - cold_adapt_schema
  - _self_
