# The paper's executor: fidelity gate + hysteresis between the planner and the reactive policy,
# recovery override; the gate itself is the `gate` group (gate=auto -> warm_static).
# Its values: the defaults of HybridExecutorConfig (vorl_trl/execution/hybrid.py); any field can be overridden.
defaults:
  - hybrid_schema
  - _self_
