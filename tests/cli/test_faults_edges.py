"""Edges and interrupts: maps with nothing to explore or blank rows, `vorl-animate` frame rates
and cell sizes it cannot use (and no temporary file left), SIGTERM / Ctrl-C in the commands (one
line, exit 143 / 130, what was kept said), stale temporary files cleaned, and the rough edges:
too little data for the gate, `AUC nan` explained, split runs numbering their episodes on."""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_main import run_main

from vorl_trl.cli import animate as animate_cli
from vorl_trl.cli import evaluate as eval_cli
from vorl_trl.cli import report as report_cli
from vorl_trl.cli import rundir
from vorl_trl.cli.signals import Interrupted, interrupted_by
from vorl_trl.integrity import remove_stale_temps, save_atomic

TINY = ["env=tiny", "runs=2", "progress=false"]


def _eval(monkeypatch, capsys, *argv: str) -> tuple[int, str, str]:
    return run_main(monkeypatch, capsys, "vorl-eval", eval_cli.main, *argv)


def _map(tmp: Path, rows: list[str], name: str = "m.map") -> Path:
    path = tmp / name
    path.write_text(
        f"type octile\nheight {len(rows)}\nwidth {len(rows[0])}\nmap\n" + "\n".join(rows) + "\n"
    )
    return path


MAPS = [
    (["@@@@", "@.@@", "@@@@"], ["env.robots=1", "env.dynamic_obstacles=0"], "1 free cells hold"),
    ([".@@@", "@@@@", "@@@."], ["env.robots=1", "env.dynamic_obstacles=0"], "1 free cells hold"),
    (
        ["...@", "@@@@", "@@@@"],
        ["env.robots=1", "env.dynamic_obstacles=0"],
        "no frontier to explore",
    ),
    (
        ["....", "....", "...."],
        ["env.robots=2", "env.dynamic_obstacles=0"],
        "no frontier to explore",
    ),
    (["....", "....", "...."], ["env.robots=8", "env.dynamic_obstacles=4"], "12 free cells hold"),
    (["    ", "    ", "    "], [], "row 0 is blank (only whitespace)"),
    (["....", "    ", "...."], [], "row 1 is blank (only whitespace)"),
    (["....", "", "...."], [], "row 1 is blank (empty)"),
]


@pytest.mark.parametrize("rows, extra, words", MAPS, ids=[f"{'/'.join(m[0])}" for m in MAPS])
def test_faults_edges__a_map_with_nothing_to_explore_or_blank_rows_is_one_line(
    rows, extra, words, tmp_path, monkeypatch, capsys
):
    run = tmp_path / "run"
    code, _, err = _eval(monkeypatch, capsys, *TINY, *extra, f"env.map={_map(tmp_path, rows)}",
                         f"hydra.run.dir={run}")  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1 and words in err, err
    assert not run.exists()


def test_faults_edges__worlds_with_no_frontier_at_reset_are_refused_not_scored(
    tmp_path, monkeypatch
):
    """Where the starts decide (several robots see a small map whole), the run says so instead
    of a perfect SR 1.00 at EL 0."""
    from vorl_trl.errors import ConfigError
    from vorl_trl.evaluation import runner
    from vorl_trl.evaluation.config import EvalConfig

    cfg = EvalConfig(runs=2, progress=False)
    cfg.env.size, cfg.env.robots, cfg.env.dynamic_obstacles, cfg.env.sense_radius = 8, 4, 0, 3
    cfg.env.p_occ, cfg.env.start = 0.0, "uniform"
    cfg.validate()
    monkeypatch.setattr(runner.World, "done", property(lambda self: torch.ones(self.B, dtype=torch.bool),
                                                       lambda self, v: None), raising=False)  # fmt: skip
    with pytest.raises(ConfigError, match="no frontier at reset"):
        runner.prepare(cfg)


# ------------------------------------------------------------------ vorl-animate
@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    run = tmp_path_factory.mktemp("anim") / "run"
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(
            sys, "argv", ["vorl-eval", *TINY, "record=1", "env.max_steps=4", f"hydra.run.dir={run}"]
        )
        try:
            eval_cli.main()
        except SystemExit as exc:
            assert not exc.code
    finally:
        mp.undo()
    return next(run.rglob("episode_0.npz"))


@pytest.mark.parametrize("args, words", [
    (["--fps", "nan"], "--fps nan"), (["--fps", "inf"], "--fps inf"), (["--fps", "0"], "--fps 0"),
    (["--fps", "-3"], "--fps -3"), (["--fps", "1000"], "--fps 1000"), (["--fps", "0.001"], "--fps 0.001"),
    (["--cell", "0"], "--cell 0"), (["--cell", "100000"], "--cell 100000"),
    (["--cell", "30"], "px frames"), (["-o", "{dir}"], "is a directory"),
])  # fmt: skip
def test_faults_edges__animate_refuses_what_a_gif_cannot_show_and_writes_nothing(
    args, words, episode, tmp_path, monkeypatch, capsys
):
    monkeypatch.setattr("vorl_trl.env.render.MAX_FRAME_SIDE", 500)  # a 12x12 world at 30 px: 750
    args = [a.format(dir=tmp_path) for a in args]
    out = [] if "-o" in args else ["-o", str(tmp_path / "x.gif")]
    code, _, err = run_main(monkeypatch, capsys, "vorl-animate",
                            lambda: animate_cli.main([str(episode), *args, *out]))  # fmt: skip
    assert code == 2 and words in err.strip().splitlines()[-1] and "Traceback" not in err, err
    assert not list(tmp_path.iterdir())  # no GIF, no temporary file


def test_faults_edges__an_interrupted_gif_write_leaves_no_temporary_file(
    episode, tmp_path, monkeypatch, capsys
):
    from PIL import Image

    def interrupted(self, path, *a, **k):
        Path(path).write_bytes(b"GIF89a half")
        raise KeyboardInterrupt

    monkeypatch.setattr(Image.Image, "save", interrupted)
    code, _, err = run_main(monkeypatch, capsys, "vorl-animate",
                            lambda: animate_cli.main([str(episode), "-o", str(tmp_path / "a.gif")]))  # fmt: skip
    assert code == 130 and err.strip() == "vorl-animate: interrupted (SIGINT); nothing written", err
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ interrupts
def _signal_during(monkeypatch, module, name: str, sig: int, after: int = 0) -> None:
    real, calls = getattr(module, name), []

    def wrapper(*args, **kwargs):
        calls.append(1)
        if len(calls) > after:
            os.kill(os.getpid(), sig)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapper)


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_faults_edges__eval_interrupted_before_a_result_says_nothing_written(
    sig, code, tmp_path, monkeypatch, capsys
):
    from vorl_trl.evaluation import experiment

    _signal_during(monkeypatch, experiment, "run_setting", sig)
    got, _, err = _eval(monkeypatch, capsys, *TINY, f"hydra.run.dir={tmp_path / 'run'}")
    name = signal.Signals(sig).name
    assert got == code and err.strip().splitlines() == [
        f"vorl-eval: interrupted ({name}); nothing written"
    ], err
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers given back


def test_faults_edges__a_preset_interrupted_keeps_its_settings_and_resume_continues(
    tmp_path, monkeypatch, capsys
):
    from vorl_trl.evaluation import experiment

    run = tmp_path / "run"
    argv = ["+experiment=smoke", "runs=2", "env.max_steps=8", "progress=false"]
    with monkeypatch.context() as m:
        _signal_during(m, experiment, "run_setting", signal.SIGTERM, after=1)
        code, _, err = _eval(m, capsys, *argv, f"hydra.run.dir={run}")
    assert code == 143, err
    assert err.strip().splitlines()[-1] == (f"vorl-eval: interrupted (SIGTERM); partial results kept in "
                                            f"{run / 'settings'} (1 settings done; resume={run} continues)")  # fmt: skip
    assert not list(run.rglob("*.tmp"))
    code, out, err = _eval(monkeypatch, capsys, *argv, f"resume={run}")
    assert code == 0 and out.count("(kept from the earlier run)") == 1, err


def test_faults_edges__a_signal_inside_a_kernel_is_still_an_interrupt():
    try:
        try:
            raise Interrupted(signal.SIGTERM)
        except Interrupted as err:
            raise SystemError("CPUDispatcher(...) returned a result with an exception set") from err
    except SystemError as err:
        assert interrupted_by(err) == signal.SIGTERM
    assert interrupted_by(KeyboardInterrupt()) == signal.SIGINT
    assert interrupted_by(ValueError("x")) is None


def test_faults_edges__ctrl_c_while_checking_the_config_is_one_line(tmp_path, monkeypatch, capsys):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(eval_cli, "precheck", interrupted)
    code, _, err = _eval(monkeypatch, capsys, *TINY, f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 130 and err.strip() == "vorl-eval: interrupted (SIGINT); nothing written"
    assert not (tmp_path / "run").exists()


def test_faults_edges__report_interrupted_is_one_line(tmp_path, monkeypatch, capsys):
    from vorl_trl.evaluation import report

    (tmp_path / "job" / ".hydra").mkdir(parents=True)
    _signal_during(monkeypatch, report, "collect", signal.SIGTERM)
    code, _, err = run_main(
        monkeypatch, capsys, "vorl-report", lambda: report_cli.main([str(tmp_path)])
    )
    assert code == 143 and err.strip() == "vorl-report: interrupted (SIGTERM); nothing written"
    assert not (tmp_path / "summary.csv").exists()


def test_faults_edges__stale_temporary_files_are_cleaned(tmp_path):
    target = tmp_path / "checkpoints" / "last.pt"
    target.parent.mkdir()
    dead = target.with_name(f".last.pt.{2**22 + 12345}.tmp")  # no such process
    live = target.with_name(f".last.pt.{os.getppid()}.tmp")  # a process that runs: kept
    dead.write_bytes(b"half")
    live.write_bytes(b"busy")
    save_atomic({"x": torch.zeros(2)}, target)
    assert not dead.exists() and live.exists() and target.is_file()
    assert remove_stale_temps(target) == []
    # a claimed run dir: the atomic writers' *.tmp of a killed run are removed
    run = tmp_path / "run"
    (run / "settings").mkdir(parents=True)
    for name in ("metrics.json.tmp", "settings/s.json.tmp", "results.csv.tmp"):
        (run / name).write_text("half")
    rundir.claim(run)
    rundir.release()
    assert not list(run.rglob("*.tmp"))


# ------------------------------------------------------------------ rough edges
def test_faults_edges__split_runs_number_their_episodes_on(tmp_path, monkeypatch, capsys):
    argv = [
        "env=tiny",
        "progress=false",
        "env.max_steps=12",
        "executor=random",
        "allocator=nearest",
    ]
    assert _eval(monkeypatch, capsys, *argv, "runs=4", f"hydra.run.dir={tmp_path / 'all'}")[0] == 0
    assert (
        _eval(
            monkeypatch,
            capsys,
            *argv,
            "runs=2",
            "world_offset=2",
            f"hydra.run.dir={tmp_path / 'b'}",
        )[0]
        == 0
    )

    def episodes(run):
        entry = next(iter(json.loads((run / "metrics.json").read_text())["settings"].values()))
        return [{k: v for k, v in e.items() if "wall" not in k} for e in entry["episodes"]]

    whole, part = episodes(tmp_path / "all"), episodes(tmp_path / "b")
    assert [e["episode"] for e in part] == [2, 3]
    assert part == whole[2:]


def test_faults_edges__too_little_data_for_the_gate_is_one_line(tmp_path, monkeypatch, capsys):
    from vorl_trl.cli import pretrain_gate as gate_cli
    from vorl_trl.training import gate_pretrain

    monkeypatch.setattr(gate_pretrain, "collect_pairs",
                        lambda *a, **k: (torch.zeros(3, 8), torch.ones(3)))  # fmt: skip
    code, _, err = run_main(monkeypatch, capsys, "vorl-pretrain-gate", gate_cli.main, "env=tiny",
                            "reactive=random", "worlds=1", "batches=1", f"hydra.run.dir={tmp_path}")  # fmt: skip
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "Traceback" not in err, err
    assert "3 pairs, all of one class: too little data" in lines[0] and "worlds=" in lines[0]
    assert not (tmp_path / "gate_warm.pt").exists()


def test_faults_edges__auc_nan_comes_with_a_hint():
    from vorl_trl.cli.probe import auc_hint

    nan = {"auc": {"paper": float("nan"), "vorl": 0.7}, "decided": 3, "planner_better": 1.0}
    hint = auc_hint(nan)
    assert hint.startswith("note: AUC nan: 3 decided states") and "worlds=" in hint
    assert auc_hint({"auc": {"paper": 0.6}, "decided": 90, "planner_better": 0.4}) is None
    assert np.isnan(nan["auc"]["paper"])
