"""Episode records of docs/spec.md section 7: one compressed `.npz` per episode, the contract for
checks.

| key | shape, dtype |
| --- | --- |
| static_obstacles | [H, W] bool |
| robot_pos | [T+1, N, 2] int16 |
| dynamic_pos | [T+1, D, 2] int16 |
| known | [T+1, H, W] int8 |
| goals | [T+1, N, 2] int16 ((-1, -1) for none) |
| actions | [T, N] int8 (executed: StepInfo.action) |
| branch | [T, N] int8 (0 reactive, 1 planner, 2 recovery) |
| collisions | [T, N] bool |
| metrics | 0-d str: the episode's metrics as JSON |
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

# key -> (dtype, shape in symbols); "T1" is T + 1.
RECORD_SPEC: dict[str, tuple[type, tuple[str, ...]]] = {
    "static_obstacles": (np.bool_, ("H", "W")),
    "robot_pos": (np.int16, ("T1", "N", "2")),
    "dynamic_pos": (np.int16, ("T1", "D", "2")),
    "known": (np.int8, ("T1", "H", "W")),
    "goals": (np.int16, ("T1", "N", "2")),
    "actions": (np.int8, ("T", "N")),
    "branch": (np.int8, ("T", "N")),
    "collisions": (np.bool_, ("T", "N")),
}

# Optional arrays, checked when present: each robot's map M^i_t (comm=limited with
# record_robot_maps=true; `known` stays the union, the shared map of docs/spec.md section 1).
OPTIONAL_RECORD: dict[str, tuple[type, tuple[str, ...]]] = {
    "robot_known": (np.int8, ("T1", "N", "H", "W")),
}


def json_ready(obj: Any) -> Any:
    """Replace NaN/inf floats by None and numpy scalars by Python ones, recursively."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def episode_path(out_dir: str | Path, setting: str, k: int) -> Path:
    return Path(out_dir) / "episodes" / setting / f"episode_{k}.npz"


def check_record(arrays: dict[str, np.ndarray]) -> dict[str, int]:
    """Raise ValueError unless `arrays` has exactly the docs/spec.md section 7 array keys, dtypes
    and consistent shapes; returns the sizes {T, N, D, H, W}."""
    missing = sorted(set(RECORD_SPEC) - set(arrays))
    if missing:
        raise ValueError(f"episode record lacks {missing}")
    H, W = arrays["static_obstacles"].shape
    T1, N = arrays["robot_pos"].shape[:2]
    sizes = {
        "T": T1 - 1,
        "T1": T1,
        "N": N,
        "D": arrays["dynamic_pos"].shape[1],
        "H": H,
        "W": W,
        "2": 2,
    }
    spec = {**RECORD_SPEC, **{k: v for k, v in OPTIONAL_RECORD.items() if k in arrays}}
    for key, (dtype, dims) in spec.items():
        a = arrays[key]
        want = tuple(sizes[d] for d in dims)
        if a.dtype != dtype or a.shape != want:
            raise ValueError(
                f"{key}: {a.dtype}{list(a.shape)}, expected {np.dtype(dtype)}{list(want)}"
            )
    return {d: sizes[d] for d in ("T", "N", "D", "H", "W")}


def write_episode(path: str | Path, arrays: dict[str, np.ndarray], metrics: dict[str, Any]) -> Path:
    """Write one record atomically (tmp file then rename); `metrics` is stored as a JSON string
    (NaN as null)."""
    check_record(arrays)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez_compressed(
            fh, **arrays, metrics=np.array(json.dumps(json_ready(metrics), allow_nan=False))
        )
    os.replace(tmp, path)
    return path


def read_episode(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, metrics) of a record; the arrays are checked against docs/spec.md section 7.
    ValueError (one line) for a file that is no record."""
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, EOFError, OSError, zipfile.BadZipFile) as err:
        if isinstance(err, FileNotFoundError):
            raise
        raise ValueError(
            f"{path} is not an episode record (an .npz that vorl-eval record=K writes)"
        ) from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path} is a single .npy array, not an episode record (.npz)")
    with data:
        if "metrics" not in data.files:
            raise ValueError(f"{path} is an .npz without the 'metrics' of an episode record")
        arrays = {key: data[key] for key in data.files if key != "metrics"}
        metrics = json.loads(str(data["metrics"]))
    check_record(arrays)
    return arrays, metrics
