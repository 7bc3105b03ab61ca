"""Planning utilities: batched grid distance fields."""

from __future__ import annotations

from vorl_trl.planning.distance import UNREACHABLE, bfs_reference, distance_at, distance_fields

__all__ = ["UNREACHABLE", "bfs_reference", "distance_at", "distance_fields"]
