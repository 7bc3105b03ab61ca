# Decentralised MCTS (MATS-LP, Skrynnik et al. 2024) with a reactive policy of this project as the
# prior, rollout policy and value (vorl_trl/assets/mats_lp_prior.pt, its own asset); the published
# parameters of the reference implementation.
# Its values: the defaults of MatsLpExecutorConfig (vorl_trl/execution/mats_lp.py); any field can be overridden.
defaults:
  - mats_lp_schema
  - _self_
