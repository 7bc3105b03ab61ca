# The reactive policy alone (VORL-RL): argmax of the masked logits of the PPO policy.
# Its values: the defaults of RlExecutorConfig (vorl_trl/execution/rl_executor.py); any field can be overridden.
defaults:
  - rl_schema
  - _self_
