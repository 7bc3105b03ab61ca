# The paper's executor: fidelity gate + hysteresis between the planner and the reactive policy,
# recovery override; the gate itself is the `gate` group (gate=auto -> warm_adapt).
defaults:
  - hybrid_schema
  - _self_

avoid_robots: false
recovery: true
recovery_steps: 3
oscillation_switches: 3
no_path: reactive     # Algorithm 1: no planner path -> reactive branch
checkpoint: null      # reactive policy; null = the one shipped in vorl_trl/assets
