"""The config that the commands compose is the one the docs describe.

Every group option's YAML says "Its values: the defaults of <Class> (<file>)": composing that
option must give exactly those dataclass defaults (a value set in the YAML but not in the
dataclass would make the docs, the docstrings and the run disagree). Plain `vorl-eval` runs the
paper's method, and the saved config.yaml says which gate ran.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
from pathlib import Path

import pytest
from cli_main import run_main
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from vorl_trl.cli import evaluate as cli
from vorl_trl.cli.config import register_configs
from vorl_trl.evaluation.config import EvalConfig
from vorl_trl.execution.hybrid import HybridExecutorConfig

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"
# group -> (primary config that composes it, the key of the group's node in that config)
GROUPS = {
    "env": "eval",
    "executor": "eval",
    "allocator": "eval",
    "gate": "eval",
    "comm": "eval",
    "policy": "train",
}
VALUES_LINE = re.compile(r"Its values: the defaults of (\w+) \(([\w/.]+)\)")


def _options() -> list[tuple[str, str]]:
    return [(g, p.stem) for g in GROUPS for p in sorted((CONF / g).glob("*.yaml"))]


def _documented_class(group: str, option: str) -> type:
    text = (CONF / group / f"{option}.yaml").read_text()
    match = VALUES_LINE.search(" ".join(line.lstrip("# ") for line in text.splitlines()))
    assert match, f"conf/{group}/{option}.yaml does not say whose defaults it holds"
    name, path = match.groups()
    assert (ROOT / path).is_file(), f"conf/{group}/{option}.yaml cites {path}, which is not a file"
    module = importlib.import_module(path.removesuffix(".py").replace("/", "."))
    assert hasattr(module, name), f"conf/{group}/{option}.yaml cites {name}, not in {path}"
    return getattr(module, name)


def _compose(config: str, overrides: list[str]):
    register_configs()
    if config == "train":
        from vorl_trl.cli.train import register_train_configs

        register_train_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config, overrides=overrides)


@pytest.mark.parametrize(("group", "option"), _options())
def test_group_option__composes_to_exactly_the_dataclass_defaults_it_cites(group, option):
    cls = _documented_class(group, option)
    composed = OmegaConf.to_container(_compose(GROUPS[group], [f"{group}={option}"])[group])
    expected = OmegaConf.to_container(OmegaConf.structured(cls()))
    if group == "gate" and option == "auto":  # resolved by validation: see the test below
        expected["name"] = composed["name"]
    differ = sorted(k for k in expected if composed.get(k) != expected[k])
    assert not differ, (
        f"conf/{group}/{option}.yaml composes {[(k, composed.get(k)) for k in differ]}, "
        f"but {cls.__name__}'s defaults are {[(k, expected[k]) for k in differ]}"
    )


def test_eval__plain_command_composes_the_papers_method():
    typed = OmegaConf.to_object(_compose("eval", [])).validate()
    assert typed.executor.name == "hybrid" and typed.allocator.name == "coupled"
    assert (typed.gate.name, typed.gate.init, typed.gate.online) == ("warm_static", "warm", False)
    assert typed.gate.features == "vorl"
    python = EvalConfig().validate()  # the dataclass default agrees with conf/eval.yaml
    assert (python.executor, python.allocator) == (typed.executor, typed.allocator)
    assert dataclasses.asdict(python.gate) == dataclasses.asdict(typed.gate)


def test_hybrid__no_path_rule_is_the_one_docs_state():
    """docs/concepts/hybrid.md states the dead-end rule as `no_path: <value>` once."""
    page = ROOT / "docs" / "concepts" / "hybrid.md"
    if not page.is_file():
        pytest.skip("docs/concepts/hybrid.md not written yet")
    stated = set(re.findall(r"`no_path: (\w+)`", page.read_text()))
    default = HybridExecutorConfig().no_path
    assert stated == {default}, f"docs say no_path {sorted(stated)}, the default is {default!r}"
    composed = _compose("eval", ["executor=hybrid"]).executor.no_path
    assert composed == default


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")))
def test_experiment__every_setting_says_the_gate_it_runs(name):
    """Each setting of a preset validates; a hybrid setting resolves `auto` to a real gate and
    an ungated one to none (what the preset comments and docs/results pages describe)."""
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        exp = OmegaConf.to_object(compose("eval", overrides=[f"+experiment={name}"])).experiment
        specs, cfgs, _ = cli.compose_settings(exp, [])
    for spec, cfg in zip(specs, cfgs, strict=True):
        cfg.validate()
        gated = cfg.executor.name == "hybrid"
        assert (cfg.gate.name != "none") == gated, spec.describe()
        assert cfg.gate.name != "auto", spec.describe()


def test_eval__saved_config_names_the_gate_that_ran(monkeypatch, capsys, tmp_path):
    code, _, err = run_main(
        monkeypatch,
        capsys,
        "vorl-eval",
        cli.main,
        "env=tiny",
        "runs=2",
        f"hydra.run.dir={tmp_path}",
    )
    assert code == 0, err
    saved = OmegaConf.load(tmp_path / "config.yaml")
    assert saved.executor.name == "hybrid" and saved.gate.name == "warm_static"
    assert saved.gate.init == "warm" and saved.gate.features == "vorl"
    assert saved.env.stale_marks in ("passable", "blocked")
    fields = {f.name for f in dataclasses.fields(type(EvalConfig().gate))}
    assert set(saved.gate) == fields
