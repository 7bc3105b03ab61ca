# Sequential single-item auction, bid = w * u - d, sold frontiers discount their neighbours (SPEC 3).
defaults:
  - auction_schema
  - _self_

utility_weight: 1.0          # steps one unknown cell in the sensing window is worth
discount_radius: null        # window radius of the utility discount; null: R_s, negative: none
approach_unreachable: true   # robots cut off from F_t go re-observe dynamic-obstacle marks
