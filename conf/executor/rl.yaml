# The reactive policy alone (VORL-RL): argmax of the masked logits of the PPO policy.
defaults:
  - rl_schema
  - _self_

checkpoint: null      # a vorl-train checkpoint; null = the one shipped in vorl_trl/assets
