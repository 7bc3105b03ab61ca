"""Counter-based randomness keyed by (seed, world, episode, step, ...).

A world's random draws must not depend on the batch it sits in (docs/spec.md section 6), so the
dynamics never consume a shared stream: each draw is a hash of its key. The hash is murmur3's 32-bit
finaliser chained over the key words, computed in int64 with the low 32 bits kept, so it is the same
on every device.
"""

from __future__ import annotations

import numpy as np
import torch

_M32 = 0xFFFFFFFF


def _fmix32(h: torch.Tensor) -> torch.Tensor:
    h = h & _M32
    h = h ^ (h >> 16)
    h = (h * 0x85EBCA6B) & _M32
    h = h ^ (h >> 13)
    h = (h * 0xC2B2AE35) & _M32
    return h ^ (h >> 16)


def hash_keys(*keys: torch.Tensor | int) -> torch.Tensor:
    """Hash broadcastable int64 key tensors (or ints) to uint32 values held in int64."""
    h: torch.Tensor | None = None
    for k in keys:
        k = torch.as_tensor(k, dtype=torch.int64) if not isinstance(k, torch.Tensor) else k.long()
        if h is None:
            h = _fmix32(k + 0x9E3779B9)
        else:
            h = _fmix32((h * 0x01000193) ^ (k & _M32) ^ ((k >> 32) & _M32))
    assert h is not None, "hash_keys needs at least one key"
    return h


def keyed_uniform(*keys: torch.Tensor | int) -> torch.Tensor:
    """Uniform floats in [0, 1) determined by the keys alone (float32, 24 bits)."""
    return (hash_keys(*keys) >> 8).to(torch.float32) / float(1 << 24)


def world_rng(seed: int, world: int, episode: int) -> np.random.Generator:
    """NumPy generator for generating world `world`'s `episode`-th map and starts. The whole
    seed is used (a seed below 2^32 gives the generator it always gave)."""
    return np.random.default_rng([int(seed), int(world), int(episode), 0x564F524C])
