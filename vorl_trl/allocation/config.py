"""The `allocator` group's config dataclasses of the allocation layer (registered in
`ALLOCATORS`, `vorl_trl.env.config`, beside `nearest`). Torch-free: the commands compose and
validate their configs before they import torch; each `associated_class()` imports its
allocator from `vorl_trl.allocation.allocators` when asked."""

from __future__ import annotations

from dataclasses import dataclass

from vorl_trl.env.config import ALLOCATORS
from vorl_trl.registry import load_class


# ----------------------------------------------------------- fields every allocator has (base.py)
@dataclass
class AllocatorConfig:
    """Fields every allocator has; each allocator's config subclasses this and sets `name`."""

    name: str = ""
    # A robot with no frontier reachable over known-free cells gets (-1, -1) (False), or (True) is
    # sent as close as it can get to the frontier nearest to it when the cells where a dynamic
    # obstacle was last seen (and unknown cells) count as passable: there it re-observes those
    # marks, stale once the obstacle has moved on (M_t keeps a cell's last observed value).
    approach_unreachable: bool = True


@ALLOCATORS.register
@dataclass
class GreedyAllocatorConfig(AllocatorConfig):
    """`allocator=greedy`: each robot takes its BFS-nearest frontier (Yamauchi), uncoordinated."""

    name: str = "greedy"

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.allocation.allocators.GreedyAllocator")


@ALLOCATORS.register
@dataclass
class HungarianAllocatorConfig(AllocatorConfig):
    """`allocator=hungarian`: min-cost one-to-one matching of the due robots to the frontiers not
    held by the other robots, cost = d(x_i, f) - utility_weight * u[f]; a robot left without a
    frontier (fewer frontiers than robots, or none reachable among the free ones) shares its
    cheapest reachable frontier."""

    name: str = "hungarian"
    utility_weight: float = 1.0  # steps one unknown cell in the sensing window is worth

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.allocation.allocators.HungarianAllocator")


@ALLOCATORS.register
@dataclass
class AuctionAllocatorConfig(AllocatorConfig):
    """`allocator=auction`: sequential single-item auction. Each round every due robot still
    without a goal bids utility_weight * u'[f] - d(x_i, f) on the unsold frontiers; the highest
    bid wins, and u' of every frontier f' is then multiplied by (1 - overlap of the sensing
    windows of f' and the sold frontier), so nearby frontiers lose the cells the winner will
    see. Goals held by the robots not due count as sold. A robot whose reachable frontiers are
    all sold bids on them again (shared)."""

    name: str = "auction"
    utility_weight: float = 1.0  # steps one unknown cell in the sensing window is worth
    discount_radius: int | None = None  # radius of the discount windows; None: R_s, < 0: none

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.allocation.allocators.AuctionAllocator")


@ALLOCATORS.register
@dataclass
class ExploreLiteAllocatorConfig(AllocatorConfig):
    """`allocator=explore_lite`: m-explore's rule, each robot on its own. Frontier cells are
    grouped into 8-connected clusters; cost = potential_scale * Euclidean distance from the
    robot to the cluster's nearest cell - gain_scale * cluster size (cells); the goal is the
    cluster cell nearest to the cluster's centroid (among the robot's reachable cells, so that
    it is a free cell of F_t the planner can reach)."""

    name: str = "explore_lite"
    potential_scale: float = 3.0
    gain_scale: float = 1.0
    min_frontier_size: int = 1  # cells

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.allocation.allocators.ExploreLiteAllocator")


@ALLOCATORS.register
@dataclass
class CoupledAllocatorConfig(AllocatorConfig):
    """`allocator=coupled`: eq. 4 with the robot's live fidelity p_{i,t}. Each robot's candidates
    are its Voronoi cell (BFS distance, ties to the lower index; all of F_t when its cell is
    empty); u, d and r are min-max normalized over the candidates; the goal is argmax Phi."""

    name: str = "coupled"
    repulsion_radius: int = 3  # R_u (paper)
    sigma_x: float = 2.0  # range of the teammate-position term of eq. 5 (cells)
    sigma_g: float = 2.0  # range of the teammate-goal term of eq. 5 (cells)
    beta: float = 1.0  # goal term / position term
    # With u, d, r normalized over the candidates, distance has to outweigh utility for short
    # tours: lambda0 in {4, 8} gave the shortest EL of {0.5, 1, 2, 4, 8} on 40x40/4 robots and
    # 80x80/16 robots with the astar executor (utility then breaks near-ties).
    lambda0: float = 4.0  # distance weight at p = 1
    lambda1: float = 4.0  # added distance weight at p = 0
    rho0: float = 1.0  # repulsion weight at p = 1
    rho1: float = 2.0  # added repulsion weight at p = 0

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.allocation.allocators.CoupledAllocator")


@ALLOCATORS.register
@dataclass
class VoronoiAllocatorConfig(CoupledAllocatorConfig):
    """`allocator=voronoi`: eq. 4 with p fixed at 1 (no fidelity coupling: lambda0, rho0)."""

    name: str = "voronoi"

    @staticmethod
    def associated_class() -> type:
        return load_class("vorl_trl.allocation.allocators.VoronoiAllocator")

