"""`vorl-report` on damaged, missing and unfinished jobs (each listed as ok / damaged (file and
why) / missing / not started, never `ok` for a damaged one; one line each, no traceback), on
training sweeps (final evaluation per job) and across seeds (mean with a CI over the seeds, IQM
with a stratified-bootstrap interval). The sweeps are written by hand: no rollout runs here."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from cli_main import run_main

from vorl_trl.cli import report as report_cli
from vorl_trl.evaluation.aggregate import RESULTS_COLUMNS
from vorl_trl.evaluation.report import iqm, seed_table, stratified_bootstrap_ci, without_seed


def _row(setting: str = "s12_n2_d2_nearest_random", sr: float = 0.5) -> dict[str, str]:
    row = {c: "" for c in RESULTS_COLUMNS}
    row.update(setting=setting, map_size="12", robots="2", dynamic_obstacles="2", allocator="nearest",
               executor="random", gate="none", runs="4", sr_mean=f"{sr:g}", sr_std="0.5",
               el_all_mean="30", overlap_mean="0.2", wall_s="1.5", device="cpu")  # fmt: skip
    return row


def _results_text(rows: list[dict[str, str]]) -> str:
    lines = [",".join(RESULTS_COLUMNS)] + [",".join(r[c] for c in RESULTS_COLUMNS) for r in rows]
    return "\n".join(lines) + "\n"


def _eval_job(job: Path, overrides: list[str], rows: list[dict[str, str]] | None = None) -> Path:
    rows = [_row()] if rows is None else rows
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    (job / "results.csv").write_text(_results_text(rows))
    (job / "metrics.json").write_text(json.dumps({"settings": {r["setting"]: {} for r in rows}}))
    return job


def _train_job(job: Path, overrides: list[str], frames: int = 2048, total: int = 2048,
               sr: float = 0.75) -> Path:  # fmt: skip
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    summary = {"frames": frames, "iterations": frames // 1024,
               "last": {"train/reward": 0.1, "iteration": 2},
               "last_eval": {"eval/success_rate": sr, "eval/el_all": 40.0}}  # fmt: skip
    doc = {"summary": summary, "config": {"collector": {"total_frames": total}}, "history": []}
    (job / "metrics.json").write_text(json.dumps(doc))
    return job


def _sweep(tmp_path: Path, n: int = 2) -> Path:
    sweep = tmp_path / "sweep"
    for k in range(n):
        _eval_job(sweep / str(k), ["env=tiny", f"env.dynamic_obstacles={k + 1}"])
    (sweep / "jobs.json").write_text(json.dumps(
        {"jobs": [{"job": str(k), "overrides": ["env=tiny", f"env.dynamic_obstacles={k + 1}"]} for k in range(n)]}
    ))  # fmt: skip
    return sweep


def _report(monkeypatch, capsys, *argv: str) -> tuple[int, str, str]:
    return run_main(monkeypatch, capsys, "vorl-report", lambda: report_cli.main(list(argv)))


def _statuses(sweep: Path) -> list[tuple[str, str, str]]:
    with open(sweep / "summary.csv") as fh:
        return [(r["job"], r["status"], r["why"]) for r in csv.DictReader(fh)]


def _header_only(job: Path) -> None:
    (job / "results.csv").write_text(",".join(RESULTS_COLUMNS) + "\n")


def _truncated(job: Path) -> None:
    text = (job / "results.csv").read_text()
    (job / "results.csv").write_text(text[: len(text) - 9])


def _short_row(job: Path) -> None:
    text = (job / "results.csv").read_text().splitlines()
    (job / "results.csv").write_text(text[0] + "\n" + ",".join(text[1].split(",")[:5]) + "\n")


def _words_sr(job: Path) -> None:
    (job / "results.csv").write_text(_results_text([{**_row(), "sr_mean": "high"}]))


def _sr_range(job: Path) -> None:
    (job / "results.csv").write_text(_results_text([_row(sr=1.7)]))


def _no_column(job: Path) -> None:
    cols = [c for c in RESULTS_COLUMNS if c != "sr_mean"]
    (job / "results.csv").write_text(
        ",".join(cols) + "\n" + ",".join(_row()[c] for c in cols) + "\n"
    )


def _empty(job: Path) -> None:
    (job / "results.csv").write_text("")


def _more_settings(job: Path) -> None:
    (job / "metrics.json").write_text(json.dumps({"settings": {"a": {}, "b": {}}}))


def _broken_metrics(job: Path) -> None:
    (job / "metrics.json").write_text('{"settings": {"s12')


def _broken_overrides(job: Path) -> None:
    (job / ".hydra" / "overrides.yaml").write_text("- env=tiny\n- [unclosed\n")


def _mapping_overrides(job: Path) -> None:
    (job / ".hydra" / "overrides.yaml").write_text("env: tiny\n")


def _binary(job: Path) -> None:
    (job / "results.csv").write_bytes(b"\xff\xfe\x00results")


def _no_runs(job: Path) -> None:
    (job / "results.csv").write_text(_results_text([{**_row(), "runs": ""}]))


DAMAGE = [
    (_header_only, "results.csv holds only a header"),
    (_truncated, "results.csv is truncated"),
    (_short_row, "results.csv row 1 has 5 of"),
    (_words_sr, "sr_mean is 'high', not a number"),
    (_sr_range, "sr_mean 1.7 is not in [0, 1]"),
    (_no_column, "results.csv has no column 'sr_mean'"),
    (_empty, "results.csv is empty"),
    (_more_settings, "metrics.json 2 settings"),
    (_broken_metrics, "metrics.json is not valid JSON"),
    (_broken_overrides, ".hydra/overrides.yaml cannot be read"),
    (_mapping_overrides, ".hydra/overrides.yaml is not a list"),
    (_binary, "results.csv cannot be read"),
    (_no_runs, "runs is ''"),
]


@pytest.mark.parametrize("damage, why", DAMAGE, ids=[d[0].__name__ for d in DAMAGE])
def test_faults_report__a_damaged_job_is_listed_damaged_with_the_file_and_why(
    damage, why, tmp_path, monkeypatch, capsys
):
    sweep = _sweep(tmp_path)
    damage(sweep / "1")
    code, out, err = _report(monkeypatch, capsys, str(sweep))
    assert code == 0, err
    assert "Traceback" not in err
    assert err.strip().splitlines() == [f"vorl-report: damaged: job 1: {_statuses(sweep)[1][2]}"]
    assert why in err, err
    assert "2 jobs: 1 ok, 1 damaged, 0 missing, 0 not started; 1 result rows" in out
    assert [s[:2] for s in _statuses(sweep)] == [("0", "ok"), ("1", "damaged")]  # never ok
    md = (sweep / "summary.md").read_text()
    assert "(damaged: " in md and "1 result rows" in md


def test_faults_report__a_job_still_running_and_one_unfinished_are_missing(
    tmp_path, monkeypatch, capsys
):
    sweep = _sweep(tmp_path, 1)
    (sweep / "1" / ".hydra").mkdir(parents=True)  # started, nothing written yet
    (sweep / "2" / ".hydra").mkdir(parents=True)
    (sweep / "2" / "results.partial.csv").write_text(_results_text([_row()]))
    code, out, _ = _report(monkeypatch, capsys, str(sweep))
    assert code == 0
    statuses = _statuses(sweep)
    assert [s[1] for s in statuses] == ["ok", "missing", "missing"]
    assert "still running" in statuses[1][2] and "1 settings done" in statuses[2][2]
    assert "3 jobs: 1 ok, 0 damaged, 2 missing, 0 not started" in out


@pytest.mark.parametrize("text, why", [('{"jobs": [{"job": "0"', "jobs.json is not valid JSON"),
                                       ('{"jobs": 3}', "jobs.json is not a list of jobs"),
                                       ("[1, 2]", "jobs.json is not a list of jobs")])  # fmt: skip
def test_faults_report__a_broken_jobs_json_is_one_note_and_the_jobs_still_listed(
    text, why, tmp_path, monkeypatch, capsys
):
    sweep = _sweep(tmp_path)
    (sweep / "jobs.json").write_text(text)
    code, out, err = _report(monkeypatch, capsys, str(sweep))
    assert code == 0 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vorl-report: note: {why}"), err
    assert lines[0].endswith(": jobs that never started cannot be listed")
    assert [s[1] for s in _statuses(sweep)] == ["ok", "ok"]


def test_faults_report__a_job_listed_in_jobs_json_without_a_folder_is_not_started(
    tmp_path, monkeypatch, capsys
):
    sweep = _sweep(tmp_path)
    doc = json.loads((sweep / "jobs.json").read_text())
    doc["jobs"].append({"job": "2", "overrides": ["env=tiny", "env.dynamic_obstacles=9"]})
    (sweep / "jobs.json").write_text(json.dumps(doc))
    code, out, _ = _report(monkeypatch, capsys, str(sweep))
    assert code == 0 and "1 not started" in out
    assert _statuses(sweep)[2] == ("2", "not started", "listed in jobs.json, no folder")


@pytest.mark.parametrize("argv, why", [(["{tmp}/none"], "is not a directory"), (["{tmp}"], "holds no job"),
                                       (["{tmp}", "--bootstrap", "5"], "--bootstrap")])  # fmt: skip
def test_faults_report__what_cannot_be_summarised_is_one_line_exit_2(
    argv, why, tmp_path, monkeypatch, capsys
):
    code, _, err = _report(monkeypatch, capsys, *[a.format(tmp=tmp_path) for a in argv])
    lines = err.strip().splitlines()  # argparse's usage, then one line
    assert code == 2 and why in lines[-1] and lines[-1].startswith("vorl-report: error: ")
    assert "Traceback" not in err


# ------------------------------------------------------------------ training sweeps
def test_faults_report__a_training_sweep_lists_each_job_s_final_evaluation(
    tmp_path, monkeypatch, capsys
):
    sweep = tmp_path / "train"
    _train_job(sweep / "0", ["seed=0"], sr=0.5)
    _train_job(sweep / "1", ["seed=1"], sr=0.75)
    _train_job(sweep / "2", ["seed=2"], frames=1024)  # stopped half-way (SIGTERM)
    (sweep / "3" / ".hydra").mkdir(parents=True)
    _train_job(sweep / "4", ["seed=4"])
    (sweep / "4" / "metrics.json").write_text('{"summary": {"fra')
    code, out, err = _report(monkeypatch, capsys, str(sweep))
    assert code == 0, err
    assert "5 jobs: 2 ok, 1 damaged, 2 missing, 0 not started; 2 result rows" in out
    with open(sweep / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["status"], r["eval/success_rate"]) for r in rows[:2]] == [
        ("ok", "0.5"),
        ("ok", "0.75"),
    ]
    assert rows[0]["frames"] == "2048" and rows[0]["eval/el_all"] == "40.0"
    assert rows[2]["status"] == "missing" and "frames=1024 of 2048" in rows[2]["why"]
    assert rows[4]["status"] == "damaged" and "metrics.json is not valid JSON" in rows[4]["why"]
    seeds = list(csv.DictReader(open(sweep / "seeds.csv")))
    sr = next(s for s in seeds if s["metric"] == "eval/success_rate")
    assert sr["seeds"] == "2" and float(sr["mean"]) == pytest.approx(0.625)


# ------------------------------------------------------------------ across seeds
def test_faults_report__jobs_differing_only_in_seed_are_aggregated_with_a_ci(
    tmp_path, monkeypatch, capsys
):
    sweep = tmp_path / "seeds"
    srs = {(d, s): 0.05 + 0.1 * s + 0.3 * d for d in (1, 2) for s in range(4)}
    for k, ((d, s), sr) in enumerate(srs.items()):
        _eval_job(sweep / str(k), ["env=tiny", f"env.dynamic_obstacles={d}", f"seed={10000 + s}"],
                  [_row(f"d{d}", sr)])  # fmt: skip
    code, out, err = _report(monkeypatch, capsys, str(sweep), "--iqm", "--bootstrap", "500")
    assert code == 0, err
    rows = [r for r in csv.DictReader(open(sweep / "seeds.csv")) if r["metric"] == "sr_mean"]
    assert [(r["group"], r["seeds"]) for r in rows] == [
        ("env=tiny env.dynamic_obstacles=1", "4"), ("env=tiny env.dynamic_obstacles=2", "4"), ("all", "8")
    ]  # fmt: skip
    x = np.array([srs[(1, s)] for s in range(4)])
    from scipy import stats

    assert float(rows[0]["mean"]) == pytest.approx(x.mean())
    assert float(rows[0]["ci95"]) == pytest.approx(stats.t.ppf(0.975, 3) * x.std(ddof=1) / 2)
    assert float(rows[0]["iqm"]) == pytest.approx(np.sort(x)[1:3].mean())
    assert float(rows[0]["iqm_lo"]) <= float(rows[0]["iqm"]) <= float(rows[0]["iqm_hi"])
    assert "Across seeds" in (sweep / "summary.md").read_text()


def test_faults_report__damaged_and_missing_seeds_are_left_out_of_the_mean():
    rows = [{"status": "ok", "overrides": f"a=1 seed={s}", "setting": "x", "sr_mean": str(v)}
            for s, v in ((0, 0.2), (1, 0.4))]  # fmt: skip
    rows.append({"status": "damaged", "overrides": "a=1 seed=2", "setting": "", "sr_mean": ""})
    rows.append({"status": "ok", "overrides": "a=2 seed=0", "setting": "x", "sr_mean": "0.9"})
    table = seed_table(rows, ("sr_mean",))
    assert [(t["group"], t["seeds"], round(t["mean"], 6)) for t in table] == [("a=1", 2, 0.3)]


def test_faults_report__iqm_and_the_stratified_bootstrap():
    x = np.array([0.0, 1.0, 2.0, 3.0, 100.0, 5.0, 6.0, 7.0])
    assert iqm(x) == pytest.approx(np.mean([2.0, 3.0, 5.0, 6.0]))  # the outlier is trimmed
    groups = [np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.8, 0.9, 1.0, 0.7])]
    lo, hi = stratified_bootstrap_ci(groups, reps=400, seed=3)
    assert lo <= iqm(np.concatenate(groups)) <= hi
    assert (lo, hi) == stratified_bootstrap_ci(groups, reps=400, seed=3)  # seeded: repeatable
    # stratified: each resample keeps 4 values of each group, so its IQM lies between the groups'
    assert 0.1 <= lo and hi <= 1.0 and stratified_bootstrap_ci([np.ones(3)], reps=50) == (1.0, 1.0)
    assert without_seed("env=tiny seed=7 runs=2") == ("env=tiny runs=2", "7")
    assert without_seed("+seed=3 eval.seed=1") == ("eval.seed=1", "3")
