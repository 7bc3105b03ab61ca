"""A resume cannot mix runs: the whole saved config is compared with the new one (what may change
is listed per command; anything else is refused with one line naming the fields, unless
`resume_allow=[...]` asks for it, which the run's history.jsonl records), and a refused resume
leaves every file of the run dir as it was (config.yaml, .hydra/, results, the lock's pid)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from cli_main import run_main

from vorl_trl.cli import evaluate as eval_cli
from vorl_trl.cli import train as train_cli
from vorl_trl.errors import ConfigError
from vorl_trl.resume import HISTORY, check_allow, config_changes, resume_changes

TINY = ["env=tiny", "runs=2", "progress=false", "env.max_steps=10"]
TRAIN = ["env.size=16", "env.robots=4", "env.dynamic_obstacles=2", "collector.frames_per_batch=1024",
         "collector.num_envs=4", "eval.num_envs=1", "eval.max_steps=8", "logger.progress_bar=false",
         "logger.tensorboard=false"]  # fmt: skip


def _snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def _eval(monkeypatch, capsys, *argv: str) -> tuple[int, str, str]:
    return run_main(monkeypatch, capsys, "vorl-eval", eval_cli.main, *argv)


def _train(monkeypatch, capsys, *argv: str) -> tuple[int, str, str]:
    return run_main(monkeypatch, capsys, "vorl-train", train_cli.main, *argv)


@pytest.fixture(scope="module")
def eval_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("eval") / "run"
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr("sys.argv", ["vorl-eval", *TINY, f"hydra.run.dir={run}"])
        with pytest.raises(SystemExit) as exc:
            eval_cli.main()
            raise SystemExit(0)
        assert exc.value.code in (0, None)
    finally:
        mp.undo()
    return run


@pytest.fixture(scope="module")
def train_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("train") / "run"
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(
            "sys.argv",
            ["vorl-train", *TRAIN, "collector.total_frames=1024", f"hydra.run.dir={run}"],
        )
        with pytest.raises(SystemExit) as exc:
            train_cli.main()
            raise SystemExit(0)
        assert exc.value.code in (0, None)
    finally:
        mp.undo()
    return run


def _copy(run: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "run"
    shutil.copytree(run, dest)
    return dest


EVAL_REFUSED = [
    (["seed=777"], "seed (10000 -> 777)"),
    (["env.size=14"], "env.size (12 -> 14)"),
    (["env.robots=3"], "env.robots (2 -> 3)"),
    (["env.max_steps=12"], "env.max_steps (10 -> 12)"),
    (["executor=random"], "executor"),
    (["allocator=nearest"], "allocator"),
    (["world_offset=2"], "world_offset (0 -> 2)"),
    (["record=1"], "record (0 -> 1)"),
    (["seed=777", "env.robots=3"], "env.robots (2 -> 3), seed (10000 -> 777)"),
    (["resume_allow=[nofield]"], "resume_allow: 'nofield' names no field"),
]


@pytest.mark.parametrize("change, words", EVAL_REFUSED, ids=[" ".join(c[0]) for c in EVAL_REFUSED])
def test_faults_resume__eval_with_another_config_is_refused_and_the_dir_untouched(
    change, words, eval_run, tmp_path, monkeypatch, capsys
):
    run = _copy(eval_run, tmp_path)
    before = _snapshot(run)
    base = [t for t in TINY if t.split("=")[0] not in {c.split("=")[0] for c in change}]
    code, _, err = _eval(monkeypatch, capsys, *base, *change, f"resume={run}")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("vorl-eval: error: resume") and words in err, err
    assert _snapshot(run) == before  # config.yaml, .hydra/, results, history, the lock's pid


def test_faults_resume__eval_may_change_progress_and_records_the_sitting(
    eval_run, tmp_path, monkeypatch, capsys
):
    run = _copy(eval_run, tmp_path)
    results = (run / "results.csv").read_text()
    code, out, err = _eval(
        monkeypatch, capsys, *TINY[:-2], "progress=true", "env.max_steps=10", f"resume={run}"
    )
    assert code == 0, err
    assert (run / "results.csv").read_text().split("\n")[1].split(",")[:8] == results.split("\n")[
        1
    ].split(",")[:8]
    history = [json.loads(line) for line in (run / HISTORY).read_text().splitlines()]
    assert len(history) == 2 and history[1]["resumed_from"] == str(run)
    assert history[1]["changed"]["progress"] == [False, True]


def test_faults_resume__eval_resume_allow_runs_the_changed_setting_again(
    eval_run, tmp_path, monkeypatch, capsys
):
    run = _copy(eval_run, tmp_path)
    code, _, err = _eval(
        monkeypatch, capsys, *TINY, "seed=10001", "resume_allow=[seed]", f"resume={run}"
    )
    assert code == 0, err
    assert "seed: 10001" in (run / "config.yaml").read_text()
    entry = next(iter(json.loads((run / "metrics.json").read_text())["settings"].values()))
    assert entry["seed"] == 10001  # run again with the new seed, not the earlier row relabelled
    last = json.loads((run / HISTORY).read_text().splitlines()[-1])
    assert last["changed"]["seed"] == [10000, 10001] and last["allowed_explicitly"] == ["seed"]


@pytest.mark.parametrize("damage, words", [
    (lambda run: (run / "config.yaml").write_text("seed: [unclosed\n"), "config.yaml cannot be read"),
    (lambda run: (run / "config.yaml").write_text("- a list\n"), "config.yaml holds no config"),
    (lambda run: (run / "config.yaml").unlink(), "config.yaml is missing"),
    (lambda run: next((run / "settings").glob("*.json")).write_text("{"), "cannot be read"),
])  # fmt: skip
def test_faults_resume__eval_into_a_damaged_run_dir_is_one_line_and_writes_nothing(
    damage, words, eval_run, tmp_path, monkeypatch, capsys
):
    run = _copy(eval_run, tmp_path)
    damage(run)
    before = _snapshot(run)
    code, _, err = _eval(monkeypatch, capsys, *TINY, f"resume={run}")
    assert code == 2 and len(err.strip().splitlines()) == 1 and words in err, err
    assert _snapshot(run) == before


TRAIN_REFUSED = [
    (["env.size=18"], "env.size (16 -> 18)"),
    (["env.robots=2"], "env.robots (4 -> 2)"),
    (["ppo.lr=0.001"], "ppo.lr (0.0001 -> 0.001)"),
    (["ppo.epochs=3"], "ppo.epochs (2 -> 3)"),
    (["seed=7"], "seed (0 -> 7)"),
    (["env.dynamic_obstacles=4"], "env.dynamic_obstacles (2 -> 4)"),
    (["collector.num_envs=2"], "collector.num_envs (4 -> 2)"),
    (["shaping.progress=0.1"], "shaping.progress (0.05 -> 0.1)"),
    (["resume_allow=[ppo.lrr]"], "resume_allow: 'ppo.lrr' names no field"),
    (["ppo.lr=0.001", "resume_allow=[ppo.epochs]"], "ppo.lr (0.0001 -> 0.001)"),
]


@pytest.mark.parametrize(
    "change, words", TRAIN_REFUSED, ids=[" ".join(c[0]) for c in TRAIN_REFUSED]
)
def test_faults_resume__train_with_another_config_is_refused_and_the_dir_untouched(
    change, words, train_run, tmp_path, monkeypatch, capsys
):
    run = _copy(train_run, tmp_path)
    before = _snapshot(run)
    keys = {c.split("=")[0] for c in change}
    base = [t for t in TRAIN if t.split("=")[0] not in keys]
    code, _, err = _train(
        monkeypatch, capsys, *base, *change, "collector.total_frames=2048", f"resume={run}"
    )
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert words in err, err
    assert _snapshot(run) == before


def test_faults_resume__train_may_run_longer_and_resume_allow_records_the_change(
    train_run, tmp_path, monkeypatch, capsys
):
    run = _copy(train_run, tmp_path)
    code, _, err = _train(monkeypatch, capsys, *TRAIN, "ppo.lr=0.0002", "resume_allow=[ppo.lr]",
                          "collector.total_frames=2048", f"resume={run}")  # fmt: skip
    assert code == 0, err
    ckpt = torch.load(run / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["frames"] == 2048 and ckpt["config"]["ppo"]["lr"] == 0.0002
    last = json.loads((run / HISTORY).read_text().splitlines()[-1])
    assert last["changed"]["ppo.lr"] == [0.0001, 0.0002]
    assert last["changed"]["collector.total_frames"] == [1024, 2048]
    assert last["allowed_explicitly"] == ["ppo.lr"]


def test_faults_resume__a_checkpoint_without_its_config_is_refused(
    train_run, tmp_path, monkeypatch, capsys
):
    from vorl_trl.integrity import save_atomic

    run = _copy(train_run, tmp_path)
    ckpt = torch.load(run / "checkpoints" / "last.pt", weights_only=True)
    ckpt.pop("digest")
    save_atomic({**ckpt, "config": {}}, run / "checkpoints" / "last.pt")
    before = _snapshot(run)
    code, _, err = _train(
        monkeypatch, capsys, *TRAIN, "collector.total_frames=2048", f"resume={run}"
    )
    assert code == 2 and "holds no config" in err and _snapshot(run) == before


# ------------------------------------------------------------------ the comparison itself
def test_faults_resume__config_changes_compares_leaves_subtrees_and_ignores_new_fields():
    saved = {"a": 1, "allocator": None, "env": {"size": 16, "map": None}, "old": 3, "xs": [1, 2]}
    new = {"a": 1, "allocator": {"name": "coupled", "beta": 1.0}, "env": {"size": 16, "map": None,
           "added": 5}, "xs": [1, 2]}  # fmt: skip
    changes = config_changes(saved, new)
    assert list(changes) == ["allocator"]  # env.added is newer than the run, old was removed
    assert config_changes({"x": float("nan")}, {"x": float("nan")}) == {}
    assert config_changes({"xs": [1, 2]}, {"xs": [2, 1]}) == {"xs": ([1, 2], [2, 1])}
    assert config_changes({"t": (1, 2)}, {"t": [1, 2]}) == {}  # a tuple saved as a list


def test_faults_resume__resume_changes_allows_the_listed_fields_and_their_subtrees():
    saved = {"logger": {"a": 1, "b": 2}, "ppo": {"lr": 1e-4}, "total": 5}
    new = {"logger": {"a": 3, "b": 4}, "ppo": {"lr": 2e-4}, "total": 9}
    assert set(resume_changes("R", saved, new, ("logger", "total"), ["ppo.lr"])) == {
        "logger.a", "logger.b", "ppo.lr", "total"}  # fmt: skip
    with pytest.raises(ConfigError, match=r"ppo.lr \(0.0001 -> 0.0002\).*resume_allow=\[ppo.lr\]"):
        resume_changes("R", saved, new, ("logger", "total"), [])
    with pytest.raises(ConfigError, match="and 2 more"):
        resume_changes(
            "R", {f"k{i}": i for i in range(6)}, {f"k{i}": -i - 1 for i in range(6)}, (), []
        )
    with pytest.raises(ConfigError, match="lo' names no field"):
        check_allow(["lo"], {"logger": {"a": 1}}, "R")  # a prefix of a word is no field
    check_allow(["logger"], {"logger": {"a": 1}}, "R")
