"""Sweep summaries: one row per job (per setting of a job) of a Hydra multirun directory.

A job is a folder under the sweep dir that holds `.hydra/` (Hydra writes it first) or a
`results.csv`; its overrides come from `.hydra/overrides.yaml`. A job without results.csv (still
running, failed, killed) is listed with status `missing`; a job of the sweep's `jobs.json`
(written by `vorl-eval -m` before its first job) that has no folder, with status `not started`.
Written: `summary.csv` (job, status,
overrides, then the results.csv columns) and `summary.md`, both atomically.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import yaml

from vorl_trl.evaluation.aggregate import RESULTS_COLUMNS
from vorl_trl.evaluation.files import atomic_write

SUMMARY_COLUMNS = ("job", "status", "overrides", *RESULTS_COLUMNS)
JOBS_FILE = "jobs.json"  # a sweep's jobs and their overrides
_MD_COLUMNS = {  # summary.md: column -> (header, digits)
    "sr_mean": ("SR", 2), "el_success_mean": ("EL", 1), "el_all_mean": ("EL (all)", 1),
    "overlap_mean": ("Ω", 2), "collisions_mean": ("collisions", 1),
    "recoveries_mean": ("recoveries", 1), "planner_share": ("π_plan", 2), "wall_s": ("wall s", 1),
}  # fmt: skip


def _natural(path: Path) -> list:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(path))]


def find_jobs(sweep_dir: str | Path) -> list[Path]:
    """Job folders under `sweep_dir` (itself included when it is a job), in natural order."""
    root = Path(sweep_dir)
    jobs = {p.parent for p in root.rglob("results.csv")}
    jobs |= {p.parent for p in root.rglob(".hydra") if p.is_dir()}
    return sorted(jobs, key=lambda p: _natural(p.relative_to(root)))


def job_overrides(job: Path) -> str:
    path = job / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return ""
    items = yaml.safe_load(path.read_text()) or []
    return " ".join(str(o) for o in items)


def summary_rows(sweep_dir: str | Path) -> list[dict[str, str]]:
    root = Path(sweep_dir)
    rows = []
    for job in find_jobs(root):
        name = str(job.relative_to(root)) if job != root else "."
        base = {"job": name, "overrides": job_overrides(job)}
        results = job / "results.csv"
        if not results.is_file():
            rows.append({**base, "status": "missing", **{c: "" for c in RESULTS_COLUMNS}})
            continue
        with open(results) as fh:
            for r in csv.DictReader(fh):
                rows.append({**base, "status": "ok", **{c: r.get(c, "") for c in RESULTS_COLUMNS}})
    listed = root / JOBS_FILE
    if listed.is_file():
        import json

        seen = {r["overrides"] for r in rows}
        for job in json.loads(listed.read_text()).get("jobs", []):
            overrides = " ".join(job["overrides"])
            if overrides not in seen:
                rows.append({"job": job["job"], "overrides": overrides, "status": "not started",
                             **{c: "" for c in RESULTS_COLUMNS}})  # fmt: skip
    return rows


def _fmt(value: str, digits: int) -> str:
    try:
        x = float(value)
    except ValueError:
        return value or "–"
    return "–" if math.isnan(x) else f"{x:.{digits}f}"


def summary_markdown(rows: list[dict[str, str]], title: str) -> str:
    header = ["job", "overrides", "setting", "runs", *(h for h, _ in _MD_COLUMNS.values())]
    lines = [f"### Sweep {title}", "", "| " + " | ".join(header) + " |"]
    lines.append("| --- | --- | --- | " + " | ".join("---:" for _ in header[3:]) + " |")
    for r in rows:
        if r["status"] != "ok":
            cells = [r["job"], r["overrides"], f"({r['status']})", ""] + [""] * len(_MD_COLUMNS)
        else:
            cells = [r["job"], r["overrides"], r["setting"], r["runs"]]
            cells += [_fmt(r[c], d) for c, (_, d) in _MD_COLUMNS.items()]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    ok = sum(r["status"] == "ok" for r in rows)
    lines += ["", f"{ok} result rows, {len(rows) - ok} jobs without results."]
    return "\n".join(lines) + "\n"


def write_summary(sweep_dir: str | Path) -> tuple[Path, Path, list[dict[str, str]]]:
    """Write DIR/summary.csv and DIR/summary.md; (csv path, md path, rows). ValueError when the
    folder holds no job."""
    root = Path(sweep_dir)
    if not root.is_dir():
        raise ValueError(f"{root} is not a directory")
    rows = summary_rows(root)
    if not rows:
        raise ValueError(f"{root} holds no job (no results.csv nor .hydra/ below it)")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    csv_path = atomic_write(root / "summary.csv", buf.getvalue())
    md_path = atomic_write(root / "summary.md", summary_markdown(rows, str(root)))
    return csv_path, md_path, rows
