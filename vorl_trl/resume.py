"""Resuming a run: which fields of its saved config the new sitting changes, which of them it
may change (each command lists those that do not change what the run computes: its length,
logging, threads; `resume_allow=[...]` lets others change explicitly), and the run dir's
`history.jsonl`, one line per sitting with what it changed. No Hydra, no torch here."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from vorl_trl.errors import ConfigError

HISTORY = "history.jsonl"  # one line per sitting of a run: its command line and what it changed


def _plain(obj: Any) -> Any:
    """JSON values (tuples as lists, other objects as their str), for comparing configs."""
    return json.loads(json.dumps(obj, default=str))


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted key -> leaf of a nested dict (lists and empty dicts are leaves)."""
    if not isinstance(tree, dict) or (not tree and prefix):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _matches(key: str, patterns: Iterable[str]) -> bool:
    return any(key == p or key.startswith(p + ".") for p in patterns)


def config_changes(saved: dict, new: dict) -> dict[str, tuple[Any, Any]]:
    """Dotted field -> (saved value, new value) for every field the two configs give
    differently. A field only one of them has is compared only where the other holds a value
    in its place (`allocator: null` against an allocator's fields); a field the saved config
    predates, or one since removed, is not."""
    old, cur = flatten(_plain(saved)), flatten(_plain(new))
    changes: dict[str, tuple[Any, Any]] = {}
    for key in sorted(old.keys() | cur.keys()):
        if key in old and key in cur:
            if not _same(old[key], cur[key]):
                changes[key] = (old[key], cur[key])
        elif key in old:  # a leaf here, a subtree (or nothing) in the new config
            below = {k: v for k, v in cur.items() if k.startswith(key + ".")}
            if below:
                changes[key] = (
                    old[key],
                    "{" + ", ".join(f"{k[len(key) + 1 :]}: {v}" for k, v in below.items()) + "}",
                )
        else:
            above = [k for k in old if key.startswith(k + ".")]
            if not above:  # a leaf the saved config has a subtree of (or predates)
                below = {k: v for k, v in old.items() if k.startswith(key + ".")}
                if below:
                    changes[key] = ("{...}", cur[key])
    return changes


def check_allow(allow: Iterable[str], config: dict, resume: Any) -> None:
    """ConfigError for a `resume_allow=` entry that names no field of `config`, or one given
    without resume=."""
    allow = list(allow)
    if allow and not resume:
        raise ConfigError(f"resume_allow={allow} applies to a resumed run only: give resume= too")
    keys = flatten(_plain(config))
    for entry in allow:
        if not isinstance(entry, str) or not any(
            k == entry or k.startswith(entry + ".") for k in keys
        ):
            raise ConfigError(f"resume_allow: {entry!r} names no field of the config")


def _short(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 40 else text[:37] + "..."


def resume_changes(
    what: str, saved: dict, new: dict, may_change: Iterable[str], allow: Iterable[str]
) -> dict[str, tuple[Any, Any]]:
    """The fields of `new` that differ from the `saved` config of the run being resumed; a
    ConfigError of one line naming those that neither `may_change` (the command's list: what
    does not change the run's results) nor the user's `allow` (`resume_allow=[...]`) lets
    change. `what`: the resumed run, for the message."""
    changes = config_changes(saved, new)
    allow, may_change = list(allow), list(may_change)
    refused = [k for k in changes if not _matches(k, may_change) and not _matches(k, allow)]
    if refused:
        shown = ", ".join(
            f"{k} ({_short(changes[k][0])} -> {_short(changes[k][1])})" for k in refused[:4]
        )
        more = f" and {len(refused) - 4} more" if len(refused) > 4 else ""
        raise ConfigError(
            f"resume={what}: the run was made with another config: {shown}{more}; give the "
            f"earlier values, resume_allow=[{','.join(refused)}] to change them anyway, or "
            "overwrite=true to start afresh"
        )
    return changes


def append_history(
    run_dir: Path,
    prog: str,
    argv: list[str],
    changes: dict[str, tuple[Any, Any]],
    allow: Iterable[str] = (),
    resumed_from: str | None = None,
) -> Path:
    """One line (JSON) of `run_dir`/history.jsonl for the sitting that starts now: when, the
    command line, what it resumed and each field it changed (old, new), with `allow`ed ones
    (resume_allow=) listed apart."""
    from vorl_trl import __version__

    allow = list(allow)
    entry = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": prog,
        "version": __version__,
        "argv": list(argv),
        "resumed_from": resumed_from,
        "changed": {k: [old, new] for k, (old, new) in changes.items()},
        "allowed_explicitly": [k for k in changes if _matches(k, allow)],
    }
    path = Path(run_dir) / HISTORY
    with open(path, "a") as fh:
        fh.write(json.dumps(entry, default=str) + "\n")
    return path
