"""Planning: the batched BFS of the package (`bfs`) and the planner's moves (`planner`)."""

from __future__ import annotations

from vorl_trl.planning.bfs import UNREACHABLE, bfs_reference, distance_at, distance_fields

__all__ = ["UNREACHABLE", "bfs_reference", "distance_at", "distance_fields"]
