"""Experiment tables: this project's figures beside the paper's, as Markdown and LaTeX.

Built from the run directory's files alone (`experiment.json`, `results.csv`, `metrics.json`),
so `vorl-report RUN_DIR` can rebuild them. One row per setting, in the experiment's order; one
column per axis, then per metric "ours" (mean ± std over the runs) and, when the experiment has
a reference CSV (package data in `vorl_trl/evaluation/reference/`), "paper" (the row whose
columns equal the setting's paper keys; "–" when the paper has none).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from vorl_trl import __version__
from vorl_trl.errors import ConfigError

DASH = "–"


@dataclass(frozen=True)
class Metric:
    """A table column: the aggregate in metrics.json, the paper's columns, the display."""

    md: str  # Markdown header
    tex: str  # LaTeX header
    agg: str  # key of metrics.json's per-setting "aggregate"
    paper_mean: str | None = None  # reference CSV column
    paper_std: str | None = None
    digits: int = 2
    factor: float = 1.0  # ours x factor = the table's unit (the paper's columns are in it)


METRICS: dict[str, Metric] = {
    "sr": Metric("SR", "SR", "success", "sr_mean", "sr_std", 2),
    "el": Metric("EL", "EL", "el_success", "el_mean", "el_std", 1),
    "el_all": Metric("EL (all)", r"EL$_\mathrm{all}$", "el_all", None, None, 1),
    "overlap": Metric("Ω", r"$\Omega$", "overlap", "overlap_mean", "overlap_std", 2),
    "recoveries": Metric(
        "recoveries", "Rec.", "recoveries", "recoveries_mean", "recoveries_std", 1
    ),
    "planner_share": Metric(
        "π_plan (%)",
        r"$\pi_\mathrm{plan}$ (\%)",
        "planner_share",
        "planner_share_pct",
        None,
        1,
        100.0,
    ),
    "collisions": Metric("collisions", "Coll.", "collisions", None, None, 1),
    "blocked": Metric("blocked", "Blocked", "blocked", None, None, 1),
    "switches": Metric("switches", "Sw.", "switches", None, None, 1),
    "final_coverage": Metric("coverage (%)", r"Cov. (\%)", "final_coverage", None, None, 1, 100.0),
    # comm=limited (vorl_trl.evaluation.aggregate.EXTRA_SCALARS)
    "redundant": Metric("redundant (%)", r"Red. (\%)", "redundant_share", None, None, 1, 100.0),
    "conflicts": Metric("conflicts", "Confl.", "conflicting_claims", None, None, 1),
    "messages_sent": Metric("msgs sent", "Sent", "messages_sent", None, None, 0),
    "messages_lost": Metric("msgs lost", "Lost", "messages_lost", None, None, 0),
}


def load_reference(name: str) -> list[dict[str, str]]:
    """Rows of a reference CSV shipped with the package (ConfigError when there is none)."""
    folder = resources.files("vorl_trl.evaluation").joinpath("reference")
    try:
        text = folder.joinpath(name).read_text()
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        have = sorted(p.name for p in folder.iterdir() if p.name.endswith(".csv"))
        raise ConfigError(f"no reference file {name!r}; shipped: {', '.join(have)}") from None
    return list(csv.DictReader(text.splitlines()))


def _same(a: str, b: str) -> bool:
    try:
        return math.isclose(float(a), float(b))
    except ValueError:
        return a.strip() == b.strip()


def paper_row(reference: list[dict[str, str]], keys: dict[str, str]) -> dict[str, str] | None:
    """The first reference row whose columns equal `keys` (None when keys is empty or none)."""
    if not keys:
        return None
    for row in reference:
        if all(_same(row.get(k, ""), v) for k, v in keys.items()):
            return row
    return None


@dataclass
class RunSetting:
    """One setting of a run directory, joined from its files."""

    name: str
    labels: dict[str, str]
    values: dict[str, float | None]
    paper: dict[str, str]
    row: dict[str, str]  # results.csv
    aggregate: dict[str, dict[str, float | None]]
    episodes: list[dict[str, Any]]
    coverage: tuple[Any, Any] | None = None  # (mean, ci95) over t, when no episodes carry it


def load_run(run_dir: str | Path) -> tuple[dict[str, Any], list[RunSetting]]:
    """(experiment.json, the settings in the experiment's order) of an experiment run dir."""
    run_dir = Path(run_dir)
    exp = json.loads((run_dir / "experiment.json").read_text())
    with open(run_dir / "results.csv") as fh:
        rows = {r["setting"]: r for r in csv.DictReader(fh)}
    metrics = json.loads((run_dir / "metrics.json").read_text())["settings"]
    out = []
    for s in exp["settings"]:
        name = s["setting"]
        if name not in rows or name not in metrics:
            raise ValueError(f"{run_dir}: setting {name} of experiment.json has no results")
        m = metrics[name]
        out.append(RunSetting(name, s["labels"], s["values"], s["paper"], rows[name],
                              m["aggregate"], m["episodes"]))  # fmt: skip
    return exp, out


def _num(x: Any) -> float:
    if x is None or x == "":
        return math.nan
    return float(x)


def _pm(mean: float, std: float, digits: int) -> str:
    if math.isnan(mean):
        return DASH
    if math.isnan(std):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def ours(setting: RunSetting, metric: Metric, spread: str = "std") -> tuple[float, float]:
    """(mean, spread) of a metric in the table's unit; spread `std` or `ci95`."""
    agg = setting.aggregate.get(metric.agg) or {}
    return _num(agg.get("mean")) * metric.factor, _num(agg.get(spread)) * metric.factor


def table_rows(
    exp: dict[str, Any], settings: list[RunSetting]
) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the comparison table, cells as plain text (Unicode ±)."""
    reference = load_reference(exp["reference"]) if exp.get("reference") else None
    header = list(exp["axes"])
    for key in exp["metrics"]:
        m = METRICS[key]
        header.append(m.md)
        if reference is not None and m.paper_mean:
            header.append(f"{m.md} paper")
    header.append("runs")
    rows = []
    for s in settings:
        cells = [s.labels[a] for a in exp["axes"]]
        ref = paper_row(reference, s.paper) if reference is not None else None
        for key in exp["metrics"]:
            m = METRICS[key]
            cells.append(_pm(*ours(s, m, exp.get("spread", "std")), m.digits))
            if reference is not None and m.paper_mean:
                if ref is None:
                    cells.append(DASH)
                else:
                    std = _num(ref.get(m.paper_std)) if m.paper_std else math.nan
                    cells.append(_pm(_num(ref.get(m.paper_mean)), std, m.digits))
        cells.append(s.row["runs"])
        rows.append(cells)
    return header, rows


def notes(exp: dict[str, Any], settings: list[RunSetting], version: str | None = None) -> list[str]:
    """The table's notes; `version`: the vorl-trl version that made the run (default: this)."""
    out = []
    if exp.get("note"):
        out.append(exp["note"])
    spread = "the 95 % CI half-width" if exp.get("spread") == "ci95" else "std"
    out.append(
        f"Ours: mean ± {spread} over the runs of each setting (EL over the successful runs; Ω "
        "the overlap of eq. 1)."
    )
    if exp.get("reference"):
        out.append(f"Paper: {exp['reference']} (the paper's claims, shown beside ours).")
    if exp.get("scale", 1.0) != 1.0:
        out.append(
            f"Scaled worlds (experiment.scale={exp['scale']}): not comparable with the paper."
        )
    device = settings[0].row["device"] if settings else "?"
    out.append(f"vorl-trl {version or __version__}, device {device}.")
    return out


def markdown(exp: dict[str, Any], settings: list[RunSetting], version: str | None = None) -> str:
    header, rows = table_rows(exp, settings)
    title = exp.get("title") or exp["name"]
    lines = [f"### {title}", "", "| " + " | ".join(header) + " |"]
    lines.append(
        "| "
        + " | ".join("---" if i < len(exp["axes"]) else "---:" for i in range(len(header)))
        + " |"
    )
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
    lines += [""] + [f"{n}  " for n in notes(exp, settings, version)]
    return "\n".join(lines).rstrip() + "\n"


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
        "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
        "±": r"$\pm$", "×": r"$\times$", "Ω": r"$\Omega$", "π": r"$\pi$", "–": "--"}  # fmt: skip


def tex_escape(text: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in text)


def latex(exp: dict[str, Any], settings: list[RunSetting]) -> str:
    header, rows = table_rows(exp, settings)
    n_axes = len(exp["axes"])
    tex_header = [tex_escape(h) for h in header[:n_axes]]
    reference = bool(exp.get("reference"))
    for key in exp["metrics"]:
        m = METRICS[key]
        tex_header.append(m.tex)
        if reference and m.paper_mean:
            tex_header.append(f"{m.tex} (paper)")
    tex_header.append("runs")
    spec = "l" * n_axes + "r" * (len(header) - n_axes)
    title = tex_escape(exp.get("title") or exp["name"])
    lines = [
        f"% {exp['name']}: generated by vorl-eval +experiment={exp['name']} (needs booktabs)",
        r"\begin{table}[t]",
        r"\centering",
        rf"\caption{{{title}. {tex_escape(' '.join(notes(exp, settings)))}}}",
        rf"\label{{tab:{exp['name']}}}",
        rf"\begin{{tabular}}{{{spec}}}",
        r"\toprule",
        " & ".join(tex_header) + r" \\",
        r"\midrule",
    ]
    lines += [" & ".join(tex_escape(c) for c in r) + r" \\" for r in rows]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def render_tables(run_dir: str | Path) -> list[Path]:
    """Write `table.md` and `table.tex` of an experiment run dir; their paths."""
    from vorl_trl.evaluation.files import atomic_write

    run_dir = Path(run_dir)
    exp, settings = load_run(run_dir)
    return [
        atomic_write(run_dir / "table.md", markdown(exp, settings)),
        atomic_write(run_dir / "table.tex", latex(exp, settings)),
    ]
