"""`vorl-eval +experiment=NAME` end to end on shrunken worlds, sweeps with `vorl-report`, and
one-line failures (unknown preset, an option a preset needs, a bad checkpoint)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_main import run_main
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from vorl_trl.cli import evaluate as cli
from vorl_trl.cli import report as report_cli
from vorl_trl.evaluation.components import ALLOCATORS, EXECUTORS
from vorl_trl.evaluation.experiment import check_experiment, expand
from vorl_trl.evaluation.tables import load_reference, paper_row

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "conf"
SMALL = ["runs=2", "experiment.scale=0.3", "env.max_steps=8", "progress=false"]
# The end-to-end runs keep every method, map and allocator but only the two extreme values of
# the long numeric axes (the test budget on 2 busy cores; the expansion test counts them all).
SELECT = {  # preset -> (override, settings it keeps)
    "table1": ('experiment.select=["D=8","D=64"]', 28),
    "allocator_scaling": ('experiment.select=["N=4","N=64"]', 8),
    "comm_robustness": ('experiment.select=["world=40x40/4, R=10, d=5","p=0","p=0.8"]', 6),
}
# Extra overrides of the end-to-end runs: MATS-LP's 250 expansion rounds per step are the cost
# of a benchmark, not of this plumbing test.
EXTRA = {"table1": ["experiment.params.mats_lp_expansions=4"]}
# preset -> (settings, files besides results.csv, a paper figure its table must show)
PRESETS = {
    "table1": (56, ["table.md", "table.tex", "table1.png"], "0.91 ± 0.07"),
    "table2": (4, ["table.md", "table.tex", "table2.png"], "0.69 ± 0.05"),
    "ablation_coupling": (4, ["table.md", "table.tex", "ablation_coupling.png"], None),
    "allocator_scaling": (20, ["table.md", "table.tex", "allocator_scaling.png"], "42.2"),
    "factory": (2, ["table.md", "table.tex", "factory_coverage.png"], None),
    "comm_robustness": (96, ["table.md", "table.tex", "comm_robustness.png"], None),
}


def _main(monkeypatch, capsys, *argv: str) -> tuple[int, str, str]:
    """Run `vorl-eval argv` in this process; (exit code, stdout, stderr)."""
    return run_main(monkeypatch, capsys, "vorl-eval", cli.main, *argv)


def _preset_settings(name: str):
    """The typed config of `+experiment=name` (a preset that does not compose fails the test)."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("eval", overrides=[f"+experiment={name}"])
    return OmegaConf.to_object(cfg)


def _missing_for(name: str) -> str | None:
    """An executor or allocator that preset `name` selects but that has no YAML or is not
    registered; None when every option it needs exists."""
    cfg = _preset_settings(name)
    registries = {"executor": EXECUTORS, "allocator": ALLOCATORS}
    wanted = {("executor", cfg.executor.name), ("allocator", cfg.allocator.name)}
    for spec in expand(cfg.experiment):
        for ov in spec.overrides:
            key, _, value = ov.partition("=")
            if key in registries:
                wanted.add((key, value))
    for group, option in sorted(wanted):
        if not (CONF / group / f"{option}.yaml").is_file() or option not in registries[group]:
            return f"{group}={option} is not available yet"
    return None


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_experiment__smoke_preset_writes_rows_tables_plots_and_configs(
    monkeypatch, capsys, tmp_path
):
    code, out, err = _main(monkeypatch, capsys, "+experiment=smoke", "runs=2", "env.max_steps=15",
                           "progress=false", f"hydra.run.dir={tmp_path}")  # fmt: skip
    assert code == 0, err
    rows = _rows(tmp_path / "results.csv")
    assert [(r["robots"], r["dynamic_obstacles"], r["runs"]) for r in rows] == [
        ("2", "2", "2"), ("3", "2", "2"), ("2", "6", "2"), ("3", "6", "2"),
    ]  # fmt: skip
    for name in ("table.md", "table.tex", "curves.png", "bars.png", "coverage.png", "experiment.json",
                 "metrics.json", "config.yaml", "version.txt"):  # fmt: skip
        assert (tmp_path / name).is_file(), name
    assert sorted(p.stem for p in (tmp_path / "configs").iterdir()) == sorted(
        r["setting"] for r in rows
    )
    assert "[4/4]" in out and "smoke: 4 settings" in out


@pytest.mark.parametrize("name", list(PRESETS))
def test_experiment__preset_expands_to_its_settings_and_finds_the_papers_rows(name):
    cfg = _preset_settings(name)
    assert _missing_for(name) is None
    check_experiment(cfg.experiment)
    specs = expand(cfg.experiment)
    assert len(specs) == PRESETS[name][0]
    if cfg.experiment.reference and name != "allocator_scaling":  # Fig. 4: two numbers only
        rows = load_reference(cfg.experiment.reference)
        assert all(paper_row(rows, s.paper) is not None for s in specs)


@pytest.mark.parametrize("name", list(PRESETS))
def test_experiment__preset_runs_end_to_end_on_small_worlds(monkeypatch, capsys, tmp_path, name):
    settings, files, paper = PRESETS[name]
    select, settings = SELECT.get(name, (None, settings))
    select = [select] if select else []
    code, out, err = _main(
        monkeypatch, capsys, f"+experiment={name}", *SMALL, *select, *EXTRA.get(name, []),
        f"hydra.run.dir={tmp_path}",
    )
    assert code == 0, err
    rows = _rows(tmp_path / "results.csv")
    assert len(rows) == settings and len({r["setting"] for r in rows}) == settings
    assert all(r["runs"] == "2" for r in rows)
    for f in files:
        assert (tmp_path / f).is_file(), f
    table = (tmp_path / "table.md").read_text()
    assert "Scaled worlds" in table
    if paper is not None:
        assert paper in table


def test_experiment__table1_baseline_alone(monkeypatch, capsys, tmp_path):
    """`experiment.select=[MATS-LP]` keeps the MATS-LP rows alone (8), and a run of them works
    (here one map's D=8 row with few expansion rounds)."""
    cfg = _preset_settings("table1")
    cfg.experiment.select = ["MATS-LP"]
    specs = expand(cfg.experiment)
    assert len(specs) == 8 and {s.labels["method"] for s in specs} == {"MATS-LP"}
    code, out, err = _main(monkeypatch, capsys, "+experiment=table1", *SMALL, *EXTRA["table1"],
                           'experiment.select=["MATS-LP","D=8"]', f"hydra.run.dir={tmp_path}")  # fmt: skip
    assert code == 0, err
    rows = _rows(tmp_path / "results.csv")
    assert len(rows) == 2 and all(r["setting"].endswith("_mats_lp") for r in rows)
    assert "0.85 ± 0.09" in (tmp_path / "table.md").read_text()  # the paper's 40x40 D=8 row


def test_experiment__plots_a_metric_no_run_has(monkeypatch, capsys, tmp_path):
    """EL is over successful runs: with none (3 steps cannot explore a 40x40 map) its panel has
    no finite point, and the log-scaled D axis must not stop the run after the tables."""
    code, out, err = _main(monkeypatch, capsys, "+experiment=table1", "runs=2", "env.max_steps=3",
                           'experiment.select=["VORL-A*","map=40x40, 4 robots"]', "progress=false",
                           f"hydra.run.dir={tmp_path}")  # fmt: skip
    assert code == 0, err
    rows = _rows(tmp_path / "results.csv")
    assert len(rows) == 4 and all(float(r["sr_mean"]) == 0.0 for r in rows)
    assert (tmp_path / "table1.png").is_file()


def test_experiment__unknown_preset_lists_the_valid_ones(monkeypatch, capsys):
    code, _, err = _main(monkeypatch, capsys, "+experiment=tabel1")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "experiment=tabel1 is not an option" in err and "table1" in err and "factory" in err


def test_experiment__a_missing_option_fails_at_start_up_naming_the_setting(
    monkeypatch, capsys, tmp_path
):
    code, _, err = _main(monkeypatch, capsys, "+experiment=allocator_scaling", *SMALL,
                         "experiment.params.baseline_executor=nosuch", f"hydra.run.dir={tmp_path}")  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("vorl-eval: error: allocator=greedy, N=4: ") and "is not an option" in err
    assert not (tmp_path / "results.csv").exists() and not (tmp_path / "episodes").exists()


def test_experiment__select_of_an_unknown_level_fails_listing_the_levels(monkeypatch, capsys):
    code, _, err = _main(monkeypatch, capsys, "+experiment=smoke", "experiment.select=[9]")
    assert code == 2 and "'9' is no level" in err and "D: 2, 6" in err


@pytest.mark.parametrize("content", [None, b"not a checkpoint"])
def test_evaluate__missing_or_corrupt_checkpoint_names_the_file(
    monkeypatch, capsys, tmp_path, content
):
    ckpt = tmp_path / "policy.pt"
    if content is not None:
        ckpt.write_bytes(content)
    code, _, err = _main(monkeypatch, capsys, "env=tiny", "runs=1", "executor=rl",
                         f"executor.checkpoint={ckpt}", f"hydra.run.dir={tmp_path / 'run'}")  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("vorl-eval: error: executor=rl: ") and str(ckpt) in err
    assert ("no such file" in err) == (content is None)


SWEEP = ["env=tiny", "runs=2", "env.max_steps=15", "progress=false", "executor=random", "allocator=nearest",
         "env.dynamic_obstacles=1,3"]


def _check_summary(sweep: Path, capsys, monkeypatch) -> None:
    (sweep / "2" / ".hydra").mkdir(parents=True)  # a job that wrote nothing (yet)
    monkeypatch.setattr(sys, "argv", ["vorl-report", str(sweep)])
    report_cli.main()
    assert "3 jobs: 2 ok, 0 damaged, 1 missing, 0 not started; 2 result rows" in capsys.readouterr().out
    rows = _rows(sweep / "summary.csv")
    assert [(r["job"], r["status"], r["dynamic_obstacles"]) for r in rows] == [
        ("0", "ok", "1"), ("1", "ok", "3"), ("2", "missing", ""),
    ]  # fmt: skip
    assert rows[0]["overrides"].startswith("env=tiny runs=2 env.max_steps=15")
    assert rows[1]["overrides"].endswith("env.dynamic_obstacles=3")
    md = (sweep / "summary.md").read_text()
    assert "| 1 | " in md and "s12_n2_d3_nearest_random" in md and "(missing" in md


def test_sweep__two_jobs_summarised_by_vorl_report(monkeypatch, capsys, tmp_path):
    sweep = tmp_path / "sweep"
    code, _, err = _main(monkeypatch, capsys, "-m", *SWEEP, f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    _check_summary(sweep, capsys, monkeypatch)


@pytest.mark.slow
def test_sweep__joblib_launcher_runs_the_jobs_in_parallel(monkeypatch, capsys, tmp_path):
    sweep = tmp_path / "sweep"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "vorl_trl.cli.evaluate", "-m", "hydra/launcher=joblib",
           "hydra.launcher.n_jobs=2", *SWEEP, f"hydra.sweep.dir={sweep}"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Joblib.Parallel" in proc.stdout + proc.stderr
    _check_summary(sweep, capsys, monkeypatch)


def test_report__an_empty_dir_fails_with_one_line(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        report_cli.main([str(tmp_path)])
    assert exc.value.code == 2 and "holds no job" in capsys.readouterr().err


@pytest.mark.parametrize(
    "user",
    [
        ["+experiment=smoke", "env.robots=5", "runs=3"],  # a command-line value beats the level's
        ["+experiment=ablation_coupling", "allocator=greedy", "env.p_occ=0.2"],  # and a group
    ],
)
def test_compose_settings__shared_compositions_equal_full_ones(user, monkeypatch):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        exp = OmegaConf.to_object(compose("eval", overrides=user)).experiment
        _, cfgs, texts = cli.compose_settings(exp, user)
        monkeypatch.setattr(cli, "_apply_values_fn", lambda: None)
        _, full_cfgs, full_texts = cli.compose_settings(exp, user)
    assert cfgs == full_cfgs and texts == full_texts
    assert cfgs[-1].runs == 3 if "runs=3" in user else cfgs[-1].allocator.name == "greedy"
    if "env.robots=5" in user:
        assert {c.env.robots for c in cfgs} == {5}
