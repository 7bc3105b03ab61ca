"""Thread pools of the numba kernels and of torch, chosen per process (README: "thread pools").

Nothing here runs on import and no environment variable is set. The numba kernels call
`kernel_threads()` before their first parallel call: it picks numba's `workqueue` threading
layer (its idle workers sleep on a condition variable, so two processes sharing the cores do
not spin against each other; libgomp's default spin-wait, which numba's `omp` layer and torch
share, made two benchmarks on 2 cores 5x slower) and one worker per core this process may run
on (`os.sched_getaffinity`: `taskset -c 0` gives one, and the kernels then run their serial
builds). NUMBA_THREADING_LAYER / NUMBA_NUM_THREADS in the environment win.

`use_threads(n, layer=)` is for the trainer (`vorl-train threads=`): n numba workers and n
torch intra-op threads. The trainer takes the `omp` layer: a job that owns its cores runs
fastest with numba and torch on one spinning libgomp team (README: passive threads cost
`vorl-train` 40 % of its frames/s), and its conf default, threads=1, runs no pool at all.
"""

from __future__ import annotations

import os

import numba
from numba.np.ufunc import parallel as _numba_parallel

_configured: int | None = None  # numba workers the kernels use, once chosen


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(os.cpu_count() or 1, 1)


def _pick_layer(layer: str = "workqueue") -> None:
    """numba's threading layer `layer` unless the environment names one or the pool already
    runs."""
    started = _numba_parallel._is_initialized
    if "NUMBA_THREADING_LAYER" not in os.environ and not started:
        numba.config.THREADING_LAYER = layer


def kernel_threads() -> int:
    """numba workers the parallel kernels run on (chosen at the first call, see the module; a
    count lowered by numba.set_num_threads before it is kept)."""
    global _configured
    if _configured is None:
        _pick_layer()
        _configured = numba.get_num_threads()
        if "NUMBA_NUM_THREADS" not in os.environ and _configured == numba.config.NUMBA_NUM_THREADS:
            _configured = min(available_cores(), _configured)
            numba.set_num_threads(_configured)
    return _configured


def use_threads(
    n: int | None = None, torch_threads: int | None = None, layer: str = "workqueue"
) -> int:
    """n numba workers (default: the available cores, at most numba's pool) on threading layer
    `layer` (if the pool has not started yet) and torch_threads torch intra-op threads
    (default n); returns the numba workers."""
    import torch

    global _configured
    _pick_layer(layer)
    n = available_cores() if n is None else int(n)
    _configured = max(1, min(n, numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(_configured)
    torch.set_num_threads(max(1, n if torch_threads is None else int(torch_threads)))
    return _configured


def evaluation_threads() -> None:
    """One torch intra-op thread, for the commands that evaluate (`vorl-eval`, `vorl-probe`,
    `vorl-pretrain-gate`; called before their first torch op) unless OMP_NUM_THREADS is set:
    their torch work is small per call (the policy on a few hundred windows, the gate), the
    numba kernels run the worlds in parallel, and a second spinning OpenMP team made two
    evaluations sharing 2 cores 13x slower (hybrid + coupled, 100 runs at 40x40/4/32: 4.9 s
    alone with torch's default, 63 s each with two at once; one torch thread: 5.1 s alone, 5.3 s
    each with two at once)."""
    import torch

    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)

