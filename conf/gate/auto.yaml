# warm_static (frozen, docs/spec.md section 6) for a gated executor (executor=hybrid), no gate
# otherwise.
# Its values: the defaults of AutoGate (vorl_trl/execution/gate.py); any field can be overridden.
defaults:
  - auto_schema
  - _self_
