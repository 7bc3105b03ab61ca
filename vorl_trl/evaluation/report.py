"""Sweep summaries: one row per job (per setting of an evaluation job) of a Hydra multirun
directory, every job listed as `ok`, `damaged` (with the file and why), `missing` (no results:
still running, failed, killed, unfinished) or `not started`, and the jobs that differ only in
their seed aggregated.

A job is a folder under the sweep dir that holds `.hydra/` (Hydra writes it first), a
`results.csv` (`vorl-eval`) or a `metrics.json` (`vorl-train`, `vorl-train-dhc`); its
overrides come from `.hydra/overrides.yaml`. A job of the sweep's `jobs.json` (written by the
commands before their first job) that has no folder is `not started`.

- An evaluation job is `ok` when its results.csv is whole: every column, at least one row,
  each row with every cell, numbers where numbers belong, its last line ended, and as many
  rows as its metrics.json has settings. Anything else is `damaged`, said with the file and why.
- A training job is `ok` when its metrics.json reads and the run reached its
  `collector.total_frames`; its row holds the frames, iterations and the metrics of its final
  evaluation (`eval/...`, or the last `train/...` row where the trainer has no evaluation).
- Across seeds (`seeds.csv`, and a table in summary.md): the ok rows of jobs whose overrides
  differ only in `seed=` are one group; per group and metric the mean over the seeds with a
  Student-t 95 % confidence interval over the seeds (`t_{0.975,n-1} * std / sqrt(n)`), and
  optionally the interquartile mean (IQM: the mean of the middle 50 % of the seeds' values,
  `scipy.stats.trim_mean(x, 0.25)`) with a 95 % percentile interval of the stratified bootstrap
  (seeds resampled with replacement within each group, as `rliable`'s StratifiedBootstrap
  does); an `all` row pools every group (the IQM over the whole seeds x groups matrix, the
  bootstrap stratified by group).

Written: `summary.csv`, `summary.md` and, when a group has two or more seeds, `seeds.csv`, all
atomically.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vorl_trl.evaluation.aggregate import RESULTS_COLUMNS
from vorl_trl.evaluation.files import atomic_write

JOBS_FILE = "jobs.json"  # a sweep's jobs and their overrides
STATUSES = ("ok", "damaged", "missing", "not started")
TRAIN_COLUMNS = ("frames", "iterations")
SUMMARY_COLUMNS = ("job", "status", "why", "overrides", *RESULTS_COLUMNS, *TRAIN_COLUMNS)
_MD_COLUMNS = {  # summary.md: column -> (header, digits)
    "sr_mean": ("SR", 2), "el_success_mean": ("EL", 1), "el_all_mean": ("EL (all)", 1),
    "overlap_mean": ("Ω", 2), "collisions_mean": ("collisions", 1),
    "recoveries_mean": ("recoveries", 1), "planner_share": ("π_plan", 2), "wall_s": ("wall s", 1),
}  # fmt: skip
# results.csv cells that must hold a number (the others may be empty: NaN, e.g. EL with no success)
_INT_CELLS = ("map_size", "robots", "dynamic_obstacles", "runs")
_NUMBER_CELLS = ("sr_mean", "wall_s")
# metrics aggregated across seeds by default (those the rows have)
SEED_METRICS = ("sr_mean", "el_all_mean", "el_success_mean", "overlap_mean", "collisions_mean",
                "eval/success_rate", "eval/el_all", "eval/el_success", "eval/overlap")  # fmt: skip
SEED_KEY = "seed"


class ReportError(ValueError):
    """A folder that cannot be summarised at all (not a folder, no job in it)."""


@dataclass
class Report:
    """What `collect` found: the rows (one per job, one per setting of an ok evaluation job),
    and lines worth saying about the sweep itself (an unreadable jobs.json)."""

    root: Path
    rows: list[dict[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    train_columns: list[str] = field(default_factory=list)  # the eval/... and train/... keys

    def jobs(self) -> dict[str, str]:
        """job -> status (each job once)."""
        return {r["job"]: r["status"] for r in self.rows}

    def counts(self) -> dict[str, int]:
        jobs = self.jobs()
        return {s: sum(v == s for v in jobs.values()) for s in STATUSES}

    def damaged(self) -> list[dict[str, str]]:
        seen, out = set(), []
        for r in self.rows:
            if r["status"] == "damaged" and r["job"] not in seen:
                seen.add(r["job"])
                out.append(r)
        return out


def _natural(path: Path) -> list:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(path))]


def find_jobs(sweep_dir: str | Path) -> list[Path]:
    """Job folders under `sweep_dir` (itself included when it is a job), in natural order."""
    root = Path(sweep_dir)
    jobs = {p.parent for p in root.rglob("results.csv")}
    jobs |= {p.parent for p in root.rglob(".hydra") if p.is_dir()}
    # a training run's metrics.json (an evaluation job's settings/ and configs/ hold none)
    jobs |= {p.parent for p in root.rglob("metrics.json") if p.parent.name != "settings"}
    return sorted(jobs, key=lambda p: _natural(p.relative_to(root)))


def job_overrides(job: Path) -> str:
    """The job's overrides (one string); ValueError naming the file when it is unreadable."""
    path = job / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return ""
    try:
        items = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ValueError(f".hydra/overrides.yaml cannot be read ({type(err).__name__})") from None
    if items is None:
        return ""
    if not isinstance(items, list) or not all(isinstance(o, (str, int, float)) for o in items):
        raise ValueError(".hydra/overrides.yaml is not a list of overrides")
    return " ".join(str(o) for o in items)


def _blank(extra: list[str]) -> dict[str, str]:
    return {c: "" for c in (*RESULTS_COLUMNS, *TRAIN_COLUMNS, *extra)}


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path.name} cannot be read ({type(err).__name__})") from None
    except ValueError as err:
        raise ValueError(f"{path.name} is not valid JSON, truncated or damaged ({err.msg} at "
                         f"line {err.lineno})") from None  # fmt: skip


def results_rows(job: Path) -> list[dict[str, str]]:
    """The rows of a job's results.csv, checked whole (see the module docstring); ValueError
    (`results.csv ...: why`) when it is not."""
    path = job / "results.csv"
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"results.csv cannot be read ({type(err).__name__})") from None
    if not text.strip():
        raise ValueError("results.csv is empty")
    if not text.endswith("\n"):
        raise ValueError("results.csv is truncated (its last line is cut off)")
    try:
        table = list(csv.reader(io.StringIO(text)))
    except csv.Error as err:
        raise ValueError(f"results.csv is not a CSV table ({err})") from None
    header, body = table[0], [r for r in table[1:] if r]
    missing = [c for c in RESULTS_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"results.csv has no column {missing[0]!r} (not a vorl-eval results file)")
    if not body:
        raise ValueError("results.csv holds only a header, no result row")
    rows = []
    for k, cells in enumerate(body, start=1):
        if len(cells) != len(header):
            raise ValueError(
                f"results.csv row {k} has {len(cells)} of {len(header)} cells (truncated)"
            )
        row = dict(zip(header, cells, strict=True))
        if not row["setting"]:
            raise ValueError(f"results.csv row {k} has no setting")
        for col in (*_INT_CELLS, *_NUMBER_CELLS):
            try:
                value = float(row[col])
            except ValueError:
                raise ValueError(
                    f"results.csv row {k}: {col} is {row[col]!r}, not a number"
                ) from None
            if math.isnan(value) or (col in _INT_CELLS and value != int(value)):
                raise ValueError(f"results.csv row {k}: {col} is {row[col]!r}")
        if not 0.0 <= float(row["sr_mean"]) <= 1.0:
            raise ValueError(f"results.csv row {k}: sr_mean {row['sr_mean']} is not in [0, 1]")
        rows.append(row)
    metrics = job / "metrics.json"
    if metrics.is_file():
        doc = _read_json(metrics)
        settings = doc.get("settings") if isinstance(doc, dict) else None
        if not isinstance(settings, dict):
            raise ValueError("metrics.json has no settings (not a vorl-eval metrics file)")
        if len(settings) != len(rows) or set(settings) != {r["setting"] for r in rows}:
            raise ValueError(f"results.csv has {len(rows)} rows but metrics.json {len(settings)} "
                             "settings, not the same ones")  # fmt: skip
    return rows


def training_row(job: Path) -> tuple[str, str, dict[str, str]]:
    """(status, why, row) of a training job from its metrics.json; ValueError when damaged."""
    doc = _read_json(job / "metrics.json")
    if not isinstance(doc, dict) or not isinstance(doc.get("summary"), dict):
        raise ValueError("metrics.json has no summary (not a vorl-train metrics file)")
    summary = doc["summary"]
    frames = summary.get("frames")
    if not isinstance(frames, (int, float)) or isinstance(frames, bool):
        raise ValueError("metrics.json: its summary has no frames")
    total = ((doc.get("config") or {}).get("collector") or {}).get("total_frames")
    values = summary.get("last_eval")
    if not isinstance(values, dict) or not values:
        last = summary.get("last") if isinstance(summary.get("last"), dict) else {}
        values = {k: v for k, v in last.items() if str(k).startswith("train/")}
    row = {"frames": str(frames), "iterations": str(summary.get("iterations", ""))}
    for key, value in values.items():
        row[str(key)] = "" if value is None else str(value)
    if isinstance(total, (int, float)) and frames < total:
        return "missing", f"unfinished: stopped at frames={frames} of {total}", row
    return "ok", "", row


def collect(sweep_dir: str | Path) -> Report:
    """Every job of the sweep dir with its status (see the module docstring)."""
    root = Path(sweep_dir)
    report = Report(root)
    train_keys: dict[str, None] = {}
    for job in find_jobs(root):
        name = str(job.relative_to(root)) if job != root else "."
        base = {"job": name, "overrides": "", "why": ""}
        try:
            base["overrides"] = job_overrides(job)
        except ValueError as err:
            report.rows.append({**_blank([]), **base, "status": "damaged", "why": str(err)})
            continue
        if (job / "results.csv").exists():
            try:
                rows = results_rows(job)
            except ValueError as err:
                report.rows.append({**_blank([]), **base, "status": "damaged", "why": str(err)})
                continue
            for r in rows:
                report.rows.append({**_blank([]), **base, "status": "ok",
                                    **{c: r.get(c, "") for c in RESULTS_COLUMNS}})  # fmt: skip
        elif (job / "metrics.json").exists():
            try:
                status, why, row = training_row(job)
            except ValueError as err:
                report.rows.append({**_blank([]), **base, "status": "damaged", "why": str(err)})
                continue
            train_keys.update(dict.fromkeys(k for k in row if k not in TRAIN_COLUMNS))
            report.rows.append({**_blank([]), **base, **row, "status": status, "why": why})
        else:
            partial = job / "results.partial.csv"
            why = "no results yet: still running, failed or killed"
            if partial.is_file():
                done = max(0, len(partial.read_text(errors="replace").splitlines()) - 1)
                why = f"unfinished: {done} settings done (results.partial.csv; resume= continues)"
            report.rows.append({**_blank([]), **base, "status": "missing", "why": why})
    report.train_columns = list(train_keys)
    _add_not_started(root, report)
    for r in report.rows:
        for key in report.train_columns:
            r.setdefault(key, "")
    return report


def _add_not_started(root: Path, report: Report) -> None:
    listed = root / JOBS_FILE
    if not listed.is_file():
        return
    try:
        doc = _read_json(listed)
        jobs = doc["jobs"]
        entries = [(str(j["job"]), " ".join(str(o) for o in j["overrides"])) for j in jobs]
    except (ValueError, KeyError, TypeError) as err:
        why = str(err) if isinstance(err, ValueError) else f"{JOBS_FILE} is not a list of jobs"
        report.notes.append(f"{why.replace('jobs.json', JOBS_FILE)}: jobs that never started "
                            "cannot be listed")  # fmt: skip
        return
    seen = {r["overrides"] for r in report.rows}
    names = {r["job"] for r in report.rows}
    for job, overrides in entries:
        if overrides not in seen and job not in names:
            report.rows.append({**_blank(report.train_columns), "job": job, "overrides": overrides,
                                "status": "not started", "why": "listed in jobs.json, no folder"})  # fmt: skip


def summary_rows(sweep_dir: str | Path) -> list[dict[str, str]]:
    return collect(sweep_dir).rows


# ---------------------------------------------------------------------- across seeds
def without_seed(overrides: str, key: str = SEED_KEY) -> tuple[str, str | None]:
    """(the overrides without `key=...`, the seed they gave or None)."""
    kept, seed = [], None
    for token in overrides.split():
        name, _, value = token.partition("=")
        if name.lstrip("+~") == key:
            seed = value
        else:
            kept.append(token)
    return " ".join(kept), seed


def iqm(x: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean: the mean of the middle 50 % (25 % trimmed at each end)."""
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=axis)


def stratified_bootstrap_ci(
    groups: list[np.ndarray], stat=iqm, reps: int = 2000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile interval of `stat` over the pooled groups, each group's values resampled
    with replacement within the group (`reps` times)."""
    rng = np.random.default_rng(seed)
    draws = [g[rng.integers(0, len(g), size=(reps, len(g)))] for g in groups if len(g)]
    pooled = np.concatenate(draws, axis=1)
    values = np.asarray(stat(pooled, axis=1), dtype=np.float64)
    lo, hi = np.percentile(values, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def _t_ci(x: np.ndarray) -> float:
    from scipy import stats

    n = len(x)
    return float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan


def seed_table(
    rows: list[dict[str, str]], metrics: tuple[str, ...] | None = None, use_iqm: bool = False,
    reps: int = 2000, key: str = SEED_KEY,
) -> list[dict[str, Any]]:  # fmt: skip
    """One row per group of ok rows whose overrides differ only in `key=` (and per setting)
    and metric: seeds, mean, ci95 over the seeds (and iqm, its bootstrap interval); an `all`
    row per metric over every group with two or more seeds."""
    groups: dict[tuple[str, str], list[dict[str, str]]] = {}
    for r in rows:
        if r["status"] == "ok":
            rest, _ = without_seed(r["overrides"], key)
            groups.setdefault((rest, r.get("setting", "")), []).append(r)
    if metrics is None:
        metrics = tuple(m for m in SEED_METRICS if any(r.get(m) not in ("", None) for r in rows))
    out: list[dict[str, Any]] = []
    pooled: dict[str, list[np.ndarray]] = {}
    for (rest, setting), members in groups.items():
        seeds = [without_seed(m["overrides"], key)[1] or "default" for m in members]
        if len(set(seeds)) < 2:
            continue
        for metric in metrics:
            x = np.array([float(m[metric]) for m in members if m.get(metric) not in ("", None)])
            x = x[~np.isnan(x)]
            if not len(x):
                continue
            entry = {"group": rest, "setting": setting, "metric": metric, "seeds": len(x),
                     "mean": float(x.mean()), "ci95": _t_ci(x)}  # fmt: skip
            if use_iqm:
                entry["iqm"] = float(iqm(x))
                entry["iqm_lo"], entry["iqm_hi"] = stratified_bootstrap_ci([x], reps=reps)
            out.append(entry)
            pooled.setdefault(metric, []).append(x)
    for metric, xs in pooled.items():
        if len(xs) < 2:
            continue
        x = np.concatenate(xs)
        entry = {"group": "all", "setting": f"{len(xs)} groups", "metric": metric,
                 "seeds": len(x), "mean": float(x.mean()), "ci95": _t_ci(x)}  # fmt: skip
        if use_iqm:
            entry["iqm"] = float(iqm(x))
            entry["iqm_lo"], entry["iqm_hi"] = stratified_bootstrap_ci(xs, reps=reps)
        out.append(entry)
    return out


# ---------------------------------------------------------------------- the files
def _fmt(value: Any, digits: int) -> str:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value) if value not in ("", None) else "–"
    return "–" if math.isnan(x) else f"{x:.{digits}f}"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def summary_markdown(report: Report | list[dict[str, str]], title: str,
                     seeds: list[dict[str, Any]] | None = None) -> str:  # fmt: skip
    rows = report.rows if isinstance(report, Report) else report
    train_cols = report.train_columns if isinstance(report, Report) else []
    evals = [r for r in rows if r.get("setting") or (r["status"] != "ok" and not r.get("frames"))]
    trains = [r for r in rows if r not in evals]
    lines = [f"### Sweep {title}", ""]
    if evals:
        header = ["job", "overrides", "setting", "runs", *(h for h, _ in _MD_COLUMNS.values())]
        lines += ["| " + " | ".join(header) + " |",
                  "| --- | --- | --- | " + " | ".join("---:" for _ in header[3:]) + " |"]  # fmt: skip
        for r in evals:
            if r["status"] != "ok":
                why = f"({r['status']}{': ' + r['why'] if r['why'] else ''})"
                cells = [r["job"], r["overrides"], why, ""] + [""] * len(_MD_COLUMNS)
            else:
                cells = [r["job"], r["overrides"], r["setting"], r["runs"]]
                cells += [_fmt(r[c], d) for c, (_, d) in _MD_COLUMNS.items()]
            lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        lines.append("")
    if trains:
        header = ["job", "overrides", "status", "frames", *train_cols]
        lines += ["| " + " | ".join(header) + " |",
                  "| --- | --- | --- | " + " | ".join("---:" for _ in header[3:]) + " |"]  # fmt: skip
        for r in trains:
            status = r["status"] + (f": {r['why']}" if r["why"] else "")
            cells = [r["job"], r["overrides"], status, r["frames"]]
            cells += [_fmt(r.get(c, ""), 3) for c in train_cols]
            lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        lines.append("")
    if seeds:
        has_iqm = "iqm" in seeds[0]
        header = ["group", "setting", "metric", "seeds", "mean ± ci95"] + (
            ["IQM [95 % CI]"] if has_iqm else []
        )
        lines += ["Across seeds (mean ± Student-t 95 % CI over the seeds"
                  + ("; IQM with a stratified-bootstrap 95 % interval" if has_iqm else "") + "):", "",
                  "| " + " | ".join(header) + " |",
                  "| --- | --- | --- | ---: | ---: |" + (" ---: |" if has_iqm else "")]  # fmt: skip
        for s in seeds:
            cells = [s["group"] or "(none)", s["setting"], s["metric"], str(s["seeds"]),
                     f"{_fmt(s['mean'], 3)} ± {_fmt(s['ci95'], 3)}"]  # fmt: skip
            if has_iqm:
                cells.append(
                    f"{_fmt(s['iqm'], 3)} [{_fmt(s['iqm_lo'], 3)}, {_fmt(s['iqm_hi'], 3)}]"
                )
            lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        lines.append("")
    counts = report.counts() if isinstance(report, Report) else {}
    ok_rows = sum(r["status"] == "ok" for r in rows)
    lines.append(
        f"{ok_rows} result rows; jobs: " + ", ".join(f"{n} {s}" for s, n in counts.items()) + "."
    )
    return "\n".join(lines) + "\n"


def _csv(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write_summary(
    sweep_dir: str | Path, use_iqm: bool = False, reps: int = 2000, seed_key: str = SEED_KEY
) -> tuple[list[Path], Report]:
    """Write DIR/summary.csv, DIR/summary.md (and DIR/seeds.csv when jobs differ only in their
    seed); (the paths, the report). ReportError when the folder holds no job."""
    root = Path(sweep_dir)
    if not root.is_dir():
        raise ReportError(f"{root} is not a directory")
    report = collect(root)
    if not report.rows:
        raise ReportError(
            f"{root} holds no job (no results.csv, metrics.json nor .hydra/ below it)"
        )
    columns = [*SUMMARY_COLUMNS, *report.train_columns]
    written = [atomic_write(root / "summary.csv", _csv(report.rows, columns))]
    seeds = seed_table(report.rows, use_iqm=use_iqm, reps=reps, key=seed_key)
    if seeds:
        cols = ["group", "setting", "metric", "seeds", "mean", "ci95"]
        cols += ["iqm", "iqm_lo", "iqm_hi"] if use_iqm else []
        written.append(atomic_write(root / "seeds.csv", _csv(seeds, cols)))
    md = summary_markdown(report, str(root), seeds)
    written.insert(1, atomic_write(root / "summary.md", md))
    return written, report
