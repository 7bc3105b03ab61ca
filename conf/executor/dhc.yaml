# DHC (Ma, Luo, Ma, ICRA 2021), trained here with TorchRL DQN (vorl-train-dhc): 6-channel 9x9
# window with BFS-heuristic channels, GRU, attention over at most 2 teammates in view, dueling Q;
# argmax over the feasible moves.
# Its values: the defaults of DhcExecutorConfig (vorl_trl/execution/dhc.py); any field can be overridden.
defaults:
  - dhc_schema
  - _self_
