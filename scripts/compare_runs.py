"""Compare two vorl-eval run dirs value for value; print every difference, exit 1 on any.

    python scripts/compare_runs.py REF NEW            # e.g. a run of main and one of a branch
    python scripts/compare_runs.py REF NEW --ignore device

What is compared (files present in one dir only are differences too):
- results.csv and partial CSVs: the header and every cell, as text;
- metrics.json, experiment.json, settings/*.json: the whole tree, values exactly (floats as
  parsed, so 0.1 == 0.1 and nothing closer counts);
- episodes/**/*.npz (`record=`): every array, dtype, shape and values (NaN equal to NaN); the
  JSON strings they hold as JSON trees;
- config.yaml, configs/*.yaml, table.md, table.tex, version.txt: the text.
Timings differ between any two runs and are left out: every CSV column and JSON key with `wall`
as a word of its name (wall_s, wall_s_per_step, step_wall_s), and `--ignore` names. Logs, plots,
.hydra/ and the lock file are not read.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

TEXT = ("config.yaml", "configs/*.yaml", "table.md", "table.tex", "version.txt")
JSON = ("metrics.json", "experiment.json", "settings/*.json")
CSV = ("*.csv",)
NPZ = ("episodes/**/*.npz",)
TIMING = re.compile(r"(^|_)wall(_|$)")
SHOWN = 20  # differences printed per file


def skipped(name: str, ignore: set[str]) -> bool:
    return bool(TIMING.search(name)) or name in ignore


def tree_diffs(a, b, where: str, ignore: set[str]) -> list[str]:
    """The places where two JSON trees differ (timing keys left out)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(a.keys() | b.keys()):
            if skipped(key, ignore):
                continue
            if key not in a or key not in b:
                out.append(f"{where}/{key}: only in {'NEW' if key not in a else 'REF'}")
            else:
                out += tree_diffs(a[key], b[key], f"{where}/{key}", ignore)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items vs {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in tree_diffs(x, y, f"{where}[{i}]", ignore)]
    same = a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))
    return [] if same and type(a) is type(b) else [f"{where}: {a!r} vs {b!r}"]


def csv_diffs(a: Path, b: Path, ignore: set[str]) -> list[str]:
    ra, rb = (list(csv.reader(p.open(newline=""))) for p in (a, b))
    if not ra or not rb or ra[0] != rb[0]:
        return [f"header: {ra[:1]} vs {rb[:1]}"]
    keep = [i for i, name in enumerate(ra[0]) if not skipped(name, ignore)]
    if len(ra) != len(rb):
        return [f"{len(ra) - 1} rows vs {len(rb) - 1}"]
    return [f"row {r} {ra[0][i]}: {x[i]!r} vs {y[i]!r}" for r, (x, y) in enumerate(zip(ra[1:], rb[1:], strict=True), 1)
            for i in keep if x[i] != y[i]]  # fmt: skip


def npz_diffs(a: Path, b: Path, ignore: set[str]) -> list[str]:
    with np.load(a, allow_pickle=False) as za, np.load(b, allow_pickle=False) as zb:
        out = [f"{k}: only in {'NEW' if k not in za else 'REF'}" for k in sorted(set(za) ^ set(zb))]
        for k in sorted(set(za) & set(zb)):
            if skipped(k, ignore):
                continue
            x, y = za[k], zb[k]
            if x.dtype.kind == "U" and y.dtype.kind == "U" and x.shape == y.shape == ():
                try:
                    out += tree_diffs(json.loads(str(x)), json.loads(str(y)), k, ignore)
                    continue
                except json.JSONDecodeError:
                    pass
            if x.dtype != y.dtype or x.shape != y.shape:
                out.append(f"{k}: {x.dtype}{list(x.shape)} vs {y.dtype}{list(y.shape)}")
            elif not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"):
                eq = (x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind in "fc" else x == y
                bad = np.argwhere(~eq)
                out.append(f"{k}: {len(bad)} values differ, first at {bad[0].tolist()}")
        return out


def files(root: Path, patterns: tuple[str, ...]) -> set[str]:
    return {str(p.relative_to(root)) for pat in patterns for p in root.glob(pat) if p.is_file()}


def compare(ref: Path, new: Path, ignore: set[str] = frozenset()) -> tuple[int, list[str]]:
    """(files compared, lines naming each difference)."""
    lines: list[str] = []
    count = 0
    for patterns, diff in ((CSV, csv_diffs), (JSON, None), (NPZ, npz_diffs), (TEXT, None)):
        names_a, names_b = files(ref, patterns), files(new, patterns)
        lines += [f"{n}: only in {'NEW' if n in names_b else 'REF'}" for n in sorted(names_a ^ names_b)]
        for name in sorted(names_a & names_b):
            a, b = ref / name, new / name
            count += 1
            if diff is not None:
                found = diff(a, b, ignore)
            elif patterns is JSON:
                found = tree_diffs(json.loads(a.read_text()), json.loads(b.read_text()), "", ignore)
            else:
                found = [] if a.read_bytes() == b.read_bytes() else ["text differs"]
            lines += [f"{name}: {d}" for d in found[:SHOWN]]
            if len(found) > SHOWN:
                lines.append(f"{name}: ... {len(found) - SHOWN} more")
    return count, lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--ignore", nargs="*", default=[], help="more CSV columns / JSON keys to leave out")
    args = ap.parse_args(argv)
    for d in (args.ref, args.new):
        if not d.is_dir():
            ap.error(f"{d} is no directory")
    count, lines = compare(args.ref, args.new, set(args.ignore))
    for line in lines:
        print(line)
    print(f"{count} files compared: " + (f"{len(lines)} differences" if lines else "identical"))
    return 1 if lines or count == 0 else 0


if __name__ == "__main__":
    sys.exit(main())
