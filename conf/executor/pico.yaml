# PICO (Li et al., ICRA 2022) on DHC's network, trained here (vorl-train-dhc algo=pico): a learned
# priority head (imitating a coupled planner's implicit priorities) orders the messages.
# Its values: the defaults of PicoExecutorConfig (vorl_trl/execution/dhc.py); any field can be overridden.
defaults:
  - pico_schema
  - _self_
