"""Checkpoint files that are written whole or not at all, and refused when damaged.

`save_atomic` writes a torch file next to its target, fsyncs it and renames it into place (a
crash leaves the old file or the new one, never half of one, and no temp file); it stores a
SHA-256 `digest` of every tensor and value in the file, which `load_verified` recomputes (a
flipped byte in a weight is refused instead of evaluated). Files written before digests existed
(no `digest` entry) still load. Every floating tensor of a loaded file is checked finite (a NaN
weight is refused with one line naming the file and the tensor, not evaluated), and
`check_tensors` checks a file's weights against the shapes and dtypes a network expects. No
dependency on the rest of the package.
"""

from __future__ import annotations

import errno
import hashlib
import os
import pickle
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

DIGEST_KEY = "digest"
_WATCHERS: list[list[Path]] = []  # one list per open `watch_loads` block


class CorruptFile(ValueError):
    """A checkpoint that cannot be read, or whose contents do not match its digest."""


def _feed(h: Any, obj: Any) -> None:
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, dict):
        h.update(f"D{len(obj)}".encode())
        for key in sorted(obj, key=str):
            h.update(f"K{key!r}".encode())
            _feed(h, obj[key])
    elif isinstance(obj, (list, tuple)):
        h.update(f"L{len(obj)}".encode())
        for item in obj:
            _feed(h, item)
    else:
        h.update(f"V{obj!r}".encode())


def digest(obj: Any) -> str:
    """SHA-256 (hex) of a nested dict/list of tensors and plain values (its `digest` entry
    excluded)."""
    h = hashlib.sha256()
    if isinstance(obj, dict):
        obj = {k: v for k, v in obj.items() if k != DIGEST_KEY}
    _feed(h, obj)
    return h.hexdigest()


def save_atomic(obj: dict, path: str | Path) -> Path:
    """torch.save(obj + its digest) to `path` atomically: temp file in the same dir, fsync,
    os.replace; the temp file is removed whatever happens."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            torch.save({**obj, DIGEST_KEY: digest(obj)}, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_verified(path: str | Path, map_location: Any = "cpu") -> dict:
    """torch.load(weights_only=True) of a dict checkpoint, its digest checked when it has one.
    FileNotFoundError when missing, IsADirectoryError for a dir, CorruptFile (one line naming
    the file) when unreadable or damaged."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"checkpoint {path} is a directory, not a file")
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, "no such file", str(path))
    try:
        obj = torch.load(path, map_location=map_location, weights_only=True)
    except (EOFError, KeyError, RuntimeError, ValueError, pickle.UnpicklingError,
            zipfile.BadZipFile, UnicodeDecodeError, AttributeError, IndexError) as err:  # fmt: skip
        size = path.stat().st_size
        what = (
            "empty"
            if size == 0
            else "not a readable torch checkpoint (corrupt or another kind of file)"
        )
        raise CorruptFile(f"checkpoint {path} is {what} ({type(err).__name__})") from None
    if not isinstance(obj, dict):
        raise CorruptFile(f"checkpoint {path} holds a {type(obj).__name__}, not a checkpoint dict")
    stored = obj.get(DIGEST_KEY)
    if stored is not None and stored != digest(obj):
        raise CorruptFile(
            f"checkpoint {path} is corrupt: its contents do not match the digest stored with them"
        )
    bad = first_non_finite(obj)
    if bad is not None:
        raise CorruptFile(f"checkpoint {path}: tensor {bad} holds non-finite values (NaN or inf)")
    for seen in _WATCHERS:
        seen.append(path.resolve())
    return obj


@contextmanager
def watch_loads() -> Iterator[list[Path]]:
    """The files `load_verified` reads while the block runs (resolved paths, in order): what a
    run's methods loaded, for its record."""
    seen: list[Path] = []
    _WATCHERS.append(seen)
    try:
        yield seen
    finally:  # by identity: two lists that hold the same paths are equal
        _WATCHERS[:] = [w for w in _WATCHERS if w is not seen]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: alive
        return True
    return True


def remove_stale_temps(path: str | Path) -> list[Path]:
    """The temp files of `path` (`.<name>.<pid>.tmp`) that a killed writer left: removed when
    their process is gone. The files removed."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        pid = tmp.name[len(path.name) + 2 : -4]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


def first_non_finite(obj: Any, prefix: str = "") -> str | None:
    """The key path (`policy/trunk.conv.0.weight`) of the first floating tensor in `obj` that
    holds a NaN or an infinity; None when every one is finite."""
    if isinstance(obj, torch.Tensor):
        if (obj.is_floating_point() or obj.is_complex()) and obj.numel():
            if not bool(torch.isfinite(obj).all()):
                return prefix or "(the file's tensor)"
        return None
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    else:
        return None
    for key, value in items:
        found = first_non_finite(value, f"{prefix}/{key}" if prefix else str(key))
        if found is not None:
            return found
    return None


def check_tensors(path: str | Path, entry: str, saved: Any, expected: dict[str, torch.Tensor],
                  grows: tuple[str, ...] = ()) -> None:  # fmt: skip
    """CorruptFile (one line naming the file and the tensor) unless `saved` (the file's
    `entry`, a state dict) holds exactly the tensors of `expected` (a network's state dict),
    each a tensor of the same dtype and shape. `grows`: tensors whose dimension 1 may be
    smaller in the file (input channels added since)."""
    where = f"checkpoint {path}: {entry}"
    if not isinstance(saved, dict):
        raise CorruptFile(f"{where} is a {type(saved).__name__}, not a dict of tensors")
    missing = [k for k in expected if k not in saved]
    if missing:
        raise CorruptFile(f"{where} has no tensor {missing[0]} (the network expects {len(expected)})")
    extra = [k for k in saved if k not in expected]
    if extra:
        raise CorruptFile(f"{where} holds {extra[0]!r}, which the network has no place for")
    for key, want in expected.items():
        got = saved[key]
        if not isinstance(got, torch.Tensor):
            raise CorruptFile(f"{where} {key} is a {type(got).__name__}, not a tensor")
        if got.dtype != want.dtype:
            raise CorruptFile(f"{where} {key} is {got.dtype}, the network expects {want.dtype}")
        shape, need = tuple(got.shape), tuple(want.shape)
        same = shape == need
        if not same and key in grows and len(shape) == len(need) > 1:
            same = shape[0] == need[0] and shape[2:] == need[2:] and shape[1] <= need[1]
        if not same:
            raise CorruptFile(f"{where} {key} has shape {shape}, the network expects {need}")
