# The paper's executor: fidelity gate + hysteresis between the planner and the reactive policy,
# recovery override; the gate itself is the `gate` group (gate=auto -> warm_static).
# Its values: the defaults of HybridExecutorConfig (vorl_trl/execution/hybrid.py), but for the
# one below (the evaluator's choice; the gate-fitting rollouts of vorl-pretrain-gate keep `stay`).
defaults:
  - hybrid_schema
  - _self_

no_path: reactive     # Algorithm 1: no planner path -> reactive branch
