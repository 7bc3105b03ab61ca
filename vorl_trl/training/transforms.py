"""Per-agent done flags for GAE (TorchRL's MARL recipe)."""

from __future__ import annotations

from tensordict import TensorDictBase


def expand_done_to_agents(data: TensorDictBase, n_agents: int) -> TensorDictBase:
    """Copy the shared ("next", "done"/"terminated") [*, 1] to ("next", "agents", key) [*, N, 1]
    so that GAE sees one flag per reward (TorchRL's MARL recipe)."""
    for key in ("done", "terminated"):
        flag = data.get(("next", key))  # [*, 1]
        data.set(("next", "agents", key), flag.unsqueeze(-2).expand(*flag.shape[:-1], n_agents, 1))
    return data
