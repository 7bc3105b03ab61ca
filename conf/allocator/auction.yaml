# Sequential single-item auction, bid = w * u - d, sold frontiers discount their neighbours
# (docs/spec.md section 3).
# Its values: the defaults of AuctionAllocatorConfig (vorl_trl/allocation/allocators.py); any field can be overridden.
defaults:
  - auction_schema
  - _self_
