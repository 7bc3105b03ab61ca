"""Results of record: a tiny real preset run published into a results dir (files, manifest),
the docs pages generated from it (deterministic, `--check` catching a hand-edited cell), and
the repository's own results/ and docs/results/ in agreement."""

from __future__ import annotations

import csv
import json
import math
import re
import shlex
import shutil
import sys
from pathlib import Path

import pytest

from vorl_trl.cli import evaluate as eval_cli
from vorl_trl.cli import results as results_cli
from vorl_trl.evaluation import publish as pub
from vorl_trl.evaluation.aggregate import summarize
from vorl_trl.evaluation.provenance import PACKAGE_DIR, sha256_of, write_environment
from vorl_trl.evaluation.tables import RunSetting, load_run, markdown
from vorl_trl.integrity import load_verified, watch_loads

REPO = Path(__file__).resolve().parents[2]
# 1 map x 3 methods x 2 D on 12x12 worlds, 3 runs each: the hybrid and its two branches
SELECT = 'experiment.select=["map=40x40, 4 robots","VORL-A*","VORL-RL","VORL-EXPLORE","D=8","D=64"]'
PLOT = "experiment.plots=[{name:table1,kind:bars,metrics:[sr],series:method,band:std}]"  # cheap
TINY = ["+experiment=table1", "runs=3", "experiment.scale=0.3", "env.max_steps=12", SELECT, PLOT,
        "progress=false"]  # fmt: skip
README = "# x\n\nintro\n\n<!-- results:headline -->\nold text\n<!-- /results:headline -->\n\nend\n"


def _cli(main, *argv: str) -> int:
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sys, "argv", ["prog", *argv])
        try:
            main()
        except SystemExit as exc:
            return int(exc.code or 0)
    return 0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    assert _cli(eval_cli.main, *TINY, f"hydra.run.dir={out}") == 0
    return out


@pytest.fixture(scope="module")
def published(run_dir, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("results")
    pub.publish(run_dir, root, partial=True)
    return root


def _docs(tmp_path: Path, root: Path) -> pub.Docs:
    readme = tmp_path / "README.md"
    if not readme.exists():
        readme.write_text(README)
    return pub.render_docs(root, tmp_path / "docs" / "results", readme)


def _strings(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _strings(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _strings(v)
    elif isinstance(obj, str):
        yield obj


def test_publish__writes_the_runs_files_and_its_manifest(run_dir, published):
    d = published / "table1"
    assert sorted(p.name for p in d.iterdir()) == sorted(
        ["results.csv", "experiment.json", "summary.json", "episodes.csv", "manifest.json"]
    )
    assert (d / "results.csv").read_bytes() == (run_dir / "results.csv").read_bytes()
    m = json.loads((d / "manifest.json").read_text())
    assert m["command"] == shlex.join(["vorl-eval", *TINY[:-1]])  # no progress=, hydra.run.dir=
    assert m["complete"] is False and m["settings"] == 6 and m["scale"] == 0.3
    assert (m["runs"], m["seed"], m["world_offset"], m["worlds"]) == (3, 10000, 0, [0, 2])
    assert m["environment_recorded"] == "run" and m["invocations"] == 1
    assert m["git"] is None or (re.fullmatch(r"[0-9a-f]{40}", m["git"]["commit"])
                                and isinstance(m["git"]["dirty"], bool))  # fmt: skip
    for package in ("torch", "torchrl", "tensordict", "numba", "numpy"):
        assert m["packages"][package], package
    assert m["machine"]["cpu"] and m["machine"]["cores"] >= 1
    assert m["started"] <= m["finished"] and m["wall_s"] >= 0
    # the hybrid and VORL-RL load the shipped policy, the hybrid its warm gate; VORL-A* nothing
    assets = {a["file"]: a for a in m["assets"]}
    assert set(assets) == {"vorl_trl/assets/rl_policy.pt", "vorl_trl/assets/gate_warm_vorl.pt"}
    assert assets["vorl_trl/assets/rl_policy.pt"]["settings"] == 4
    assert assets["vorl_trl/assets/gate_warm_vorl.pt"]["settings"] == 2
    for file, a in assets.items():
        assert a["sha256"] == sha256_of(PACKAGE_DIR.parent / file)
    assert m["files"] == {f: sha256_of(d / f) for f in pub.DATA_FILES if (d / f).is_file()}
    paths = [s for s in _strings(m) if s.startswith(("/", "~")) or str(run_dir) in s]
    assert not paths, paths  # no machine paths


def test_publish__summary_and_episodes_are_the_runs_figures(run_dir, published):
    d = published / "table1"
    metrics = json.loads((run_dir / "metrics.json").read_text())["settings"]
    summary = json.loads((d / "summary.json").read_text())["settings"]
    assert list(summary) == [
        s["setting"] for s in json.loads((d / "experiment.json").read_text())["settings"]
    ]
    for name, entry in summary.items():
        for metric, stats in entry["aggregate"].items():
            for key, value in stats.items():
                want = metrics[name]["aggregate"][metric][key]
                if want is None:
                    assert value is None
                else:
                    assert math.isclose(value, want, rel_tol=1e-9, abs_tol=1e-12), (name, metric)
    with open(d / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 * 3
    for r in rows:
        e = metrics[r["setting"]]["episodes"][int(r["world"])]
        assert int(r["success"]) == int(e["success"])
        assert (r["el"] or None) == (None if e["t_star"] is None else str(e["t_star"]))


def test_publish__refuses_a_scaled_run_unless_partial_and_a_dir_that_is_no_experiment(
    run_dir, tmp_path
):
    with pytest.raises(ValueError, match="scaled or selected"):
        pub.publish(run_dir, tmp_path / "r")
    with pytest.raises(ValueError, match="not of 'table2'"):
        pub.publish(run_dir, tmp_path / "r", preset="table2", partial=True)
    with pytest.raises(ValueError, match="no experiment.json"):
        pub.publish(tmp_path, tmp_path / "r")
    assert not (tmp_path / "r" / "table1").exists()


def test_publish__a_run_without_asset_records_gets_them_by_composing_its_command(
    run_dir, published, tmp_path
):
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    exp = json.loads((old / "experiment.json").read_text())
    for s in exp["settings"]:
        del s["assets"]
    (old / "experiment.json").write_text(json.dumps(exp))
    assert (
        _cli(results_cli.main, "publish", str(old), "--partial", "--results", str(tmp_path / "r"))
        == 0
    )
    m = json.loads((tmp_path / "r" / "table1" / "manifest.json").read_text())
    want = json.loads((published / "table1" / "manifest.json").read_text())
    assert m["assets_recorded"] == "publish" and m["assets"] == want["assets"]


def test_docs__pages_show_the_runs_table_paired_differences_and_command(
    run_dir, published, tmp_path
):
    docs = _docs(tmp_path, published)
    page = docs.pages[tmp_path / "docs" / "results" / "table1.md"]
    exp, settings = load_run(run_dir)
    table = markdown(exp, settings).split("\n", 2)[2].splitlines()
    assert all(line in page.splitlines() for line in table if line.startswith("|"))
    assert "vorl-eval +experiment=table1 runs=3" in page
    assert "https://github.com/vorl-trl/vorl-trl/blob/main/results/table1/manifest.json" in page
    assert "![" in page and "(table1.png)" in page
    assert set(docs.plots) == {tmp_path / "docs" / "results" / "table1.png"}
    # the paired row of D = 64: VORL-EXPLORE's success minus VORL-A*'s, world by world
    by = {(s.labels["method"], s.labels["D"]): s for s in settings}
    diff = summarize([float(a["success"]) - float(b["success"]) for a, b in
                      zip(by["VORL-EXPLORE", "64"].episodes, by["VORL-A*", "64"].episodes, strict=True)])  # fmt: skip
    row = next(ln for ln in page.splitlines() if ln.startswith("| 40x40, 4 robots | 64 |"))
    assert row.split(" | ")[3] == pub.diff_cell(diff)
    for preset in ("table2", "factory", "comm_robustness"):  # nothing published: "not yet run"
        other = docs.pages[tmp_path / "docs" / "results" / f"{preset}.md"]
        assert "Not yet run" in other and f"vorl-eval +experiment={preset}" in other


def _setting(method: str, successes: list[int], D: str = "8") -> RunSetting:
    episodes = [{"world": w, "success": bool(x)} for w, x in enumerate(successes)]
    return RunSetting(f"{method}_{D}", {"method": method, "D": D}, {}, {}, {}, {}, episodes)


def test_paired_markdown__target_minus_each_other_method_and_the_better_branch():
    exp = {"axes": {"method": ["VORL-A*", "VORL-RL", "VORL-EXPLORE"], "D": ["8"]}}
    settings = [_setting("VORL-A*", [0, 1, 0, 0]), _setting("VORL-RL", [1, 1, 0, 1]),
                _setting("VORL-EXPLORE", [1, 1, 1, 0])]  # fmt: skip
    table = pub.paired_markdown(exp, settings, pub.PAIRED["table1"])
    row = table.splitlines()[2].split(" | ")
    # vs A*: +1, 0, +1, 0 -> +0.50; vs RL (the better branch, SR 0.75): 0, 0, +1, -1 -> 0.00
    assert row[0] == "| 8" and row[1].startswith("0.75 ± ")
    assert row[2].startswith("+0.50 [") and row[3].startswith("+0.00 [")
    assert row[4].startswith("+0.00 [") and row[4].endswith("(VORL-RL) |")
    assert pub.paired_diffs(settings[2], settings[0]) == [1.0, 0.0, 1.0, 0.0]


def test_docs__headline_block_replaces_the_readme_markers_only(published, tmp_path):
    docs = _docs(tmp_path, published)
    text = docs.readme_text
    assert text.startswith("# x\n\nintro\n\n<!-- results:headline -->\n") and text.endswith(
        "<!-- /results:headline -->\n\nend\n"
    )
    assert "old text" not in text
    exp, settings, _ = pub.load_published(published / "table1")
    hybrid = [e for s in settings if s.labels["method"] == "VORL-EXPLORE" for e in s.episodes]
    sr = summarize([float(e["success"]) for e in hybrid])
    assert f"| 40x40, 4 robots | {sr['mean']:.2f} ± {sr['ci95']:.2f} |" in text
    assert pub.replace_headline("no markers here", "x") is None


def test_docs__generation_is_deterministic_and_check_catches_a_hand_edited_cell(
    published, tmp_path
):
    first, second = _docs(tmp_path, published), _docs(tmp_path, published)
    assert first.pages == second.pages and first.readme_text == second.readme_text
    assert pub.check_docs(first)  # nothing written yet
    pub.write_docs(first)
    assert pub.check_docs(_docs(tmp_path, published)) == []
    png = tmp_path / "docs" / "results" / "table1.png"
    before = png.read_bytes()
    assert pub.write_docs(_docs(tmp_path, published)) == []  # the same bytes again
    assert png.read_bytes() == before
    page = tmp_path / "docs" / "results" / "table1.md"
    text = page.read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| 40x40, 4 robots | VORL-A* | 8 |"))
    cells = row.split(" | ")
    cells[3] = "0.99 ± 0.01" if cells[3] != "0.99 ± 0.01" else "0.98 ± 0.01"  # SR, by hand
    page.write_text(text.replace(row, " | ".join(cells)))
    assert pub.check_docs(_docs(tmp_path, published)) == [str(page)]
    paths = ["--results", str(published), "--docs-dir", str(tmp_path / "docs" / "results"),
             "--readme", str(tmp_path / "README.md")]  # fmt: skip
    assert _cli(results_cli.main, "docs", "--check", *paths) == 1
    png.unlink()
    assert str(png) in pub.check_docs(_docs(tmp_path, published))
    assert _cli(results_cli.main, "docs", *paths) == 0  # writes them back
    assert _cli(results_cli.main, "docs", "--check", *paths) == 0
    (tmp_path / "README.md").write_text("# no block\n")
    assert any(
        "no <!-- results:headline -->" in s for s in pub.check_docs(_docs(tmp_path, published))
    )


def test_watch_loads__records_each_file_read_and_nests():
    path = PACKAGE_DIR / "assets" / "gate_warm.pt"
    with watch_loads() as outer:
        load_verified(path)
        with watch_loads() as inner:
            load_verified(path)
    load_verified(path)
    assert outer == [path.resolve(), path.resolve()] and inner == [path.resolve()]


def test_write_environment__a_resumed_run_adds_an_invocation(tmp_path):
    write_environment(tmp_path)
    write_environment(tmp_path, keep=True)
    runs = json.loads((tmp_path / "environment.json").read_text())["invocations"]
    assert len(runs) == 2 and runs[0]["packages"]["torch"]
    write_environment(tmp_path)
    assert len(json.loads((tmp_path / "environment.json").read_text())["invocations"]) == 1


def test_repository__docs_results_agree_with_results():
    """`vorl-results docs --check` on the repository: a page, plot or README headline that
    differs from what results/ gives fails here (`vorl-results docs` regenerates them)."""
    docs = pub.render_docs(REPO / pub.RESULTS_DIR, REPO / pub.DOCS_DIR, REPO / pub.README)
    assert pub.check_docs(docs) == [], "run `vorl-results docs` from the repository root"
    for preset in pub.PAPER_PRESETS:
        assert REPO / pub.DOCS_DIR / f"{preset}.md" in docs.pages


def test_publish__commit_is_stated_only_for_a_run_that_recorded_none(run_dir, tmp_path):
    installed = tmp_path / "installed"
    shutil.copytree(run_dir, installed)
    env_file = installed / "environment.json"
    env = json.loads(env_file.read_text())
    recorded = env["invocations"][-1]["git"]
    for inv in env["invocations"]:
        inv["git"] = None  # as a run from an installed package records it
    env_file.write_text(json.dumps(env))
    sha = "0123456789abcdef0123456789abcdef01234567"
    target = pub.publish(installed, tmp_path / "r", partial=True, commit=sha)
    git = json.loads((target / pub.MANIFEST).read_text())["git"]
    assert git == {"commit": sha, "dirty": False, "stated_at_publish": True}
    if recorded is not None:  # a run from a checkout keeps the commit it recorded
        with pytest.raises(ValueError, match="recorded commit"):
            pub.publish(run_dir, tmp_path / "r2", partial=True, commit=sha)
