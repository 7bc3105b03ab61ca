"""Hydra ConfigStore registration of the typed config schemas (the only Hydra-aware config code).

Every config group's YAML starts with `defaults: [<option>_schema, _self_]`, which types it by the
dataclass stored here under the same group, generated from the group's registry (`REGISTRIES`):
a misspelt key fails at start-up, and the CLI lists the valid ones. To add an option `<name>` to
a group (`executor`, `allocator`, `gate`, `policy`, `env`):

1. write its config dataclass next to the implementation (field `name: str = "<name>"`, the
   constructor's parameters with their defaults, `associated_class()` returning the class) and
   decorate it with the group's registry (`@EXECUTORS.register`, `@ALLOCATORS.register`, ...);
2. drop `conf/<group>/<name>.yaml`: `defaults: [<name>_schema, _self_]`, then only the values
   where the option differs from its dataclass (tests/test_registry.py checks all three agree).
"""

from __future__ import annotations

import importlib.resources
import sys
from collections.abc import Callable
from dataclasses import fields, is_dataclass

from hydra import compose
from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import MissingConfigException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from vorl_trl import __version__
from vorl_trl.allocation import config as _allocators  # noqa: F401 - registers their configs
from vorl_trl.cli.rundir import initialize_conf
from vorl_trl.env.config import ALLOCATORS, COMMS, ENVS
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.config import EvalConfig
from vorl_trl.execution.config import EXECUTORS, GATES, POLICIES  # every executor's config too

# The configs: the repository's conf/, installed as the package vorl_trl.conf (pyproject.toml).
CONF_MODULE = "vorl_trl.conf"
CONF_PATH = f"pkg://{CONF_MODULE}"  # hydra.main's config_path, in a checkout and a wheel alike


def conf_root():
    """The config folder as an importlib.resources Traversable (a Path for a plain install)."""
    return importlib.resources.files(CONF_MODULE)


def is_config_group(name: str) -> bool:
    """Whether `name` (e.g. `executor`, `experiment`) is a config group: a folder of conf/."""
    return bool(name) and conf_root().joinpath(name).is_dir()


def config_groups() -> dict[str, list[str]]:
    """Group -> its selectable options: the YAML files of conf/ (the `*_schema` entries of the
    ConfigStore only type them and are not listed)."""
    groups = {}
    for folder in conf_root().iterdir():
        if folder.is_dir() and not folder.name.startswith(("_", ".")):
            options = sorted(f.name[:-5] for f in folder.iterdir() if f.name.endswith(".yaml"))
            if options:
                groups[folder.name] = options
    return dict(sorted(groups.items()))


# groups that a command takes with `+` (not in its defaults list): presets
PRESET_GROUPS = {"vorl-eval": ("experiment",)}


def _format_groups(choices, app_name: str) -> str:
    """The `--help` lines of the groups that the command's config selects (`hydra.runtime
    .choices`), then its presets as `+group`."""
    groups = config_groups()
    lines = [f"{g}: {', '.join(groups[g])}" for g in groups if g in choices]
    lines += [f"+{g}: {', '.join(groups[g])}" for g in PRESET_GROUPS.get(app_name, ()) if g in groups]
    return "\n".join(lines)


# Hydra's help (`--help`) with the groups listed from conf/ (no `*_schema` entries); each primary
# config sets `hydra.help.app_name` and a one-line `hydra.help.header`.
HELP = {
    "app_name": "${hydra.job.name}",
    "header": "${hydra.help.app_name}",
    "footer": "Powered by Hydra (https://hydra.cc)\nUse --hydra-help to view Hydra specific help\n",
    "template": (
        "${hydra.help.header}\n\n== Configuration groups ==\n"
        "Compose your configuration from those groups (group=option, +group=option)\n\n"
        "${vorl_config_groups:${hydra.runtime.choices},${hydra.help.app_name}}\n\n"
        "== Config ==\nOverride anything in the config (foo.bar=value)\n\n$CONFIG\n"
        "${hydra.help.footer}"
    ),
}


# Hydra's job logging: the commands' records (`vorl_trl.cli.*` loggers: the one line per setting
# or run) on stdout as bare lines; every record (the library's progress, other libraries'
# warnings), with time and logger, in the job's .log file.
JOB_LOGGING = {
    "version": 1,
    "formatters": {
        "line": {"format": "%(message)s"},
        "detailed": {"format": "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"},
    },
    "handlers": {
        "console": {"class": "logging.StreamHandler", "formatter": "line",
                    "stream": "ext://sys.stdout"},
        "file": {"class": "logging.FileHandler", "formatter": "detailed",
                 "filename": "${hydra.runtime.output_dir}/${hydra.job.name}.log"},
    },  # fmt: skip
    "root": {"level": "INFO", "handlers": ["file"]},
    "loggers": {"vorl_trl.cli": {"level": "INFO", "handlers": ["console"], "propagate": True}},
    "disable_existing_loggers": False,
}


def handle_version(prog: str, argv: list[str]) -> None:
    """`--version` (and `-V`) print `<prog> <package version>` and exit (Hydra's own flag would
    print Hydra's version)."""
    if "--version" in argv or "-V" in argv:
        print(f"{prog} {__version__}")
        sys.exit(0)


# flags after which Hydra's own `--help` path runs (it also prints or does something else)
_HYDRA_OWN_HELP = {"--hydra-help", "--cfg", "-c", "--info", "-i", "--shell-completion", "-sc",
                   "--config-path", "-cp", "--config-name", "-cn", "--config-dir", "-cd",
                   "--package", "-p", "--resolve", "-m", "--multirun"}  # fmt: skip


def handle_help(config_name: str, argv: list[str], conf_dir: str = CONF_PATH) -> None:
    """`--help` (`-h`) printed as Hydra prints it (the `HELP` template: header, the groups from
    conf/, the composed config with the command line's overrides, footer), then exit 0.
    Hydra's own `--help` lists every config group through a copy of the whole config store per
    group (seconds with this package's schemas); this composes once. Any other flag, or an
    override that does not compose, leaves it to Hydra."""
    flags = {t.split("=", 1)[0] for t in argv if t.startswith("-")}
    if not flags & {"--help", "-h"} or flags & _HYDRA_OWN_HELP:
        return
    import string

    overrides = [t for t in argv if not t.startswith("-")]
    try:
        with initialize_conf(conf_dir):
            cfg = compose(config_name, overrides=overrides, return_hydra_config=True)
            template = cfg.hydra.help.template  # its interpolations resolved here
    except Exception:  # noqa: BLE001 - Hydra reports a bad override its own way
        return
    job = OmegaConf.masked_copy(cfg, [k for k in cfg.keys() if k != "hydra"])
    text = string.Template(template).safe_substitute(
        CONFIG=OmegaConf.to_yaml(job), FLAGS_HELP="", HYDRA_CONFIG_GROUPS="", APP_CONFIG_GROUPS=""
    )
    print(text)
    sys.exit(0)


# One registry per config group; every option is stored as `<group>/<name>_schema`.
REGISTRIES = (EXECUTORS, ALLOCATORS, GATES, POLICIES, ENVS, COMMS)


def register_configs() -> None:
    """Store the schemas (idempotent: ConfigStore entries are simply overwritten)."""
    cs = ConfigStore.instance()
    cs.store(group="hydra/help", name="vorl", node=HELP)
    cs.store(group="hydra/job_logging", name="vorl", node=JOB_LOGGING)
    if not OmegaConf.has_resolver("vorl_config_groups"):
        OmegaConf.register_new_resolver("vorl_config_groups", _format_groups)
    cs.store(name="eval_schema", node=EvalConfig)
    for registry in REGISTRIES:
        for name, node in registry.items():
            cs.store(group=registry.group, name=f"{name}_schema", node=node)


# Hydra flags that take a value (so the next token is not an override) and flags after which
# the command does something else than composing our config (help, another config source, ...).
_VALUE_FLAGS = {"--cfg", "-c", "--package", "-p"}
_SKIP_FLAGS = {
    "--help", "-h", "--hydra-help", "--version", "--info", "-i", "--shell-completion", "-sc",
    "--config-path", "-cp", "--config-name", "-cn", "--config-dir", "-cd", "--experimental-rerun",
}  # fmt: skip


def _overrides_of(argv: list[str]) -> list[str] | None:
    """The override tokens of a Hydra command line, None when the precheck does not apply."""
    overrides, skip_next = [], False
    for token in argv:
        if skip_next:
            skip_next = False
        elif token.startswith("-"):
            flag = token.split("=", 1)[0]
            if flag in _SKIP_FLAGS:
                return None
            skip_next = flag in _VALUE_FLAGS and "=" not in token
        else:
            overrides.append(token)
    return overrides


def _jobs_of_sweeps(overrides: list[str]) -> list[list[str]] | None:
    """Non-hydra overrides of every job of the command line (one job when nothing sweeps), in
    Hydra's BasicSweeper order; None if unparsable."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
        parsed = [ov for ov in parsed if not ov.is_hydra_override()]
        if not any(ov.is_sweep_override() for ov in parsed):
            return [[ov.input_line for ov in parsed]]  # one job: the tokens as they were given
        return [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]
    except Exception:  # the parser's own error is reported by Hydra itself
        return None


def explain_config_error(err: BaseException) -> str | None:
    """One line for a composition error (a bad key lists the valid keys, a bad group option the
    valid options); None when the error is not one of those."""
    seen = err
    while seen is not None:
        if isinstance(seen, MissingConfigException) and seen.options is not None:
            group = (seen.missing_cfg_file or "?").rsplit("/", 1)
            options = sorted(o for o in seen.options if not o.endswith("_schema"))
            what = f"{group[0]}={group[-1]}" if len(group) == 2 else str(seen).splitlines()[0]
            return f"{what} is not an option; valid options: {', '.join(options)}"
        if isinstance(seen, OmegaConfBaseException) and getattr(seen, "full_key", None):
            first = str(seen).splitlines()[0]
            if isinstance(seen, (ConfigAttributeError, ConfigKeyError)) and is_dataclass(
                seen.object_type
            ):
                valid = ", ".join(f.name for f in fields(seen.object_type))
                parent = seen.full_key.rpartition(".")[0] or "top level"
                return f"unknown key {seen.full_key!r}; valid keys of {parent}: {valid}"
            return f"{seen.full_key}: {first}"
        seen = seen.__cause__ or seen.__context__
    return None


def typed_config(cfg: DictConfig, what: str = ""):
    """The config's dataclass object (`OmegaConf.to_object`); a wrong value or key fails with a
    ConfigError of one line (`what` before it)."""
    try:
        return OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ConfigError(what + (explain_config_error(err) or str(err).splitlines()[0])) from None


def precheck(
    conf_dir: str,
    config_name: str,
    argv: list[str],
    validate: Callable[[DictConfig, list[str]], object] | None = None,
) -> str | None:
    """Compose the config with the command line's overrides (every job's, for a sweep) and
    `validate(cfg, overrides)` each; a one-line message for the first misspelt key, wrong type,
    missing group option or invalid value (naming the job of a sweep), None when all is well
    (or when the command line is one Hydra should judge by itself: --help, another config
    source, ...). So a sweep with one bad point fails before its first job. `conf_dir`:
    CONF_PATH (`pkg://...`) or a folder."""
    overrides = _overrides_of(argv)
    jobs = _jobs_of_sweeps(overrides) if overrides is not None else None
    if jobs is None:
        return None
    init = initialize_conf(conf_dir)
    with init:
        swept = [
            o for o in dict.fromkeys(o for j in jobs for o in j) if any(o not in j for j in jobs)
        ]
        for job in jobs:
            where = f"job {' '.join(o for o in job if o in swept)}: " if len(jobs) > 1 else ""
            try:
                cfg = compose(config_name, overrides=job)
            except Exception as err:
                message = explain_config_error(err)
                return where + message if message else None
            message = _added_keys(cfg)
            if message is None and validate is not None:
                try:
                    validate(cfg, job)
                except ConfigError as err:
                    message = str(err)
                except OmegaConfBaseException as err:
                    message = explain_config_error(err) or str(err).splitlines()[0]
            if message:
                return where + message
    return None


def _added_keys(node: DictConfig, path: str = "") -> str | None:
    """A message for a key that `+key=...` added outside a dataclass schema (to_object would
    silently drop it), None when every typed node holds only its fields."""
    kind = OmegaConf.get_type(node)
    valid = [f.name for f in fields(kind)] if is_dataclass(kind) else None
    for key in node.keys():
        full = f"{path}.{key}" if path else str(key)
        if valid is not None and key not in valid:
            where = path or "top level"
            return f"unknown key {full!r}; valid keys of {where}: {', '.join(valid)}"
        if key != "hydra" and OmegaConf.is_dict(child := node._get_node(key)):
            found = _added_keys(child, full)
            if found:
                return found
    return None


def check_loadable(what: str, load: Callable[[], object]) -> object:
    """`load()` now, before any work: a missing, unreadable, corrupt, non-finite or misshapen
    file (what the loaders raise) becomes one ConfigError line, `what` (e.g. `checkpoint=P`)
    before it. Returns what `load()` returned."""
    try:
        return load()
    except ConfigError:
        raise
    except (OSError, ValueError, KeyError, TypeError, RuntimeError) as err:
        text = str(err).strip()
        if isinstance(err, OSError) and err.strerror:
            text = f"{err.strerror}" + (f" ({err.filename})" if err.filename else "")
        line = text.splitlines()[0] if text else type(err).__name__
        raise ConfigError(f"{what}: {line}") from None


def check_option(group: str, option: object) -> None:
    """The ranges of a group option's fields (`evaluation.config.OPTION_RANGES`: an allocator's
    sigma_x > 0, ...) and finite floats, as `vorl-eval` checks them, for the commands that take
    an `allocator` too (training, gate pre-training, the probe). ConfigError (one line)."""
    from vorl_trl.env.config import check_finite, check_range
    from vorl_trl.evaluation.config import OPTION_RANGES

    if option is None or not is_dataclass(option):
        return
    check_finite(option, f"{group}.")
    for name, (lo, hi, lo_open) in OPTION_RANGES.items():
        value = getattr(option, name, None)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            check_range(f"{group}.{name}", value, lo, hi, lo_open=lo_open)
