"""Every swappable part's name is written once: each config group's YAML files, its registry's
keys and the classes they name agree, each YAML is typed by its own option's schema, and no
value is written both as a dataclass default and in the YAML."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from vorl_trl.cli.config import REGISTRIES, conf_root
from vorl_trl.errors import ConfigError
from vorl_trl.registry import Registry

GROUPS = {registry.group: registry for registry in REGISTRIES}


def _yaml(group: str, name: str) -> dict:
    return yaml.safe_load(Path(str(conf_root().joinpath(group, f"{name}.yaml"))).read_text()) or {}


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_registry__yaml_files_are_the_registry_keys(group):
    files = sorted(p.name[:-5] for p in conf_root().joinpath(group).iterdir() if p.name.endswith(".yaml"))
    assert files == GROUPS[group].names()


@pytest.mark.parametrize(("group", "name"), [(g, n) for g, r in sorted(GROUPS.items()) for n in r.names()])
def test_registry__option_yaml_schema_and_class_agree(group, name):
    registry = GROUPS[group]
    doc = _yaml(group, name)
    assert doc.get("defaults") == [f"{name}_schema", "_self_"]  # typed by its own dataclass
    config = registry.config(name)
    if hasattr(config, "associated_class"):  # conf/allocator/hungarian.yaml <-> HungarianAllocator
        assert registry.cls(name).__name__.startswith(_camel(name)), registry.cls(name)
        assert registry.config_of(registry.cls(name)) is config


def written_twice(values: dict, base: dict, prefix: str = "") -> list[str]:
    """The keys (dotted) of `values` whose value `base` already holds, nested dicts included."""
    out = []
    for key, value in values.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            out += written_twice(value, base[key], f"{prefix}{key}.")
        elif key in base and value == base[key]:
            out.append(f"{prefix}{key}")
    return out


@pytest.mark.parametrize(("group", "name"), [(g, n) for g, r in sorted(GROUPS.items()) for n in r.names()])
def test_registry__no_value_is_both_a_default_and_in_the_yaml(group, name):
    defaults = dataclasses.asdict(GROUPS[group].config(name)())
    doc = {k: v for k, v in _yaml(group, name).items() if k != "defaults"}
    assert not written_twice(doc, defaults), f"conf/{group}/{name}.yaml repeats its dataclass"


def _command_schemas() -> dict[str, type]:
    from vorl_trl.cli.probe import ProbeConfig
    from vorl_trl.evaluation.config import EvalConfig
    from vorl_trl.training.config import TrainConfig
    from vorl_trl.training.dqn_config import DqnTrainConfig
    from vorl_trl.training.gate_pretrain import PretrainGateConfig

    return {"eval": EvalConfig, "train": TrainConfig, "train_dhc": DqnTrainConfig,
            "pretrain_gate": PretrainGateConfig, "probe": ProbeConfig}  # fmt: skip


COMMANDS = ("eval", "train", "train_dhc", "pretrain_gate", "probe")


def test_commands__every_top_level_yaml_is_named():
    tops = sorted(p.name[:-5] for p in conf_root().iterdir() if p.name.endswith(".yaml"))
    assert tops == sorted(COMMANDS) == sorted(_command_schemas())


@pytest.mark.parametrize("command", COMMANDS)
def test_commands__no_value_is_both_a_default_and_in_the_yaml(command):
    """A command's YAML (conf/<command>.yaml) writes no value its dataclass already has; a
    field typed by a group (env, gate, ...) is compared with the option its defaults list
    selects (pretrain_gate.yaml's `gate.features: paper` differs from cold_static's)."""
    schema = _command_schemas()[command]
    doc = yaml.safe_load(Path(str(conf_root().joinpath(f"{command}.yaml"))).read_text())
    base = dataclasses.asdict(schema())
    for entry in doc["defaults"]:
        if isinstance(entry, dict):
            base.update({g: dataclasses.asdict(GROUPS[g].config(o)()) for g, o in entry.items() if g in GROUPS})
    values = {k: v for k, v in doc.items() if k not in ("defaults", "hydra")}
    assert not written_twice(values, base), f"conf/{command}.yaml repeats {schema.__name__}"


def test_registry__refuses_a_second_option_under_one_name():
    registry = Registry("thing")

    @dataclasses.dataclass
    class A:
        name: str = "a"

    @dataclasses.dataclass
    class B:
        name: str = "a"

    registry.register(A)
    with pytest.raises(ValueError, match="registered twice"):
        registry.register(B)
    with pytest.raises(ConfigError, match="not registered; registered: a"):
        registry.config("b")
