"""Planning: the batched BFS of the package (`bfs`) and the planner's moves (`planner`)."""

from __future__ import annotations

from vorl_trl.lazy import lazy_exports

_EXPORTS = {
    "UNREACHABLE": "vorl_trl.planning.bfs",
    "bfs_reference": "vorl_trl.planning.bfs",
    "distance_at": "vorl_trl.planning.bfs",
    "distance_fields": "vorl_trl.planning.bfs",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
