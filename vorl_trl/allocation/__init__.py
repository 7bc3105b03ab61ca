"""Frontier allocation (paper section IV-B, SPEC section 3): frontiers, utility/repulsion and the
coupled score, and the allocators behind the GoalProvider interface: importing this package
registers them in `ALLOCATORS` (`vorl_trl.env.goals`, beside `nearest`)."""

from __future__ import annotations

from vorl_trl.allocation.allocators import (
    AuctionAllocator,
    AuctionAllocatorConfig,
    CoupledAllocator,
    CoupledAllocatorConfig,
    ExploreLiteAllocator,
    ExploreLiteAllocatorConfig,
    GreedyAllocator,
    GreedyAllocatorConfig,
    HungarianAllocator,
    HungarianAllocatorConfig,
    VoronoiAllocator,
    VoronoiAllocatorConfig,
)
from vorl_trl.allocation.base import FrontierAllocator, Round
from vorl_trl.env.goals import ALLOCATORS

__all__ = [
    "ALLOCATORS",
    "AuctionAllocator",
    "AuctionAllocatorConfig",
    "CoupledAllocator",
    "CoupledAllocatorConfig",
    "ExploreLiteAllocator",
    "ExploreLiteAllocatorConfig",
    "FrontierAllocator",
    "GreedyAllocator",
    "GreedyAllocatorConfig",
    "HungarianAllocator",
    "HungarianAllocatorConfig",
    "Round",
    "VoronoiAllocator",
    "VoronoiAllocatorConfig",
]
