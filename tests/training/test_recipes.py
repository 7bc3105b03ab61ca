"""The recipe presets (conf/recipe/, `+recipe=NAME`): each rebuilds a shipped asset from random
weights, stage by stage. Each composes to the config its asset's record holds (the values the
run of record used, and the values of its recorded command line), and each runs at a tiny
budget to a written checkpoint or gate; stage 2 of the reactive policy starts from stage 1's
output."""

from __future__ import annotations

import dataclasses
import json
import shlex
from pathlib import Path

import pytest
import torch
from cli_main import run_main
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from vorl_trl.cli import pretrain_gate as pretrain_cli
from vorl_trl.cli import probe as probe_cli
from vorl_trl.cli import train as train_cli
from vorl_trl.cli import train_dhc as dhc_cli
from vorl_trl.cli.config import typed_config
from vorl_trl.execution.features import FEATURE_SETS
from vorl_trl.execution.gate import GATE_FEATURES, load_gate

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"
ASSETS = ROOT / "vorl_trl" / "assets"

# recipe -> (its command, the command's primary config, its asset record, the stage's entry
# in that record: None = the record itself, k = record["stages"][k])
RECIPES = {
    "rl_policy_stage1": ("vorl-train", "train", "rl_policy.json", 0),
    "rl_policy_stage2": ("vorl-train", "train", "rl_policy.json", None),
    "mats_lp_prior": ("vorl-train", "train", "mats_lp_prior.json", None),
    "gate_warm_vorl": ("vorl-probe", "probe", "gate_warm_vorl.json", None),
    "gate_warm": ("vorl-pretrain-gate", "pretrain_gate", "gate_warm.json", None),
    "dhc_policy": ("vorl-train-dhc", "train_dhc", "dhc_policy.json", None),
    "pico_policy": ("vorl-train-dhc", "train_dhc", "pico_policy.json", None),
}
# Where a recipe deliberately differs from its run of record (the reason in the recipe's YAML
# and the asset's record): the run of record's second sitting resumed its first (the recipe is
# one sitting); the DQN runs had a wall-clock budget, the recipes stop at the frames it reached.
DIFFERS = {
    "rl_policy_stage1": {"resume"},
    "mats_lp_prior": {"resume"},
    "dhc_policy": {"max_wall_s"},
    "pico_policy": {"max_wall_s"},
}


def _compose(config: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config, overrides=overrides, return_hydra_config=True)


def _typed(config: str, overrides: list[str]) -> dict:
    """The typed, validated config of `config` with `overrides`, as a flat {dotted key: value}."""
    cfg = _compose(config, overrides)
    OmegaConf.set_struct(cfg, False)
    cfg.pop("hydra")
    typed = typed_config(cfg)
    typed.validate()
    return _flat(json.loads(json.dumps(dataclasses.asdict(typed), default=str)))


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def _same(a, b) -> bool:
    """Equal values, a bool and its string spelling alike (`logger.progress_bar` is a string)."""
    norm = lambda v: str(v).lower() if isinstance(v, (bool, str)) else v  # noqa: E731
    return norm(a) == norm(b)


def _run_dir(recipe: str) -> str:
    config = RECIPES[recipe][1]
    return _compose(config, [f"+recipe={recipe}"]).hydra.run.dir


def _resolved(value):
    """A record's `<recipe>/path` (a file of that recipe's run dir) as the recipe writes it."""
    if isinstance(value, str) and value.startswith("<") and ">/" in value:
        recipe, rest = value[1:].split(">/", 1)
        return f"{_run_dir(recipe)}/{rest}"
    return value


def _record(recipe: str) -> dict:
    record = json.loads((ASSETS / RECIPES[recipe][2]).read_text())
    stage = RECIPES[recipe][3]
    return record if stage is None else record["stages"][stage]


def test_recipes__every_preset_is_listed_here_and_named_by_its_asset_record():
    assert sorted(p.stem for p in (CONF / "recipe").glob("*.yaml")) == sorted(RECIPES)
    for recipe, (command, _, _, _) in RECIPES.items():
        record = _record(recipe)
        assert record["recipe"] == recipe and record["command"] == f"{command} +recipe={recipe}"
        assert record["recorded_command"].split()[0] == command


@pytest.mark.parametrize("recipe", sorted(RECIPES))
def test_recipe__composes_to_the_config_of_its_run_of_record(recipe):
    config = RECIPES[recipe][1]
    got = _typed(config, [f"+recipe={recipe}"])
    record = _record(recipe)
    recorded = {k: _resolved(v) for k, v in _flat(record["config"]).items()}
    differ = DIFFERS.get(recipe, set())
    # frames: where the run of record stopped (its schedule's total did not act before that)
    if "collector.total_frames" in recorded:
        assert got["collector.total_frames"] == record["stopped_after_frames"]
        differ = differ | {"collector.total_frames"}
    checked = [k for k in recorded if k not in differ]
    assert len(checked) > 20  # the check has teeth: most of the config is recorded
    for key in checked:  # keys added to the schemas after the run hold their old behaviour
        assert key in got and _same(got[key], recorded[key]), (key, got.get(key), recorded[key])

    # the recorded command line composes to the same config, but where the recipe pins a value
    # whose default changed since (it equals the recorded config's) or differs as said above
    tokens = shlex.split(record["recorded_command"])[1:]
    from_command = _typed(config, [_resolved_token(t) for t in tokens])
    for key, value in got.items():
        if not _same(value, from_command[key]):
            assert key in differ or _same(value, recorded.get(key, object())), (
                key, value, from_command[key])  # fmt: skip


def _resolved_token(token: str) -> str:
    key, value = token.split("=", 1)
    return f"{key}={_resolved(value)}"


def test_recipe__stage2_names_stage1s_selected_checkpoint_and_inherits_its_command():
    s1 = _typed("train", ["+recipe=rl_policy_stage1"])
    s2 = _typed("train", ["+recipe=rl_policy_stage2"])
    selected = _record("rl_policy_stage1")["selected_checkpoint"]
    assert s2["init_weights"] == f"{_run_dir('rl_policy_stage1')}/{selected}"
    assert s1["init_weights"] is None and s1["resume"] is None
    differ = {k for k in s1 if s1[k] != s2[k]}
    assert differ == {"init_weights", "collector.total_frames", "curriculum.dynamic_obstacles"}
    assert s2["curriculum.dynamic_obstacles"] == [2, 8, 16, 32, 64, 128, 192]
    # the `vorl` gate is fitted for the shipped policy: stage 2's selected checkpoint
    shipped = f"{_run_dir('rl_policy_stage2')}/{_record('rl_policy_stage2')['selected_checkpoint']}"
    assert _typed("probe", ["+recipe=gate_warm_vorl"])["checkpoint"] == shipped


def test_recipe__overrides_after_it_win():
    got = _typed("train", ["+recipe=rl_policy_stage1", "collector.total_frames=65536", "allocator=greedy"])
    assert got["collector.total_frames"] == 65536 and got["allocator.name"] == "greedy"
    assert got["env.size"] == 40  # the rest of the recipe stays


# ---- tiny runs: the recipe's own values but for the world's size and the budget

TINY_PPO = [
    "env.size=12", "env.robots=2", "env.dynamic_obstacles=2", "collector.num_envs=2",
    "collector.frames_per_batch=128", "collector.total_frames=256", "ppo.minibatch_size=64",
    "eval.num_envs=1", "eval.every_frames=256", "logger.checkpoint_every_frames=128", "threads=1",
]  # fmt: skip
TINY_CURRICULUM = ["curriculum.dynamic_obstacles=[1,2]", "curriculum.iterations_per_stage=1",
                   "eval.dynamic_obstacles=[1,2]"]  # fmt: skip


def _train(monkeypatch, capsys, *argv: str) -> None:
    code, _, err = run_main(monkeypatch, capsys, "vorl-train", train_cli.main, *argv)
    assert code == 0, err[-2000:]


def test_recipe__rl_policy_stage2_starts_from_a_stage1_output_and_exports(monkeypatch, capsys, tmp_path):
    from vorl_trl.training.export import export_run

    s1, s2 = tmp_path / "stage1", tmp_path / "stage2"
    _train(monkeypatch, capsys, "+recipe=rl_policy_stage1", *TINY_PPO, *TINY_CURRICULUM,
           f"hydra.run.dir={s1}")  # fmt: skip
    kept = s1 / "checkpoints" / "frames_128.pt"
    first = torch.load(kept, weights_only=True)
    assert first["config"]["allocator"]["name"] == "coupled"  # the recipe's, not train.yaml's
    assert first["policy_config"]["stale_marks"] == "passable"
    assert (s1 / "checkpoints" / "frames_256.pt").is_file()  # every checkpoint kept
    # with a zero learning rate stage 2 ends with the weights it started from: stage 1's
    _train(monkeypatch, capsys, "+recipe=rl_policy_stage2", *TINY_PPO, *TINY_CURRICULUM,
           f"init_weights={kept}", "ppo.lr=0.0", f"hydra.run.dir={s2}")  # fmt: skip
    second = torch.load(s2 / "checkpoints" / "last.pt", weights_only=True)
    assert second["frames"] == 256 and second["config"]["init_weights"] == str(kept)
    for name, tensor in first["policy"].items():
        assert torch.equal(second["policy"][name], tensor), name
    pt = export_run(s2, "vorl-train +recipe=rl_policy_stage2", out_dir=tmp_path / "asset",
                    checkpoint=s2 / "checkpoints" / "frames_128.pt")  # fmt: skip
    info = json.loads(pt.with_suffix(".json").read_text())
    assert info["command"] == "vorl-train +recipe=rl_policy_stage2" and info["frames"] == 128


def test_recipe__mats_lp_prior_runs_to_a_checkpoint(monkeypatch, capsys, tmp_path):
    _train(monkeypatch, capsys, "+recipe=mats_lp_prior", *TINY_PPO, f"hydra.run.dir={tmp_path}")
    ckpt = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["frames"] == 256 and ckpt["config"]["allocator"]["name"] == "greedy"
    assert ckpt["config"]["eval"]["seed"] == 5000 and ckpt["policy_config"]["stale_marks"] == "blocked"


def test_recipe__gate_warm_vorl_runs_to_a_fitted_gate(monkeypatch, capsys, tmp_path):
    code, _, err = run_main(
        monkeypatch, capsys, "vorl-probe", probe_cli.main, "+recipe=gate_warm_vorl",
        "env.size=16", "env.robots=3", "env.dynamic_obstacles=8", "env.max_steps=60", "worlds=4",
        "batches=2", "dynamic_obstacles=[4,12]", "every=6", "checkpoint=null", "progress=false",
        f"hydra.run.dir={tmp_path}",
    )  # fmt: skip
    assert code == 0, err[-2000:]
    w, _, meta = load_gate(tmp_path / "gate_warm_vorl.pt", FEATURE_SETS["vorl"])
    assert w.shape == (len(FEATURE_SETS["vorl"]),) and meta["config"]["seed"] == 5000


def test_recipe__gate_warm_runs_to_a_fitted_gate(monkeypatch, capsys, tmp_path):
    code, _, err = run_main(
        monkeypatch, capsys, "vorl-pretrain-gate", pretrain_cli.main, "+recipe=gate_warm",
        "worlds=3", "batches=1", "env.size=24", "env.robots=6", "env.dynamic_obstacles=16",
        "env.max_steps=120", "checkpoint=null", "progress=false", f"hydra.run.dir={tmp_path}",
    )  # fmt: skip
    assert code == 0, err[-2000:]
    w, _, meta = load_gate(tmp_path / "gate_warm.pt")
    assert w.shape == (len(GATE_FEATURES),) and meta["pairs"] > 0


TINY_DQN = ["dqn.batch_size=16", "dqn.learning_starts=64", "dqn.buffer_transitions=2048",
            "dqn.target_update=4", "curriculum.sizes=[10]", "curriculum.robots=[2]",
            "collector.num_envs=2", "collector.steps_per_batch=8", "collector.total_frames=320",
            "logger.checkpoint_every_updates=8"]  # fmt: skip


@pytest.mark.parametrize("recipe", ["dhc_policy", "pico_policy"])
def test_recipe__dqn_runs_to_a_checkpoint_of_its_network(recipe, monkeypatch, capsys, tmp_path):
    code, _, err = run_main(monkeypatch, capsys, "vorl-train-dhc", dhc_cli.main, f"+recipe={recipe}",
                            *TINY_DQN, f"hydra.run.dir={tmp_path}")  # fmt: skip
    assert code == 0, err[-2000:]
    ckpt = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["state"]["frames"] == 320 and ckpt["algo"] == recipe.removesuffix("_policy")
    net = ckpt["config"]["net"]
    assert (net["cnn_channels"], net["res_blocks"], net["hidden"], net["comm_dim"]) == (32, 1, 128, 32)
    assert net["priority"] == (recipe == "pico_policy") and ckpt["config"]["dqn"]["seq_len"] == 1
