# DHC (Ma, Luo, Ma, ICRA 2021), trained here with TorchRL DQN (vorl-train-dhc): 6-channel 9x9
# window with BFS-heuristic channels, GRU, attention over at most 2 teammates in view, dueling Q;
# argmax over the feasible moves.
defaults:
  - dhc_schema
  - _self_

checkpoint: null      # a vorl-train-dhc checkpoint; null = vorl_trl/assets/dhc_policy.pt
