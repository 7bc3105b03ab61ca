"""Frontier allocation (paper section IV-B, docs/spec.md section 3): frontiers, utility/repulsion
and the coupled score, and the allocators behind the GoalProvider interface: importing this package
registers their configs in `ALLOCATORS` (`vorl_trl.env.config`, beside `nearest`); the classes
load on first use."""

from __future__ import annotations

import vorl_trl.allocation.config  # noqa: F401 - registers the allocators' configs
from vorl_trl.lazy import lazy_exports

_EXPORTS = {
    "ALLOCATORS": "vorl_trl.env.config",
    "AuctionAllocator": "vorl_trl.allocation.allocators",
    "AuctionAllocatorConfig": "vorl_trl.allocation.config",
    "CoupledAllocator": "vorl_trl.allocation.allocators",
    "CoupledAllocatorConfig": "vorl_trl.allocation.config",
    "ExploreLiteAllocator": "vorl_trl.allocation.allocators",
    "ExploreLiteAllocatorConfig": "vorl_trl.allocation.config",
    "FrontierAllocator": "vorl_trl.allocation.base",
    "GreedyAllocator": "vorl_trl.allocation.allocators",
    "GreedyAllocatorConfig": "vorl_trl.allocation.config",
    "HungarianAllocator": "vorl_trl.allocation.allocators",
    "HungarianAllocatorConfig": "vorl_trl.allocation.config",
    "Round": "vorl_trl.allocation.base",
    "VoronoiAllocator": "vorl_trl.allocation.allocators",
    "VoronoiAllocatorConfig": "vorl_trl.allocation.config",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
