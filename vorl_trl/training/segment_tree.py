"""Tensor-backed sum / min trees for TorchRL's `PrioritizedSampler`.

TorchRL's prioritized replay keeps priorities in compiled segment trees (`torchrl._torchrl`).
The wheel of torchrl 0.14.1 does not load against torch 2.13.0 (an undefined C++ symbol), so
`TensorDictPrioritizedReplayBuffer` would refuse to start. `install()` puts these drop-in
trees, with the same interface (item get / set, `query(left, right)`, `scan_lower_bound`),
where the sampler looks for the compiled ones, only when those are missing. Operations are
O(capacity) tensor passes instead of O(log capacity) walks: microseconds at the buffer sizes
used here (a few 10^4 items).
"""

from __future__ import annotations

import numpy as np
import torch


class _Tree:
    neutral: float = 0.0

    def __init__(self, size: int, dtype: torch.dtype):
        self.size = int(size)
        self.values = torch.full((self.size,), self.neutral, dtype=dtype)

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, index):
        if isinstance(index, (int, np.integer)):
            return float(self.values[int(index)])
        return self.values[torch.as_tensor(np.asarray(index) if not torch.is_tensor(index) else index, dtype=torch.long)]

    def __setitem__(self, index, value) -> None:
        if isinstance(index, (int, np.integer)):
            self.values[int(index)] = float(value)
            return
        index = torch.as_tensor(index if torch.is_tensor(index) else np.asarray(index), dtype=torch.long)
        value = torch.as_tensor(value if torch.is_tensor(value) else np.asarray(value), dtype=self.values.dtype)
        self.values[index.reshape(-1)] = value.reshape(-1).expand(index.numel()) if value.numel() == 1 else value.reshape(-1)


class SumTree(_Tree):
    def query(self, left: int, right: int) -> float:
        return float(self.values[int(left) : int(right)].sum())

    def scan_lower_bound(self, mass):
        """Smallest index whose inclusive prefix sum reaches `mass` (size when mass > total),
        as the compiled tree's ScanLowerBound."""
        m = torch.as_tensor(np.asarray(mass) if not torch.is_tensor(mass) else mass, dtype=self.values.dtype)
        csum = self.values.cumsum(0)
        out = torch.searchsorted(csum, m.reshape(-1), side="left")
        out = torch.where(m.reshape(-1) > csum[-1], self.size, out)
        return out.reshape(m.shape)


class MinTree(_Tree):
    neutral = float("inf")

    def query(self, left: int, right: int) -> float:
        part = self.values[int(left) : int(right)]
        return float(part.min()) if part.numel() else float("inf")


def install() -> bool:
    """Provide the trees to `torchrl.data.replay_buffers.samplers.prioritized` when its compiled
    ones failed to import; True when installed (False: the compiled ones are there)."""
    from torchrl.data.replay_buffers.samplers import prioritized as mod

    if mod.SumSegmentTreeFp32 is not None:
        return False
    mod.SumSegmentTreeFp32 = lambda n: SumTree(n, torch.float32)
    mod.SumSegmentTreeFp64 = lambda n: SumTree(n, torch.float64)
    mod.MinSegmentTreeFp32 = lambda n: MinTree(n, torch.float32)
    mod.MinSegmentTreeFp64 = lambda n: MinTree(n, torch.float64)
    return True
