# EPOM-like reactive policy: 3x3 convs over the local window + goal offset + action mask, an FC
# layer, optional GRU (policy.gru=true), policy and value heads (vorl_trl.execution.policy).
# Its values: the defaults of PolicyConfig (vorl_trl/execution/policy.py); any field can be overridden.
defaults:
  - epom_schema
  - _self_
