# PICO (Li et al., ICRA 2022) on DHC's network, trained here (vorl-train-dhc algo=pico): a learned
# priority head (imitating a coupled planner's implicit priorities) orders the messages.
defaults:
  - pico_schema
  - _self_

checkpoint: null      # a vorl-train-dhc algo=pico checkpoint; null = vorl_trl/assets/pico_policy.pt
