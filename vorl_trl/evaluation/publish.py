"""Results of record: a finished preset run published into `results/<preset>/`, and the docs'
result pages generated from those files alone.

`publish(run_dir, results_root)` copies what the docs need out of an experiment's run dir
(`vorl-eval +experiment=NAME`) into `results_root/<preset>/`:

- `results.csv`: the run's one row per setting, as vorl-eval wrote it;
- `experiment.json`: the experiment (axes, metrics, plots, reference) and each setting's labels,
  overrides and the checkpoint files its methods loaded (SHA-256);
- `summary.json`: per setting, its seed, worlds, T_max, wall time and per metric mean / std /
  ci95 / n (metrics.json without the per-episode lists);
- `episodes.csv`: one row per episode (setting, world index, success, EL, overlap, collisions,
  recoveries, planner share): what the paired tables take;
- `coverage.csv` (presets with a coverage plot): per setting and step, the mean and 95 % CI of
  the normalised new coverage;
- `manifest.json`: the command, the git commit (and whether the tree had uncommitted changes),
  the SHA-256 of every asset the run loaded and of every published file, seeds, runs, the
  machine (CPU model, cores; no paths, no host name), the package versions, the run's start and
  finish (UTC) and wall time.

Before it writes, `publish` rebuilds the table from the published files and refuses when it is
not the table the run dir gives. `render_docs(results_root)` makes, for every paper preset, the
page `docs/results/<preset>.md` (the table of `tables.py`, the paired differences over the same
worlds, the plots of `plots.py` as PNG beside it, the command that reproduces the run and a link
to its manifest; "not yet run" with the command for a preset without results) and the README's
headline block (VORL-EXPLORE on Table I). `check_docs` names every file that
differs from what the results give (`vorl-results docs --check`).
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import io
import json
import math
import os
import shlex
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from vorl_trl.evaluation.aggregate import CI_METHOD, summarize, write_json
from vorl_trl.evaluation.files import atomic_write
from vorl_trl.evaluation.provenance import ENVIRONMENT_FILE, environment, sha256_of
from vorl_trl.evaluation.record import json_ready
from vorl_trl.evaluation.tables import (
    DASH,
    METRICS,
    RunSetting,
    load_reference,
    load_run,
    markdown,
    paper_row,
    table_rows,
)

PAPER_PRESETS = (
    "table1", "table2", "ablation_coupling", "allocator_scaling", "factory", "comm_robustness",
)  # fmt: skip
REPO_URL = "https://github.com/vorl-trl/vorl-trl"  # pyproject's Homepage
RESULTS_DIR = "results"
DOCS_DIR = "docs/results"
README = "README.md"
HEADLINE_BEGIN = "<!-- results:headline -->"
HEADLINE_END = "<!-- /results:headline -->"
DATA_FILES = ("results.csv", "experiment.json", "summary.json", "episodes.csv", "coverage.csv")
MANIFEST = "manifest.json"
EPISODE_COLUMNS = (
    "setting", "world", "success", "el", "overlap", "collisions", "recoveries", "planner_share",
)  # fmt: skip
# overrides that say where or how a run was written, not what it computed
_NOT_COMMAND = ("hydra.", "resume", "overwrite", "progress")


@dataclass(frozen=True)
class Paired:
    """A paired table: `target`'s SR minus each other level's of `axis`, over the same worlds,
    within each combination of the other axes; `branches`: a column for the better of these."""

    axis: str
    target: str
    branches: tuple[str, ...] = ()


PAIRED: dict[str, Paired] = {
    "table1": Paired("method", "VORL-EXPLORE", ("VORL-A*", "VORL-RL")),
    "table2": Paired("variant", "VORL-EXPLORE (Warm+Adapt)"),
    "ablation_coupling": Paired("variant", "Full"),
    "allocator_scaling": Paired("allocator", "coupled"),
    "factory": Paired("method", "VORL-EXPLORE"),
    "comm_robustness": Paired("method", "VORL-EXPLORE"),
}
HEADLINE = ("table1", "map")  # the preset and the axis whose levels are the headline's rows


# ------------------------------------------------------------------------------------ publish
def run_command(run_dir: Path) -> str | None:
    """`vorl-eval ...` as the run was started (its Hydra overrides, less those that only say
    where it was written), None when the run dir has no `.hydra/overrides.yaml`."""
    path = run_dir / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return None
    overrides = [str(o) for o in yaml.safe_load(path.read_text()) or []]
    kept = [o for o in overrides
            if not o.lstrip("+~").split("=", 1)[0].startswith(_NOT_COMMAND)]  # fmt: skip
    return shlex.join(["vorl-eval", *kept])


def _machine_path(text: str) -> bool:
    """Whether a command line names an absolute path (a file of one machine)."""
    return any(
        part.startswith(("/", "~")) or (len(part) > 2 and part[1:3] == ":\\")
        for token in shlex.split(text)
        for part in token.split("=", 1)[1:]
    )


def _complete(exp: dict[str, Any]) -> bool:
    every = math.prod(len(levels) for levels in exp["axes"].values())
    return exp.get("scale", 1.0) == 1.0 and len(exp["settings"]) == every


def _iso(ts: float) -> str:
    return dt.datetime.fromtimestamp(ts, dt.timezone.utc).replace(microsecond=0).isoformat()


def _one_or_all(values: list[Any]) -> Any:
    distinct = list(dict.fromkeys(values))
    return distinct[0] if len(distinct) == 1 else distinct


def _compact(x: Any) -> Any:
    """Floats to 10 significant digits (NaN -> None), recursively: what summary.json keeps."""
    if isinstance(x, dict):
        return {k: _compact(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_compact(v) for v in x]
    if isinstance(x, float):
        return None if not math.isfinite(x) else float(f"{x:.10g}")
    return x


def summary_text(summary: dict[str, Any]) -> str:
    """summary.json: one line per metric of a setting (small, and diffs read well)."""
    dump = lambda x: json.dumps(_compact(json_ready(x)), allow_nan=False)  # noqa: E731
    lines = ["{", f' "preset": {dump(summary["preset"])},',
             f' "ci_method": {dump(summary["ci_method"])},', ' "settings": {']  # fmt: skip
    names = list(summary["settings"])
    for i, name in enumerate(names):
        entry = summary["settings"][name]
        head = [f"   {dump(k)}: {dump(v)}," for k, v in entry.items() if k != "aggregate"]
        agg = list(entry["aggregate"].items())
        body = [f'    {dump(k)}: {dump(v)}{"," if j < len(agg) - 1 else ""}'
                for j, (k, v) in enumerate(agg)]  # fmt: skip
        lines += [f"  {dump(name)}: {{", *head, '   "aggregate": {', *body, "   }",
                  "  }" + ("," if i < len(names) - 1 else "")]  # fmt: skip
    return "\n".join([*lines, " }", "}"]) + "\n"


def _episodes_csv(settings: list[RunSetting]) -> str:
    """One row per episode; `world` is the episode's world index in the seed's stream (a split
    run's metrics.json already counts from its `world_offset`)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(EPISODE_COLUMNS)

    def num(x: Any) -> str:
        return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"

    for s in settings:
        for e in s.episodes:
            writer.writerow([s.name, int(e["episode"]), int(bool(e["success"])),
                             "" if e["t_star"] is None else int(e["t_star"]), num(e["overlap"]),
                             int(e["collisions"]), int(e["recoveries"]),
                             num(e["planner_share"])])  # fmt: skip
    return buf.getvalue()


def _coverage_csv(settings: list[RunSetting]) -> str:
    from vorl_trl.evaluation.plots import coverage_band

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(("setting", "t", "mean", "ci95"))
    for s in settings:
        mean, ci = coverage_band(s)
        for t, (m, c) in enumerate(zip(mean.tolist(), ci.tolist(), strict=True)):
            writer.writerow((s.name, t, f"{m:.5f}", f"{c:.5f}"))
    return buf.getvalue()


def _assets(exp: dict[str, Any], recorded: dict[str, list[dict]] | None) -> tuple[list, str]:
    """(the union of the settings' asset records, each with the number of settings that loaded
    it; where they were recorded: run | publish | none)."""
    where = "run"
    per_setting = {s["setting"]: s.get("assets") for s in exp["settings"]}
    if any(v is None for v in per_setting.values()):
        per_setting, where = (recorded, "publish") if recorded is not None else ({}, "none")
    union: dict[tuple[str, str], dict[str, Any]] = {}
    for records in per_setting.values():
        for r in records or []:
            entry = union.setdefault((r["file"], r["sha256"]), {**r, "settings": 0})
            entry["settings"] += 1
    return sorted(union.values(), key=lambda r: r["file"]), where


def manifest_of(
    run_dir: Path,
    preset: str,
    exp: dict[str, Any],
    metrics: dict[str, Any],
    rows: list[dict[str, str]],
    recorded_assets: dict[str, list[dict]] | None = None,
    commit: str | None = None,
) -> dict[str, Any]:
    """The manifest of a run (the files' digests are added by `publish`). `commit`: the source
    commit of a run made from an installed package (which knows no git), as the publisher
    states it; refused when the run recorded a commit of its own."""
    env_path = run_dir / ENVIRONMENT_FILE
    invocations = json.loads(env_path.read_text())["invocations"] if env_path.is_file() else []
    env = invocations[-1] if invocations else environment()
    settings = [metrics[s["setting"]] for s in exp["settings"]]
    finished = (run_dir / "results.csv").stat().st_mtime
    started = env.get("started") if invocations else None
    wall = None
    if started:
        wall = round(finished - dt.datetime.fromisoformat(started).timestamp(), 1)
    assets, assets_where = _assets(exp, recorded_assets)
    command = run_command(run_dir)
    runs = [int(s["setting"]["runs"]) for s in settings]
    offsets = [int(s["world_offset"]) for s in settings]
    doc: dict[str, Any] = {
        "preset": preset,
        "experiment": exp["name"],
        "title": exp.get("title"),
        "command": command or f"vorl-eval +experiment={exp['name']}",
        "command_recorded": command is not None,
        "complete": _complete(exp),
        "scale": exp.get("scale", 1.0),
        "settings": len(settings),
        "runs": _one_or_all(runs),
        "seed": _one_or_all([int(s["seed"]) for s in settings]),
        "world_offset": _one_or_all(offsets),
        "worlds": [min(offsets), max(o + r for o, r in zip(offsets, runs, strict=True)) - 1],
        "device": _one_or_all([r["device"] for r in rows]),
        "vorl_trl": env["vorl_trl"],
        "python": env["python"],
        "packages": env["packages"],
        "git": env["git"],
        "machine": env["machine"],
        "environment_recorded": "run" if invocations else "publish",
        "invocations": len(invocations),
        "started": started,
        "finished": _iso(finished),
        "wall_s": wall,
        "rollout_wall_s": round(sum(float(s["wall_s"]) for s in settings), 1),
        "assets": assets,
        "assets_recorded": assets_where,
        "ci_method": CI_METHOD,
    }
    if commit is not None:
        if doc["git"] is not None:
            raise ValueError(f"the run recorded commit {doc['git']['commit']}; --commit is for a "
                             "run from an installed package, which records none")  # fmt: skip
        doc["git"] = {"commit": commit, "dirty": False, "stated_at_publish": True}
    commits = {json.dumps(i.get("git"), sort_keys=True) for i in invocations}
    if len(commits) > 1:
        doc["earlier_git"] = [i.get("git") for i in invocations[:-1]]
    return doc


def publish(
    run_dir: str | Path,
    results_root: str | Path = RESULTS_DIR,
    preset: str | None = None,
    partial: bool = False,
    recorded_assets: dict[str, list[dict]] | None = None,
    commit: str | None = None,
) -> Path:
    """Publish the finished experiment run `run_dir` into `results_root/<preset>/` (replaced
    whole); its path. ValueError (one line) for a run dir that is not a finished experiment, a
    preset name that is not the run's, a scaled or selected run unless `partial`, a command
    that names a machine path, or a published table that differs from the run's.
    `recorded_assets`: setting -> asset records, for a run dir whose experiment.json predates
    them (see `vorl-results publish`)."""
    run_dir = Path(run_dir)
    if not (run_dir / "experiment.json").is_file():
        raise ValueError(f"{run_dir} holds no experiment.json: not a `vorl-eval +experiment=` run")
    if not (run_dir / "results.csv").is_file():
        raise ValueError(f"{run_dir} holds no results.csv: the run has not finished")
    exp, settings = load_run(run_dir)
    name = preset or exp["name"]
    if preset is not None and preset != exp["name"]:
        raise ValueError(f"{run_dir} is a run of {exp['name']!r}, not of {preset!r}")
    if not partial and not _complete(exp):
        raise ValueError(f"{run_dir} is a scaled or selected run of {exp['name']} "
                         f"({len(exp['settings'])} settings, scale {exp.get('scale', 1.0)}); "
                         "--partial publishes it anyway (its page says so)")  # fmt: skip
    metrics = json.loads((run_dir / "metrics.json").read_text())["settings"]
    with open(run_dir / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    manifest = manifest_of(run_dir, name, exp, metrics, rows, recorded_assets, commit)
    if _machine_path(manifest["command"]):
        raise ValueError(f"the run's command names a path of this machine: {manifest['command']}")

    summary = {"preset": name, "ci_method": CI_METHOD, "settings": {
        s.name: {k: metrics[s.name][k] for k in ("seed", "world_offset", "t_max", "wall_s",
                                                 "planner_share_pooled")}  # fmt: skip
        | {"runs": int(s.row["runs"]), "aggregate": s.aggregate}
        for s in settings
    }}  # fmt: skip
    root = Path(results_root)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=root))
    try:
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)  # mkdtemp makes it private
        shutil.copyfile(run_dir / "results.csv", tmp / "results.csv")
        shutil.copyfile(run_dir / "experiment.json", tmp / "experiment.json")
        atomic_write(tmp / "summary.json", summary_text(summary))
        atomic_write(tmp / "episodes.csv", _episodes_csv(settings))
        if any(p["kind"] == "coverage" for p in exp["plots"]):
            atomic_write(tmp / "coverage.csv", _coverage_csv(settings))
        manifest["files"] = {f: sha256_of(tmp / f) for f in DATA_FILES if (tmp / f).is_file()}
        write_json(tmp / MANIFEST, manifest)
        _, published, _ = load_published(tmp)
        if table_rows(exp, published) != table_rows(exp, settings):
            raise ValueError(f"the table of the published files differs from {run_dir}'s")
        target = root / name
        old = root / f".{name}.old"
        shutil.rmtree(old, ignore_errors=True)
        if target.exists():
            os.replace(target, old)
        os.replace(tmp, target)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return root / name


# ------------------------------------------------------------------------- published results
def load_published(
    preset_dir: str | Path,
) -> tuple[dict[str, Any], list[RunSetting], dict[str, Any]]:
    """(experiment.json, the settings, manifest.json) of `results/<preset>/`; each setting's
    `episodes` are the rows of episodes.csv (success, el, ... as numbers), its `coverage` the
    band of coverage.csv when there is one."""
    d = Path(preset_dir)
    exp = json.loads((d / "experiment.json").read_text())
    manifest = json.loads((d / MANIFEST).read_text())
    summary = json.loads((d / "summary.json").read_text())["settings"]
    with open(d / "results.csv") as fh:
        rows = {r["setting"]: r for r in csv.DictReader(fh)}
    episodes: dict[str, list[dict[str, Any]]] = {}
    with open(d / "episodes.csv") as fh:
        for r in csv.DictReader(fh):
            episodes.setdefault(r["setting"], []).append({
                "world": int(r["world"]), "success": r["success"] == "1",
                "el": float(r["el"]) if r["el"] else None,
                **{k: float(r[k]) if r[k] else math.nan
                   for k in ("overlap", "collisions", "recoveries", "planner_share")},
            })  # fmt: skip
    bands: dict[str, tuple[list[float], list[float]]] = {}
    if (d / "coverage.csv").is_file():
        with open(d / "coverage.csv") as fh:
            for r in csv.DictReader(fh):
                mean, ci = bands.setdefault(r["setting"], ([], []))
                mean.append(float(r["mean"]))
                ci.append(float(r["ci95"]))
    settings = []
    for s in exp["settings"]:
        n = s["setting"]
        if n not in rows or n not in summary:
            raise ValueError(f"{d}: setting {n} of experiment.json has no results")
        settings.append(RunSetting(n, s["labels"], s["values"], s["paper"], rows[n],
                                   summary[n]["aggregate"], episodes.get(n, []),
                                   bands.get(n)))  # fmt: skip
    return exp, settings, manifest


def data_digest(preset_dir: str | Path) -> str:
    """SHA-256 over the published files of a preset (names and contents), first 12 digits."""
    h = hashlib.sha256()
    for f in (*DATA_FILES, MANIFEST):
        path = Path(preset_dir) / f
        if path.is_file():
            h.update(f"{f}\0{sha256_of(path)}\0".encode())
    return h.hexdigest()[:12]


# ------------------------------------------------------------------------------ paired tables
def _signed(x: float) -> str:
    return f"{x:+.2f}"


def diff_cell(d: dict[str, float]) -> str:
    """A paired mean difference and its 95 % CI: "+0.05 [-0.03, +0.13]"."""
    if not d["n"]:
        return DASH
    if math.isnan(d["ci95"]):
        return _signed(d["mean"])
    return (
        f"{_signed(d['mean'])} [{_signed(d['mean'] - d['ci95'])}, {_signed(d['mean'] + d['ci95'])}]"
    )


def _successes(s: RunSetting) -> dict[int, float]:
    return {e["world"]: float(e["success"]) for e in s.episodes}


def paired_diffs(target: RunSetting, other: RunSetting) -> list[float]:
    """target's success minus other's on each world both ran, in world order."""
    a, b = _successes(target), _successes(other)
    return [a[w] - b[w] for w in sorted(set(a) & set(b))]


@dataclass
class PairedGroup:
    """The settings of one combination of the other axes."""

    labels: dict[str, str]
    by_level: dict[str, RunSetting] = field(default_factory=dict)


def paired_groups(exp: dict[str, Any], settings: list[RunSetting], axis: str) -> list[PairedGroup]:
    groups: dict[tuple[str, ...], PairedGroup] = {}
    others = [a for a in exp["axes"] if a != axis]
    for s in settings:
        key = tuple(s.labels[a] for a in others)
        group = groups.setdefault(key, PairedGroup({a: s.labels[a] for a in others}))
        group.by_level[s.labels[axis]] = s
    return list(groups.values())


def better_branch(group: PairedGroup, branches: tuple[str, ...]) -> str | None:
    """The branch with the higher SR in this group (the first on a tie); None when none ran."""
    have = [b for b in branches if b in group.by_level]
    if not have:
        return None
    return max(have, key=lambda b: (sum(_successes(group.by_level[b]).values())
                                    / max(len(group.by_level[b].episodes), 1),
                                    -have.index(b)))  # fmt: skip


def paired_markdown(exp: dict[str, Any], settings: list[RunSetting], spec: Paired) -> str | None:
    """The paired table of a preset (None when its target did not run)."""
    if spec.axis not in exp["axes"] or spec.target not in exp["axes"][spec.axis]:
        return None
    groups = [g for g in paired_groups(exp, settings, spec.axis) if spec.target in g.by_level]
    if not groups:
        return None
    others = [lv for lv in exp["axes"][spec.axis] if lv != spec.target
              and any(lv in g.by_level for g in groups)]  # fmt: skip
    header = [*groups[0].labels, f"{spec.target} SR", *(f"− {o}" for o in others)]
    if spec.branches:
        header.append("− better branch")
    lines = ["| " + " | ".join(header) + " |",
             "| " + " | ".join("---" if i < len(groups[0].labels) else "---:"
                               for i in range(len(header))) + " |"]  # fmt: skip
    for g in groups:
        t = g.by_level[spec.target]
        sr = summarize([float(e["success"]) for e in t.episodes])
        cells = [*g.labels.values(), f"{sr['mean']:.2f} ± {sr['ci95']:.2f}"
                 if not math.isnan(sr["ci95"]) else f"{sr['mean']:.2f}"]  # fmt: skip
        for o in others:
            cells.append(diff_cell(summarize(paired_diffs(t, g.by_level[o])))
                         if o in g.by_level else DASH)  # fmt: skip
        if spec.branches:
            best = better_branch(g, spec.branches)
            cells.append(DASH if best is None else
                         f"{diff_cell(summarize(paired_diffs(t, g.by_level[best])))} ({best})")  # fmt: skip
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    within = f", within each {', '.join(groups[0].labels)}" if groups[0].labels else ""
    what = (f"SR of {spec.target} minus the SR of each other {spec.axis} on the same worlds "
            f"(world by world{within}): mean and 95 % Student-t CI of the paired "
            "differences; SR ± its 95 % CI.")  # fmt: skip
    if spec.branches:
        what += f" Better branch: the higher SR of {' and '.join(spec.branches)} in that row."
    return "\n".join(lines) + "\n\n" + what + "\n"


# ------------------------------------------------------------------------------------- pages
def preset_title(preset: str) -> str:
    """The title of a preset (conf/experiment/<preset>.yaml), the name when it has none."""
    try:
        text = resources.files("vorl_trl.conf").joinpath("experiment", f"{preset}.yaml").read_text()
    except (FileNotFoundError, ModuleNotFoundError, NotADirectoryError):
        return preset
    return str((yaml.safe_load(text) or {}).get("experiment", {}).get("title") or preset)


def png_name(preset: str, plot: str) -> str:
    return f"{plot}.png" if plot.startswith(preset) else f"{preset}_{plot}.png"


def _url(preset: str, file: str | None = None) -> str:
    return (f"{REPO_URL}/blob/main/{RESULTS_DIR}/{preset}/{file}" if file
            else f"{REPO_URL}/tree/main/{RESULTS_DIR}/{preset}")  # fmt: skip


def _fence(*lines: str) -> list[str]:
    return ["```bash", *lines, "```"]


def _wall(seconds: float | None) -> str:
    if seconds is None:
        return "not recorded"
    s = int(round(seconds))
    h, m = divmod(s // 60, 60)
    return f"{h} h {m:02d} min" if h else (f"{m} min {s % 60:02d} s" if m else f"{s} s")


def _provenance(preset: str, manifest: dict[str, Any]) -> list[str]:
    git = manifest.get("git")
    if git:
        tree = "clean tree" if not git["dirty"] else "with uncommitted changes"
        if git.get("stated_at_publish"):
            tree = "an installed package built from it, as stated at publish"
        commit = f"commit [`{git['commit'][:10]}`]({REPO_URL}/commit/{git['commit']}) ({tree})"
    else:
        commit = "no git commit recorded (an installed package)"
    m = manifest["machine"]
    cores = f"{m['cores']} cores" + (f", {m['usable_cores']} used" if m.get("usable_cores") not in (None, m["cores"]) else "")  # fmt: skip
    machine = f"{m['cpu']} ({cores})" + (f", GPU {m['gpu']}" if m.get("gpu") else "")
    pk = manifest["packages"]
    versions = ", ".join(f"{p} {pk[p]}" for p in ("torch", "torchrl", "tensordict", "numba", "numpy")
                         if pk.get(p))  # fmt: skip
    assets = ", ".join(f"`{Path(a['file']).name}` (sha256 `{a['sha256'][:12]}`)"
                       for a in manifest["assets"]) or "none"  # fmt: skip
    if manifest.get("assets_recorded") == "none":
        assets = "not recorded"
    where = "" if manifest.get("environment_recorded") == "run" else " (recorded at publication)"
    files = ", ".join(f"[`{f}`]({_url(preset, f)})" for f in (*DATA_FILES, MANIFEST)
                      if f == MANIFEST or f in manifest.get("files", {}))  # fmt: skip
    return [
        f"- Run: vorl-trl {manifest['vorl_trl']} at {commit}{where}; device "
        f"{manifest['device']}; {versions}.",
        f"- Machine: {machine}; wall time {_wall(manifest.get('wall_s'))} "
        f"(rollouts {_wall(manifest.get('rollout_wall_s'))}).",
        f"- Checkpoints loaded: {assets}.",
        f"- Data: [`{RESULTS_DIR}/{preset}/`]({_url(preset)}): {files}.",
    ]


def _runs_text(manifest: dict[str, Any]) -> str:
    runs, seed, worlds = manifest["runs"], manifest["seed"], manifest["worlds"]
    runs_s = f"{runs} runs" if isinstance(runs, int) else f"{min(runs)}–{max(runs)} runs"
    seed_s = f"seed {seed}" if isinstance(seed, int) else "seeds " + ", ".join(map(str, seed))
    return (f"{manifest['settings']} settings, {runs_s} each ({seed_s}, worlds "
            f"{worlds[0]}–{worlds[1]})")  # fmt: skip


def page_published(preset: str, preset_dir: Path) -> tuple[str, list[tuple[str, dict]]]:
    """(the page of a published preset, its plots as (PNG name, plot spec))."""
    exp, settings, manifest = load_published(preset_dir)
    title = exp.get("title") or preset
    lines = [f"# {title}", "",
             f"<!-- generated by `vorl-results docs` from {RESULTS_DIR}/{preset}/ "
             f"(data {data_digest(preset_dir)}): rerun it, do not edit this page -->", ""]  # fmt: skip
    if not manifest.get("complete", True):
        every = math.prod(len(levels) for levels in exp["axes"].values())
        if manifest.get("scale", 1.0) != 1.0:
            lines += [f"> **Not the full preset**: a scaled run (experiment.scale = "
                      f"{manifest.get('scale')}, {manifest['settings']} settings), not comparable "
                      "with the paper.", ""]  # fmt: skip
        else:
            lines += [f"> **A selected run**: {manifest['settings']} of the preset's {every} "
                      "settings, at the preset's scale; the settings missing from the table "
                      "below have not been run for this page.", ""]  # fmt: skip
    lines += [f"{_runs_text(manifest)}. Reproduce the run and publish it:", "",
              *_fence(manifest["command"], "vorl-results publish RUN_DIR   # the run dir it printed",
                      "vorl-results docs"), "",
              *_provenance(preset, manifest), "", "## Results", ""]  # fmt: skip
    body = markdown(exp, settings, version=manifest["vorl_trl"]).split("\n", 2)[2]
    lines += [body.rstrip(), ""]
    spec = PAIRED.get(preset)
    table = paired_markdown(exp, settings, spec) if spec else None
    if table:
        lines += ["## Paired differences", "", table.rstrip(), ""]
    plots = [(png_name(preset, p["name"]), p) for p in exp["plots"]]
    if plots:
        lines += ["## Figures", ""]
        lines += [f"![{title}: {p['name']}]({png})\n" for png, p in plots]
    return "\n".join(lines).rstrip() + "\n", plots


def page_not_run(preset: str) -> str:
    """The page of a preset that has no results/ dir yet."""
    out = f"outputs/paper/{preset}"
    return "\n".join([
        f"# {preset_title(preset)}", "",
        f"<!-- generated by `vorl-results docs`: {RESULTS_DIR}/{preset}/ does not exist yet -->", "",
        f"Not yet run: `{RESULTS_DIR}/{preset}/` holds no results of record. "
        "Run the preset and publish it:", "",
        *_fence(f"vorl-eval +experiment={preset} hydra.run.dir={out}",
                f"vorl-results publish {out}", "vorl-results docs"), "",
        f"`scripts/paper_results.sh {preset}` does the three in one go.",
    ]) + "\n"  # fmt: skip


def headline_block(results_root: Path) -> str:
    """The README's headline (between the markers, markers included): VORL-EXPLORE on Table I,
    SR and its 95 % CI per map pooled over D, the paper's mean, and the paired difference to the
    better branch."""
    preset, row_axis = HEADLINE
    spec = PAIRED[preset]
    d = results_root / preset
    # absolute links: the README is the package's long description too
    page = f"docs/results/{preset}.md"
    page_url = f"{REPO_URL}/blob/main/{page}"
    if not (d / MANIFEST).is_file():
        body = [f"Table I has not been run yet: `vorl-eval +experiment={preset}`, then "
                f"`vorl-results publish RUN_DIR` and `vorl-results docs` ([{page}]({page_url})).", ""]  # fmt: skip
        return "\n".join([HEADLINE_BEGIN, *body, HEADLINE_END])
    exp, settings, manifest = load_published(d)
    reference = load_reference(exp["reference"]) if exp.get("reference") else []
    others = [a for a in exp["axes"] if a not in (spec.axis, row_axis)]
    rows = []
    for level in exp["axes"][row_axis]:
        here = [s for s in settings if s.labels[row_axis] == level]
        groups = paired_groups(exp, here, spec.axis)
        target = [g.by_level[spec.target] for g in groups if spec.target in g.by_level]
        if not target:
            continue
        sr = summarize([float(e["success"]) for t in target for e in t.episodes])
        paper = [paper_row(reference, t.paper) for t in target]
        paper_sr = [float(p[METRICS["sr"].paper_mean]) for p in paper if p]
        diffs: list[float] = []
        for g in groups:
            best = better_branch(g, spec.branches)
            if spec.target in g.by_level and best is not None:
                diffs += paired_diffs(g.by_level[spec.target], g.by_level[best])
        paper_cell = f"{sum(paper_sr) / len(paper_sr):.2f}" if paper_sr else DASH
        rows.append(f"| {level} | {sr['mean']:.2f} ± {sr['ci95']:.2f} | {paper_cell} | "
                    f"{diff_cell(summarize(diffs))} |")  # fmt: skip
    levels = {a: ", ".join(exp["axes"][a]) for a in others}
    over = "; ".join(f"{a} = {v}" for a, v in levels.items())
    runs = manifest["runs"]
    body = [
        f"VORL-EXPLORE on the paper's Table I ({over}; {runs} worlds per setting), pooled over "
        f"{', '.join(others) or 'the settings'}: its success rate with the 95 % CI, the paper's "
        "(mean of its rows), and the paired difference over the same worlds to the better of its "
        f"two branches ({' or '.join(spec.branches)}, whichever is higher in each setting).", "",
        f"| {row_axis} | SR (95 % CI) | paper | SR − better branch (95 % CI) |",
        "| --- | ---: | ---: | ---: |", *rows, "",
        f"Generated by `vorl-results docs` from [`{RESULTS_DIR}/{preset}/`]"
        f"({_url(preset, MANIFEST)}); every setting: [{page}]({page_url}).", "",
    ]  # fmt: skip
    return "\n".join([HEADLINE_BEGIN, *body, HEADLINE_END])


def replace_headline(readme: str, block: str) -> str | None:
    """`readme` with its headline block replaced by `block` (None when it has no markers)."""
    start, end = readme.find(HEADLINE_BEGIN), readme.find(HEADLINE_END)
    if start < 0 or end < start:
        return None
    return readme[:start] + block + readme[end + len(HEADLINE_END) :]


def presets_of(results_root: Path) -> list[str]:
    """The paper's presets, then any other preset published under `results_root`."""
    extra = sorted(p.name for p in results_root.glob("*") if (p / MANIFEST).is_file()
                   and p.name not in PAPER_PRESETS) if results_root.is_dir() else []  # fmt: skip
    return [*PAPER_PRESETS, *extra]


@dataclass
class Docs:
    """What the docs should hold: page path -> text, PNG path -> how to draw it."""

    pages: dict[Path, str]
    plots: dict[Path, Callable[[Path], Path]]
    readme: Path
    readme_text: str | None  # None: the README has no headline markers


def render_docs(
    results_root: str | Path = RESULTS_DIR, docs_dir: str | Path = DOCS_DIR,
    readme: str | Path = README,
) -> Docs:  # fmt: skip
    """Every docs file the results give (nothing written)."""
    from vorl_trl.evaluation import plots as plotting

    root, out = Path(results_root), Path(docs_dir)
    presets = presets_of(root)
    pages: dict[Path, str] = {}
    drawings: dict[Path, Callable[[Path], Path]] = {}
    for p in presets:
        d = root / p
        if (d / MANIFEST).is_file():
            text, plots = page_published(p, d)
            for png, plot in plots:

                def draw(path: Path, d=d, plot=plot) -> Path:
                    exp, settings, _ = load_published(d)
                    return plotting._KINDS[plot["kind"]](plot, exp, settings, path)

                drawings[out / png] = draw
        else:
            text = page_not_run(p)
        pages[out / f"{p}.md"] = text
    readme = Path(readme)
    current = readme.read_text() if readme.is_file() else ""
    return Docs(pages, drawings, readme, replace_headline(current, headline_block(root)))


def check_docs(docs: Docs) -> list[str]:
    """The files that differ from what the results give (a missing PNG, a page edited by hand,
    README without its headline markers or with another block); empty when all agree."""
    stale = []
    for path, text in docs.pages.items():
        if not path.is_file() or path.read_text() != text:
            stale.append(str(path))
    stale += [str(p) for p in docs.plots if not p.is_file()]
    if docs.readme_text is None:
        stale.append(f"{docs.readme} (no {HEADLINE_BEGIN} ... {HEADLINE_END} block)")
    elif docs.readme.read_text() != docs.readme_text:
        stale.append(str(docs.readme))
    return stale


def write_docs(docs: Docs) -> list[Path]:
    """Write every page, PNG and the README block that differs; the files changed. ValueError
    when the README has no headline markers (the rest is written first)."""
    changed = []
    for path, text in docs.pages.items():
        if not path.is_file() or path.read_text() != text:
            changed.append(atomic_write(path, text))
    for path, draw in docs.plots.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.png")
        try:
            draw(tmp)
            if not path.is_file() or path.read_bytes() != tmp.read_bytes():
                os.replace(tmp, path)
                changed.append(path)
        finally:
            tmp.unlink(missing_ok=True)
    if docs.readme_text is None:
        raise ValueError(f"{docs.readme} has no {HEADLINE_BEGIN} ... {HEADLINE_END} block")
    if docs.readme.read_text() != docs.readme_text:
        changed.append(atomic_write(docs.readme, docs.readme_text))
    return changed
