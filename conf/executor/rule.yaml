# The ablation's "Base" executor: planner, reactive policy when the planner has no path.
# Its values: the defaults of RuleExecutorConfig (vorl_trl/execution/hybrid.py); any field can be overridden.
defaults:
  - rule_schema
  - _self_
