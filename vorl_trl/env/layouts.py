"""Built-in map layouts and the component filling every map goes through (docs/spec.md section 1).
NumPy, one [H, W] bool map at a time (True = obstacle); imports nothing of the package."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

# numpy and scipy are imported by the functions: the config modules import this one, and a
# command's --help or config check loads neither


def fill_components(obstacle: np.ndarray) -> np.ndarray:
    """Make every free cell outside the largest 4-connected free component an obstacle. [H, W] bool."""
    import numpy as np
    from scipy import ndimage

    four = np.array([[False, True, False], [True, True, True], [False, True, False]])
    labels, n = ndimage.label(~obstacle, structure=four)
    if n <= 1:
        return obstacle.copy()
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return labels != int(sizes.argmax())


def closed_cells(obstacle: np.ndarray) -> int:
    """Free cells outside the largest 4-connected free component (what `fill_components` closes)."""
    return int((~obstacle).sum() - (~fill_components(obstacle)).sum())


def factory_layout(H: int, W: int) -> np.ndarray:
    """A warehouse: rows of 2-cell-deep shelves in blocks of 6, with 2-cell aisles and a cross aisle."""
    import numpy as np

    obstacle = np.zeros((H, W), dtype=bool)
    cross = W // 2
    for r in range(2, H - 2, 4):  # shelf rows r, r+1; aisle rows r+2, r+3
        for c0 in range(2, W - 2, 8):  # shelf blocks of 6, gaps of 2
            c1 = min(c0 + 6, W - 2)
            obstacle[r : min(r + 2, H - 2), c0:c1] = True
        obstacle[r : r + 2, max(cross - 1, 0) : cross + 1] = False
    return fill_components(obstacle)


def empty_layout(H: int, W: int) -> np.ndarray:
    import numpy as np

    return np.zeros((H, W), dtype=bool)


LAYOUTS = {"factory": factory_layout, "empty": empty_layout}
