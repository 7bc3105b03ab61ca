"""keep_freed_memory (vorl_trl.memory): freed large tensors stay in the heap for the next step."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# Minor page faults of allocating, filling and freeing a 64 MB tensor 8 times, in a fresh
# process, before and after keep_freed_memory(): by default every round maps fresh pages
# (16k faults of 4 KiB), after it the freed block is reused (bar an occasional round).
SCRIPT = """
import resource, sys, torch
from vorl_trl.memory import keep_freed_memory
def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(8):
        x = torch.empty(16 << 20, dtype=torch.float32)
        x.fill_(1.0)
        del x
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
default = faults()
ok = keep_freed_memory()
faults()  # the first round after it still maps the block once
print(default, int(ok), faults())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_keep_freed_memory__freed_blocks_are_reused():
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         env=env, check=True).stdout.split()  # fmt: skip
    default, ok, after = (int(x) for x in out)
    assert ok == 1
    assert default > 8 * 10_000  # each round faulted its 16k pages in again
    # after it at most two of the 8 rounds map the block afresh (one round, 16,384 faults, is
    # seen on some runs, none on others); without it every round does
    assert after < default // 4


def test_keep_freed_memory__the_environment_wins(monkeypatch):
    from vorl_trl.memory import keep_freed_memory

    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "131072")
    assert keep_freed_memory() is False
