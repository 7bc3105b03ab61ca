"""Frontier candidates of one reassignment round, as padded per-world lists, and their clusters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage

# 8-connected within a world, no link between worlds: the batch axis gets a 1-thick structure.
_EIGHT_PER_WORLD = np.zeros((3, 3, 3), dtype=bool)
_EIGHT_PER_WORLD[1] = True


@dataclass
class Frontiers:
    """F_t of every world as a padded list in flat-index order (ties between equally good
    frontiers go to the lower flat index); F >= 1 even when no world has a frontier."""

    cells: torch.Tensor  # [B, F, 2] long (row, col); (0, 0) in padding
    flat: torch.Tensor  # [B, F] long flat index; 0 in padding
    valid: torch.Tensor  # [B, F] bool

    @property
    def size(self) -> int:
        return self.flat.shape[1]


def frontier_cells(frontier: torch.Tensor) -> Frontiers:
    """frontier [B, H, W] bool -> Frontiers."""
    B, H, W = frontier.shape
    mask = frontier.reshape(B, H * W)
    count = mask.sum(1)  # [B]
    F = max(int(count.max()), 1) if B else 1
    # Compaction: the k-th frontier cell of a world (in flat order) goes to column k.
    slot = torch.where(mask, mask.long().cumsum(1) - 1, F)  # [B, HW]; F: a spill column
    cells = torch.arange(H * W, device=frontier.device).expand(B, H * W)
    flat = torch.zeros(B, F + 1, dtype=torch.long, device=frontier.device)
    flat = flat.scatter_(1, slot, cells)[:, :F]  # [B, F]
    valid = torch.arange(F, device=frontier.device).unsqueeze(0) < count.unsqueeze(1)
    flat = torch.where(valid, flat, 0)
    return Frontiers(torch.stack((flat // W, flat % W), -1), flat, valid)


def cells_at(fr: Frontiers, index: torch.Tensor) -> torch.Tensor:
    """index [B, N] into the frontier list (-1 for none) -> goals [B, N, 2] ((-1, -1) for none)."""
    B, N = index.shape
    picked = fr.cells.gather(1, index.clamp_min(0).unsqueeze(-1).expand(B, N, 2))
    return torch.where((index >= 0).unsqueeze(-1), picked, -1)


def frontier_clusters(frontier: torch.Tensor, fr: Frontiers) -> tuple[torch.Tensor, int]:
    """8-connected frontier clusters (m-explore's grouping), labelled per world.

    Returns (label [B, F] long: 1..C for the cluster of each listed frontier, 0 in padding; C:
    the largest number of clusters of a world, at least 1). Labels follow the scan order of the
    cluster's first cell.
    """
    B = frontier.shape[0]
    glob, _ = ndimage.label(frontier.detach().cpu().numpy(), structure=_EIGHT_PER_WORLD)
    glob = torch.from_numpy(glob.astype(np.int64)).to(frontier.device).view(B, -1)
    lab = glob.gather(1, fr.flat)  # [B, F]
    # A world's labels form one contiguous range, starting at its first listed cell's label.
    first = lab[:, :1]
    lab = torch.where(fr.valid, lab - first + 1, 0)
    C = max(int(lab.max()), 1) if B else 1
    return lab, C
