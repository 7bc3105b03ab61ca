"""vorl-trl: VORL-EXPLORE multi-robot exploration as batched PyTorch worlds and TorchRL."""

from __future__ import annotations

import os
import sys

# Idle OpenMP threads of torch and numba spin for a while by default. That is fastest for a
# process that has the cores to itself, and 5x slower for two processes sharing 2 cores
# (measured: two evaluations side by side). Evaluations and tests run beside other work, so
# their threads sleep when idle; `vorl-train` (a job that owns its `threads=` cores) keeps
# libgomp's default: passive threads cost it 40 % of its frames/s. An OMP_WAIT_POLICY set in
# the environment wins. Must be set before torch is imported.
USER_OMP_WAIT_POLICY = os.environ.get("OMP_WAIT_POLICY")  # None: ours (a child may differ)
if os.path.basename(sys.argv[0]) not in ("vorl-train", "train.py"):
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
