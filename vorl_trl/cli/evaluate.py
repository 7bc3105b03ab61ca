"""`vorl-eval`: evaluate one setting (conf/eval.yaml), or every setting of an experiment preset
(conf/experiment/), and write the files into the Hydra run dir.

    vorl-eval env.size=80 env.robots=16 env.dynamic_obstacles=16 runs=100 record=2
    vorl-eval -m env.dynamic_obstacles=8,16,32,64      # one run dir per setting
    vorl-eval +experiment=table1                       # 24 settings, tables and plots
    vorl-eval +experiment=table1 runs=2 experiment.scale=0.3 env.max_steps=30   # a smoke run

An experiment's settings are composed here (the only Hydra-aware step): conf/eval.yaml with each
setting's overrides, then the command line's (which win), then `experiment.scale`.

Bad input (a misspelt key, a wrong type, an unknown group option, an invalid value, in any job
of a sweep) fails before any work, and before anything is written, with one line
`vorl-eval: error: ...` on stderr and exit code 2. A run dir that holds an earlier run's results
is refused unless `resume=DIR` (keep the settings done there, run the rest) or `overwrite=true`;
a run dir another process is writing into is refused at once (see `vorl_trl.cli.rundir`).
"""

from __future__ import annotations

import copy
import logging
import sys
from pathlib import Path

import hydra
from hydra import compose
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf, open_dict

from vorl_trl import __version__
from vorl_trl.cli import rundir
from vorl_trl.cli.config import (
    CONF_PATH,
    explain_config_error,
    handle_help,
    handle_version,
    is_config_group,
    precheck,
    register_configs,
    typed_config,
)
from vorl_trl.errors import ConfigError
from vorl_trl.evaluation.config import EvalConfig, ExperimentConfig
from vorl_trl.evaluation.settings import (
    PARTIAL_RESULTS,
    SETTINGS_DIR,
    SettingSpec,
    apply_scale,
    check_experiment,
    expand,
)
from vorl_trl.memory import keep_freed_memory
from vorl_trl.resume import append_history, check_allow

PROG = "vorl-eval"
log = logging.getLogger("vorl_trl.cli.evaluate")  # stdout and the job's .log (cli.config.JOB_LOGGING)
CONFIG_NAME = "eval"

register_configs()


def _fail(message: str) -> None:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    sys.exit(2)


def _apply_values_fn():
    """Hydra's own `apply value overrides to a composed config` (internal API of hydra-core
    1.3), None when this Hydra has no such function (then every setting is composed in full)."""
    try:
        from hydra._internal.config_loader_impl import ConfigLoaderImpl

        return ConfigLoaderImpl._apply_overrides_to_config
    except (ImportError, AttributeError):
        return None


def _split(overrides: list[str]) -> tuple[list, list]:
    """(group overrides, value overrides), parsed: a group override selects an option of a
    config group (a folder of conf/), e.g. executor=astar or +experiment=table1."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    groups = [ov for ov in parsed if is_config_group(ov.key_or_group)]
    return groups, [ov for ov in parsed if ov not in groups]


def compose_settings(
    exp: ExperimentConfig, user: list[str]
) -> tuple[list[SettingSpec], list[EvalConfig], list[str]]:
    """One typed config per setting of `exp` (and its resolved YAML): conf/eval.yaml with the
    setting's overrides then the command line's `user` ones. Settings that select the same
    group options share one composition, the value overrides applied on a copy as Hydra would.
    ConfigError naming the setting when its overrides do not compose."""
    apply_values = _apply_values_fn()
    user_groups, user_values = _split(user)
    specs, cfgs, texts = expand(exp), [], []
    bases: dict[tuple[str, ...], DictConfig] = {}
    for spec in specs:
        what = f"{spec.describe()}: "
        try:
            if apply_values is None:
                composed = compose(CONFIG_NAME, overrides=[*spec.overrides, *user])
            else:
                groups, values = _split(spec.overrides)
                key = tuple(ov.input_line for ov in [*groups, *user_groups])
                if key not in bases:
                    bases[key] = compose(CONFIG_NAME, overrides=list(key))
                composed = copy.deepcopy(bases[key])
                apply_values([*values, *user_values], composed)
        except Exception as err:  # Hydra's composition errors have no common base class
            raise ConfigError(
                what + (explain_config_error(err) or str(err).splitlines()[0])
            ) from None
        cfgs.append(apply_scale(typed_config(composed, what), exp.scale))
        record_map_size(composed, cfgs[-1].env)
        texts.append(OmegaConf.to_yaml(composed, resolve=True))
    return specs, cfgs, texts


def record_map_size(node: DictConfig, env) -> None:
    """A map run's resolved config says the map's real size (not the schema's `env.size: 40`)."""
    from vorl_trl.env.layouts import LAYOUTS
    from vorl_trl.env.maps import fixed_map

    if env.map is None or env.map in LAYOUTS:
        return
    H, W = fixed_map(env).shape
    with open_dict(node):
        node.env.size, node.env.height, node.env.width = max(H, W), H, W


def resolved_yaml(node: DictConfig, typed: EvalConfig) -> str:
    """`node` as YAML with the values validation settled in `typed`: the gate that `gate=auto`
    became (all its fields) and the `env.stale_marks` reading that `auto` chose."""
    node = copy.deepcopy(node)
    with open_dict(node):
        node.gate = OmegaConf.structured(typed.gate)
        node.env.stale_marks = typed.env.stale_marks
    return OmegaConf.to_yaml(node, resolve=True)


def _map_note(cfg: EvalConfig) -> str | None:
    from vorl_trl.env.maps import map_with_info

    if cfg.env.map is None:
        return None
    _, closed = map_with_info(cfg.env)
    if not closed:
        return None
    return (f"map {cfg.env.map}: {closed} free cells outside its largest connected component "
            "closed (env.map_components=error refuses such a map)")  # fmt: skip


def _settings(typed: EvalConfig, overrides: list[str]):
    """(specs, cfgs, resolved texts or None) of a valid run: one setting or a preset's."""
    exp = typed.experiment
    check_experiment(exp)
    if exp.name is None:
        return [SettingSpec()], [apply_scale(typed, exp.scale)], None
    return compose_settings(exp, overrides)


_checked: list[EvalConfig] = []  # the typed config of each job precheck validated
_record_bytes: list[int] = []  # and the bytes its episode records will take, about
_prepared: list[tuple] = []  # and its (specs, cfgs, texts, (names, built)), reused by a single run
_nodes: list[DictConfig] = []  # and its composed config
_resumed: dict = {}  # what a resume changes (`_check_resume`), for the run's history.jsonl

# What a resumed run may change without resume_allow= (none of it changes a setting's results).
RESUME_MAY_CHANGE = ("progress", "resume", "overwrite", "tensorboard", "logger", "animate",
                     "resume_allow")


def _check_resume(where: Path, node: DictConfig, typed: EvalConfig) -> dict:
    """Before anything is written: the run dir's config.yaml against the config this command
    would write there (ConfigError naming the fields it changes beyond RESUME_MAY_CHANGE and
    resume_allow=), and the settings the earlier run finished there, read and checked."""
    import yaml

    from vorl_trl.evaluation.experiment import _load_done
    from vorl_trl.resume import resume_changes

    saved_path = where / "config.yaml"
    earlier = any((where / name).exists() for name in EARLIER)
    if not saved_path.is_file():
        if earlier:
            raise ConfigError(f"resume={typed.resume}: {saved_path} is missing, so the earlier "
                              "run's config is unknown; overwrite=true starts afresh")  # fmt: skip
        return {}
    try:
        saved = yaml.safe_load(saved_path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ConfigError(f"resume={typed.resume}: {saved_path} cannot be read ({type(err).__name__})") from None
    if not isinstance(saved, dict):
        raise ConfigError(f"resume={typed.resume}: {saved_path} holds no config")
    node = copy.deepcopy(node)
    record_map_size(node, typed.env)
    new = yaml.safe_load(resolved_yaml(node, typed))
    changes = resume_changes(typed.resume, saved, new, RESUME_MAY_CHANGE, typed.resume_allow)
    if _prepared:  # the settings done there: readable, and of this config (or run again)
        _, cfgs, _, (names, _) = _prepared[0]
        _load_done(where, names, cfgs, rerun_changed=bool(typed.resume_allow))
    return changes


def _validate(cfg: DictConfig, overrides: list[str]) -> None:
    """Everything that can fail on bad input, before Hydra makes a run dir: the typed config,
    every setting of a preset, their executors and allocators built (checkpoints read)."""
    typed = typed_config(cfg)
    typed.validate()
    check_allow(typed.resume_allow, OmegaConf.to_container(cfg), typed.resume)
    specs, cfgs, texts = _settings(typed, overrides)
    checked = _heavy().preflight(specs, cfgs)  # the first import of torch: the config is valid
    _checked.append(typed)
    _nodes.append(cfg)
    _prepared.append((specs, cfgs, texts, checked))
    # a record holds the shared map (int8) and the robots' and obstacles' cells per step
    _record_bytes.append(sum(
        min(c.record, c.runs) * (c.env.t_max + 1) * (c.env.H * c.env.W + 4 * (c.env.robots + c.env.dynamic_obstacles))
        for c in cfgs
    ))  # fmt: skip


@hydra.main(config_path=CONF_PATH, config_name=CONFIG_NAME, version_base="1.3")
def _run(cfg: DictConfig) -> None:
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    checked = None
    if len(_checked) == 1 and _prepared:  # one run, validated and built by main() already
        typed, (specs, cfgs, texts, checked) = _checked[0], _prepared[0]
        _prepared.clear()  # its executors are handed over to this run
    else:
        try:
            typed = typed_config(cfg)
            typed.validate()
            specs, cfgs, texts = _settings(typed, list(HydraConfig.get().overrides.task))
            checked = _heavy().preflight(specs, cfgs)
        except ConfigError as err:
            _fail(str(err))
    exp = typed.experiment
    record_map_size(cfg, typed.env)
    # what ran: the gate `auto` resolved to and the stale-mark reading (validated configs)
    (out_dir / "config.yaml").write_text(resolved_yaml(cfg, typed))
    append_history(out_dir, PROG, list(HydraConfig.get().overrides.task), _resumed.get("changes", {}),
                   typed.resume_allow, typed.resume)  # fmt: skip
    if texts is not None:
        texts = [resolved_yaml(OmegaConf.create(t), c) for t, c in zip(texts, cfgs, strict=True)]
    for note in dict.fromkeys(n for c in cfgs for n in [*c.notes(), _map_note(c)] if n):
        print(f"{PROG}: note: {note}", file=sys.stderr)
    progress = (lambda line: log.info(f"{PROG}: {line}")) if exp.name else None
    try:
        outputs = _heavy().run_experiment(exp, specs, cfgs, out_dir, log=progress, configs=texts,
                                 resume=typed.resume is not None, checked=checked)  # fmt: skip
    except ConfigError as err:
        _fail(str(err))
    except OSError as err:  # disk full, the dir removed or made read-only under the run
        print(f"{PROG}: error: cannot write into {out_dir}: {err.strerror or err}; the settings "
              f"done so far are kept in {out_dir}/settings (resume={out_dir} continues)",
              file=sys.stderr)  # fmt: skip
        sys.exit(1)
    if exp.name is None:
        row = outputs[0].row
        log.info(
            f"{PROG} {__version__}: {row['setting']} runs={row['runs']} sr={row['sr_mean']:.3f} "
            f"el_all={row['el_all_mean']:.1f} wall={row['wall_s']:.1f}s -> {out_dir}"
        )
    else:
        log.info(f"{PROG} {__version__}: {exp.name}: {len(outputs)} settings -> {out_dir}")


# what a run dir of an earlier run holds (a new run into it is refused unless resume/overwrite)
EARLIER = ("results.csv", "metrics.json", PARTIAL_RESULTS, SETTINGS_DIR)


def claim_dir(argv: list[str]) -> list[str]:
    """The command line with its run (or sweep) dir pinned, that dir claimed (see `rundir`);
    ConfigError when it cannot be."""
    typed = _checked[0] if _checked else None
    if typed is None or rundir.no_run(argv):
        return argv
    multirun = rundir.is_multirun(argv)
    if multirun:
        _prepared.clear()  # each job composes and builds its own settings
    if typed.resume is not None:
        if multirun:
            raise ConfigError("resume= continues one run dir, not a sweep (-m)")
        where = Path(typed.resume)
        if not where.is_dir():
            raise ConfigError(f"resume={typed.resume}: no such run dir")
        given = rundir.override_value(argv, "hydra.run.dir")
        if given is not None and Path(given).resolve() != where.resolve():
            raise ConfigError(f"resume={typed.resume} and hydra.run.dir={given} name two dirs")
        argv = [t for t in argv if not t.startswith("hydra.run.dir=")]
        argv.append(f"hydra.run.dir={where}")
        if _nodes:
            _resumed["changes"] = _check_resume(where, _nodes[0], typed)
    hint = "give resume={dir} to continue it or overwrite=true to replace it"
    allow = typed.overwrite or typed.resume is not None
    return rundir.claim_pinned(
        CONF_PATH, CONFIG_NAME, argv, EARLIER, allow, hint, sum(_record_bytes)
    )


def _heavy():
    """The evaluation code (torch, numba): imported once the command line is known to be valid,
    so that `--help`, `--version` and a bad config answer at once; one torch thread first
    (`env.threads.evaluation_threads`, before the first torch op)."""
    from vorl_trl.env.threads import evaluation_threads

    evaluation_threads()
    from vorl_trl.evaluation import experiment

    return experiment


def main() -> None:
    keep_freed_memory()
    argv = sys.argv[1:]
    handle_version(PROG, argv)
    handle_help(CONFIG_NAME, argv)
    _checked.clear()
    _record_bytes.clear()
    _prepared.clear()
    _nodes.clear()
    _resumed.clear()

    def body() -> None:
        message = precheck(CONF_PATH, CONFIG_NAME, argv, _validate)
        if message:
            _fail(message)
        rundir.run_claimed(_fail, claim_dir, _run)

    rundir.run_interruptible(PROG, body, lambda: kept(rundir.claimed()))


def kept(run_dir: Path | None) -> str | None:
    """What an interrupted run left: the settings it finished (resume= continues), or for a
    sweep the jobs done."""
    if run_dir is None or not run_dir.is_dir():
        return None
    done = sorted(run_dir.glob(f"**/{SETTINGS_DIR}/*.json"))
    if not done:
        return None
    from vorl_trl.evaluation.report import JOBS_FILE

    if (run_dir / JOBS_FILE).is_file():
        return f"partial results kept in {run_dir} (vorl-report {run_dir} lists the jobs done)"
    return (f"partial results kept in {run_dir / SETTINGS_DIR} ({len(done)} settings done; "
            f"resume={run_dir} continues)")  # fmt: skip


if __name__ == "__main__":
    main()
