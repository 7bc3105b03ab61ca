"""Frontier allocation (paper section IV-B, SPEC section 3): frontiers, utility/repulsion and the
coupled score, and the allocators behind the GoalProvider interface (registry `ALLOCATORS`)."""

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
from vorl_trl.allocation.base import ALLOCATORS, FrontierAllocator, Round, register_allocator

ALLOCATOR_CONFIGS: dict[str, type] = {
    "greedy": GreedyAllocatorConfig,
    "hungarian": HungarianAllocatorConfig,
    "auction": AuctionAllocatorConfig,
    "explore_lite": ExploreLiteAllocatorConfig,
    "voronoi": VoronoiAllocatorConfig,
    "coupled": CoupledAllocatorConfig,
}

__all__ = [
    "ALLOCATORS",
    "ALLOCATOR_CONFIGS",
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
    "register_allocator",
]
