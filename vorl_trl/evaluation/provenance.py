"""What a run was made with, recorded in its run dir for the results of record.

- `environment.json` (written by `run_experiment` as a run starts, one entry per invocation, a
  resumed run adding its own): the package versions (vorl-trl, Python, torch, torchrl,
  tensordict, numba, numpy, scipy, hydra-core, matplotlib), the git commit of the checkout the
  package was imported from and whether its tree had uncommitted changes (null for an installed
  wheel), the machine (CPU model, cores, the cores this process may use, torch's threads, the
  GPU when there is one) and the start time (UTC). No paths, no host name.
- `asset_records(paths)`: the checkpoint files a setting's methods loaded (see
  `vorl_trl.integrity.watch_loads`), each as its name inside the package (`vorl_trl/assets/
  rl_policy.pt`) or, for a file outside it, its base name marked external, and its SHA-256.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

from vorl_trl import __version__
from vorl_trl.evaluation.files import atomic_write

ENVIRONMENT_FILE = "environment.json"
PACKAGES = ("torch", "torchrl", "tensordict", "numba", "numpy", "scipy", "hydra-core", "matplotlib")
PACKAGE_DIR = Path(__file__).resolve().parents[1]  # .../vorl_trl
_SHA: dict[tuple[str, int, int], str] = {}  # (path, size, mtime_ns) -> sha256


def sha256_of(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _SHA:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        _SHA[key] = h.hexdigest()
    return _SHA[key]


def asset_name(path: str | Path) -> tuple[str, bool]:
    """(the name a record gives the file, whether it lies outside the package)."""
    path = Path(path).resolve()
    try:
        return f"vorl_trl/{path.relative_to(PACKAGE_DIR).as_posix()}", False
    except ValueError:
        return path.name, True


def asset_records(paths: list[Path]) -> list[dict[str, Any]]:
    """One record per distinct file of `paths`, in order: file, sha256 (and external: true for
    a file outside the package)."""
    out = []
    for path in dict.fromkeys(Path(p).resolve() for p in paths):
        name, external = asset_name(path)
        record: dict[str, Any] = {"file": name, "sha256": sha256_of(path)}
        if external:
            record["external"] = True
        out.append(record)
    return out


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def git_state(root: Path | None = None) -> dict[str, Any] | None:
    """{"commit", "dirty"} of the git checkout holding the package (None when it is not in one,
    or git cannot say). `dirty`: tracked files changed or files not ignored added."""
    root = root or PACKAGE_DIR.parent
    if not (root / ".git").exists():
        return None

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              check=True, timeout=20).stdout  # fmt: skip

    try:
        commit = git("rev-parse", "HEAD").strip()
        dirty = bool(git("status", "--porcelain").strip())
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": dirty}


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what the platform says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def machine() -> dict[str, Any]:
    """The machine, without its name: CPU model, cores, usable cores, torch threads, GPU."""
    import torch

    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"system": platform.system(), "arch": platform.machine(), "cpu": cpu_model(),
            "cores": os.cpu_count(), "usable_cores": usable,
            "torch_threads": torch.get_num_threads(), "gpu": gpu}  # fmt: skip


def now_utc() -> str:
    return dt.datetime.now(dt.timezone.utc).replace(microsecond=0).isoformat()


def environment() -> dict[str, Any]:
    """This process's versions, checkout and machine (see the module docstring)."""
    return {
        "vorl_trl": __version__,
        "python": platform.python_version(),
        "packages": {p: _version(p) for p in PACKAGES},
        "git": git_state(),
        "machine": machine(),
        "started": now_utc(),
    }


def write_environment(out_dir: str | Path, keep: bool = False) -> Path:
    """Write (`keep`: append to) the run dir's environment.json: {"invocations": [...]}."""
    path = Path(out_dir) / ENVIRONMENT_FILE
    runs: list[dict[str, Any]] = []
    if keep and path.is_file():
        try:
            runs = list(json.loads(path.read_text()).get("invocations", []))
        except (OSError, ValueError, AttributeError):
            runs = []
    runs.append(environment())
    return atomic_write(path, json.dumps({"invocations": runs}, indent=1) + "\n")
