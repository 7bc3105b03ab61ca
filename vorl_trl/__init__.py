"""vorl-trl: VORL-EXPLORE multi-robot exploration as batched PyTorch worlds and TorchRL."""

from __future__ import annotations

import os

# Idle OpenMP threads of torch and numba spin by default; on a 2-core machine they starve the
# main thread (a 40x40 evaluation ran 3x slower). Must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
